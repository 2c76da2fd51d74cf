#!/usr/bin/env bash
# The whole rwmu pipeline on the MuJoCo quadruped: behaviour tiers -> robot-like logs -> ingest -> mix ->
# RWM-U -> MOPO-PPO (and MBPO-PPO) in imagination -> evaluation on the "real" world.
# Budgets are variables; the defaults are the small ones of the closing notes (2 CPU cores, ~20 min).
# Collect a little more than the mix budgets: ingest drops stale frames and short episodes.
# Paper scale: SIM=800k REAL=200k COLLECT_SIM=900k COLLECT_REAL=230k WM_ITERS=2500 PRESET=paper POLICY_ITERS=2500 ENVS=4096.
set -euo pipefail
SIM=${SIM:-40k} REAL=${REAL:-10k} COLLECT_SIM=${COLLECT_SIM:-50k} COLLECT_REAL=${COLLECT_REAL:-14k}
WM_ITERS=${WM_ITERS:-600} PRESET=${PRESET:-cpu}
POLICY_ITERS=${POLICY_ITERS:-30} ENVS=${ENVS:-1024} OUT=${OUT:-runs/e2e}
export RWMU_CATALOG=${RWMU_CATALOG:-$OUT/catalog}
mkdir -p "$OUT"

# Data: sim logs from the whole PPO run (mixed tier), real logs from the expert, as on the robot.
rwmu-data collect --tier mixed --domain sim --transitions "$COLLECT_SIM" --out "$OUT/logs/sim" --ingest e2e-sim
rwmu-data collect --tier expert --domain real --transitions "$COLLECT_REAL" --out "$OUT/logs/real" --ingest e2e-real
rwmu-data mix --sim "$SIM" --real "$REAL" --sim-from e2e-sim --real-from e2e-real --name e2e-mix

# World model and policies in imagination.
rwmu-train world-model --dataset e2e-mix --preset "$PRESET" --iterations "$WM_ITERS" --out "$OUT/wm" --no-progress
rwmu-eval world-model --world-model "$OUT/wm/best.pt" --dataset e2e-mix --out "$OUT/wm/eval"
# The gate: does imagination rank the shipped tiers as the "real" robot does?
CK=rwmu_rl/behaviour/checkpoints
rwmu-eval imagination --world-model "$OUT/wm/best.pt" --dataset e2e-mix --compare real --json "$OUT/gate.json" \
  --policy $CK/policy_00000.pt $CK/policy_00075.pt $CK/policy_00150.pt $CK/policy_00225.pt $CK/policy_00300.pt \
  $CK/policy_00375.pt $CK/policy_00400.pt
for A in bc iql; do rwmu-train policy --algo "$A" --dataset e2e-mix --out "$OUT/$A"; done  # what users try first
# MOPO-PPO started from the BC policy: a departure from the paper, its own row.
rwmu-train policy --algo mopo-ppo --world-model "$OUT/wm/best.pt" --dataset e2e-mix --num-envs "$ENVS" \
  --iterations "$POLICY_ITERS" --init-policy "$OUT/bc/policy.pt" --out "$OUT/mopo-ppo-bcinit"
for A in mopo-ppo mbpo-ppo; do  # the paper's method and its no-penalty ablation, same data and budget
  rwmu-train policy --algo "$A" --world-model "$OUT/wm/best.pt" --dataset e2e-mix --num-envs "$ENVS" \
    --iterations "$POLICY_ITERS" --out "$OUT/$A"
done
for A in mopo mbpo; do  # SAC on 5-step branches from dataset histories, 5% real transitions per batch
  rwmu-train policy --algo "$A" --world-model "$OUT/wm/best.pt" --dataset e2e-mix --num-envs 256 \
    --iterations "$POLICY_ITERS" --out "$OUT/$A"
done
rwmu-train policy --algo cql --dataset e2e-mix --gradient-steps "${CQL_STEPS:-3000}" --out "$OUT/cql"  # model-free offline
for p in "$OUT/mopo-ppo/policy.pt" "$OUT/mopo-ppo-bcinit/policy.pt" "$OUT/mbpo-ppo/policy.pt" "$OUT/mopo/policy.pt" \
    "$OUT/mbpo/policy.pt" "$OUT/cql/policy.pt" "$OUT/bc/policy.pt" "$OUT/iql/policy.pt" $(python -c "from rwmu_rl.behaviour.tiers import tier_policies as t; print(t('expert')[0])"); do
  rwmu-eval policy --domain real --policy "$p" --episodes 64
done
