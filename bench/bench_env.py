"""Control steps per second of the batched quadruped env against raw MuJoCo stepping of the same model.

A control step is ``decimation`` (4) physics steps of 5 ms; throughput is env steps x num_envs per second.
Backends, all on the shipped quadruped with PD targets at the default pose plus noise:

- ``mj_step loop``: one thread, a Python loop over ``num_envs`` MjData, ``mj_step`` x 4 each;
- ``rollout``: ``mujoco.rollout.Rollout(nthread)``, one model copy per env (as per-env randomisation needs),
  full-physics state in and out;
- ``batch step``: ``mujoco.batch.Batch.step(nstep=4)``;
- ``batch rollout+fwd``: what the env runs (``Batch.rollout`` recording sensors and torques, then a
  position/velocity ``forward``), without the wrapper;
- ``env sim`` / ``env real`` / ``env sim DR``: :class:`QuadrupedEnv` ``step()`` + ``state()``, torch out.

    PYTHONPATH=. python bench/bench_env.py --envs 256 1024 --steps 30 --nthread 2

Prints a table and writes bench/out/bench_env.json. Timings drift on shared machines: best of ``--repeats``
round-robin runs.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import mujoco.batch
import mujoco.rollout
import numpy as np
import torch

from rwmu_rl.envs import QuadrupedEnv, QuadrupedEnvConfig, real_domain, sim_domain
from rwmu_rl.robots import QuadrupedModel

DECIMATION = 4


def best_rates(backends: dict[str, Callable[[], None]], num_envs: int, steps: int, repeats: int) -> dict[str, float]:
    """Best env steps x num_envs per second of each backend over ``repeats`` runs of ``steps`` calls.

    Runs go round-robin over the backends (after one warm-up call each), so that a busy spell on a shared
    machine hits them alike rather than one backend's whole measurement.
    """
    for step in backends.values():
        step()
    best = dict.fromkeys(backends, 0.0)
    for _ in range(repeats):
        for name, step in backends.items():
            start = time.perf_counter()
            for _ in range(steps):
                step()
            best[name] = max(best[name], num_envs * steps / (time.perf_counter() - start))
    return best


def raw_backends(num_envs: int, nthread: int, rng: np.random.Generator) -> dict[str, Callable[[], None]]:
    """Step functions of the raw MuJoCo backends, each over ``num_envs`` standing robots."""
    robot = QuadrupedModel().compile()
    model, acts = robot.model, robot.actuator_ids
    default = np.asarray(robot.config.default_joint_pos)

    def targets() -> np.ndarray:
        return default + 0.1 * rng.standard_normal((num_envs, 12))

    data0 = mujoco.MjData(model)
    data0.qpos[:] = robot.default_qpos
    data0.ctrl[acts] = default
    mujoco.mj_forward(model, data0)
    datas = [copy.copy(data0) for _ in range(num_envs)]

    def loop() -> None:
        u = targets()
        for i, data in enumerate(datas):
            data.ctrl[acts] = u[i]
            for _ in range(DECIMATION):
                mujoco.mj_step(model, data)

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data0, state0, spec)
    state = np.tile(state0, (num_envs, 1))
    models = [copy.copy(model) for _ in range(num_envs)]
    thread_datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
    pool = mujoco.rollout.Rollout(nthread=nthread)
    out_state = np.empty((num_envs, DECIMATION, state.shape[1]))
    out_sens = np.empty((num_envs, DECIMATION, model.nsensordata))
    control = np.empty((num_envs, DECIMATION, model.nu))

    def rollout() -> None:
        control[:, :, acts] = targets()[:, None]
        pool.rollout(models, thread_datas, state, control, nstep=DECIMATION, state=out_state,
                     sensordata=out_sens, skip_checks=True)
        state[:] = out_state[:, -1]

    batch = mujoco.batch.Batch(model, num_envs, nthread=nthread)
    batch.bind("qpos")[:] = robot.default_qpos
    ctrl = batch.bind("ctrl")
    records = {"sensordata": np.empty((num_envs, DECIMATION, model.nsensordata)),
               "qfrc_actuator": np.empty((num_envs, DECIMATION, model.nv))}

    def batch_step() -> None:
        ctrl[:, acts] = targets()
        batch.step(nstep=DECIMATION)

    def batch_rollout() -> None:
        ctrl[:, acts] = targets()
        batch.rollout(DECIMATION, record=tuple(records), out=records)
        batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL.value)

    return {"mj_step loop (1 thread)": loop, "rollout": rollout, "batch step": batch_step,
            "batch rollout+fwd": batch_rollout}


def env_backends(num_envs: int, nthread: int, gen: torch.Generator) -> dict[str, Callable[[], None]]:
    """Step functions of the env (step + state) under the sim, real and randomised-sim domains."""
    out = {}
    for name, domain in (("env sim", sim_domain()), ("env real", real_domain()),
                         ("env sim DR", sim_domain(randomize=True))):
        env = QuadrupedEnv(QuadrupedEnvConfig(num_envs=num_envs, domain=domain, nthread=nthread))
        default = torch.tensor(env.robot.config.default_joint_pos, dtype=torch.float64)

        def step(env: QuadrupedEnv = env, default: torch.Tensor = default) -> None:
            env.step(default + 0.1 * torch.randn(env.num_envs, 12, generator=gen, dtype=torch.float64))
            env.state()

        out[name] = step
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, nargs="+", default=[256, 1024])
    p.add_argument("--steps", type=int, default=30, help="control steps per timed run")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--nthread", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = p.parse_args()
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    results: dict[str, dict[str, float]] = {}
    for num_envs in args.envs:
        backends = raw_backends(num_envs, args.nthread, rng) | env_backends(num_envs, args.nthread, gen)
        for name, rate in best_rates(backends, num_envs, args.steps, args.repeats).items():
            results.setdefault(name, {})[str(num_envs)] = rate
    header = f"{'backend':<26}" + "".join(f"{f'{n} envs':>14}" for n in args.envs)
    print(f"control steps/s (env steps x num_envs / s), nthread={args.nthread}, decimation {DECIMATION}\n{header}")
    for name, rates in results.items():
        print(f"{name:<26}" + "".join(f"{rates[str(n)]:>14,.0f}" for n in args.envs))
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"nthread": args.nthread, "decimation": DECIMATION, "steps": args.steps, "repeats": args.repeats,
            "mujoco": mujoco.__version__, "unit": "control steps/s"}
    (args.out / "bench_env.json").write_text(json.dumps({"meta": meta, "results": results}, indent=2))


if __name__ == "__main__":
    main()
