"""What a G1 velocity policy does under one fixed command, and how fast the G1 velocity env steps.

The normalized return alone cannot tell standing from walking on the G1 (a still robot earns the
foot-clearance term, see :mod:`rwmu_rl.behaviour.evaluate`), so this runs ``--envs`` robots on nominal sim with
every command fixed to (``--vx``, 0, 0) for ``--steps`` steps and reports the base velocity (body x, world
planar speed), distance walked, falls, base height and how often each foot is off the floor (stepping).
Then it times ``VelocityEnv.step`` with ``--bench-envs`` robots (zero actions and the policy's):

    OMP_NUM_THREADS=1 PYTHONPATH=. python experiments/sessions-01-20/g1_velocity_probe.py --policy runs/behaviour/g1_velocity/policy_00300.pt

Prints one JSON object (and writes it to ``--out`` if given).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.envs.velocity_env import VelocityEnv, g1_world_config
from rwmu_rl.tasks.velocity.config import CommandConfig

SWING_HEIGHT_M = 0.02
"""A sole whose lowest corner is above this (m) counts as off the floor (the standing soles sit within 5 mm)."""


def probe(policy_path: Path | None, *, num_envs: int, steps: int, vx_mps: float, seed: int) -> dict:
    """Run the fixed-command rollout; ``policy_path`` None: zero actions (the home pose under PD)."""
    config = g1_world_config("sim", num_envs=num_envs, seed=seed, safe_commands=False)
    config.task.commands = CommandConfig(lin_vel_x_range=(vx_mps, vx_mps), lin_vel_y_range=(0.0, 0.0),
                                         ang_vel_z_range=(0.0, 0.0), standing_share=0.0)
    env = VelocityEnv(config)
    policy = load_policy(policy_path) if policy_path else None
    obs = env.get_observations()["policy"]
    start_xy = env.robot.base_pos_w[:, :2].clone()
    vx_b, speed_w, height = torch.zeros(num_envs), torch.zeros(num_envs), torch.zeros(num_envs)
    airborne, alive_steps = torch.zeros(num_envs, 2), torch.zeros(num_envs)
    alive = torch.ones(num_envs, dtype=torch.bool)
    terms: dict[str, float] = {}
    for _ in range(steps):
        action = policy(obs) if policy else torch.zeros(num_envs, env.num_actions)
        # Read the feet before step() resets fallen envs.
        obs, _, dones, extras = env.step(action)
        obs = obs["policy"]
        state = env.last_state
        w = alive.float()
        vx_b += w * state.base_lin_vel_b[:, 0]
        speed_w += w * env.robot.base_lin_vel_w[:, :2].norm(dim=1)
        height += w * env.robot.base_height
        airborne += w[:, None] * (env.robot.foot_height > SWING_HEIGHT_M).float()
        alive_steps += w
        for k, v in extras["log"].items():
            if k.startswith("reward/"):
                terms[k[7:]] = terms.get(k[7:], 0.0) + v / steps / env.task.dt_s
        distance_m = (env.robot.base_pos_w[:, :2] - start_xy)[:, 0]
        alive &= ~dones
    n = alive_steps.clamp(min=1)
    return {
        "policy": str(policy_path), "envs": num_envs, "steps": steps, "command_vx_mps": vx_mps,
        "fell": int((~alive).sum()), "mean_alive_steps": float(alive_steps.mean()),
        "base_vel_x_b_mps": float((vx_b / n).mean()), "base_planar_speed_w_mps": float((speed_w / n).mean()),
        "forward_distance_m_alive": float(distance_m[alive].mean()) if alive.any() else float("nan"),
        "base_height_m": float((height / n).mean()),
        "foot_airborne_share_lr": [round(float(x), 3) for x in (airborne / n[:, None]).mean(dim=0)],
        "reward_terms_per_s": {k: round(v, 4) for k, v in terms.items()},
    }


def throughput(policy_path: Path | None, *, num_envs: int, steps: int) -> dict:
    """Env steps per second of ``VelocityEnv.step`` (robot, rewards, terminations, resets, observation)."""
    env = VelocityEnv(g1_world_config("sim", num_envs=num_envs, seed=0))
    policy = load_policy(policy_path) if policy_path else None
    out = {}
    for name in ("zero", "policy") if policy else ("zero",):
        obs = env.get_observations()["policy"]
        for k in range(steps + 5):  # 5 warm-up steps
            if k == 5:
                t0 = time.perf_counter()
            action = policy(obs) if name == "policy" else torch.zeros(num_envs, env.num_actions)
            obs = env.step(action)[0]["policy"]
        out[f"{name}_actions_env_steps_per_s"] = round(steps * num_envs / (time.perf_counter() - t0))
    return {"bench_envs": num_envs, "nthread": env.robot.config.nthread, **out}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, help="G1 policy checkpoint (default: zero actions)")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--vx", type=float, default=0.5, help="fixed forward command (m/s)")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--bench-envs", type=int, default=256)
    p.add_argument("--bench-steps", type=int, default=50)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    result = probe(args.policy, num_envs=args.envs, steps=args.steps, vx_mps=args.vx, seed=args.seed)
    if args.bench_steps > 0:
        result["throughput"] = throughput(args.policy, num_envs=args.bench_envs, steps=args.bench_steps)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
