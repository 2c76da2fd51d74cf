"""Imagination throughput: the whole MOPO-PPO env step (policy + world model + rewards + terminations + resets)
against the world model's own ``step`` at the same batch, in one run.

Issue 5's bar: the env reaches at least 70% of the model's step rate at 1024 and 4096 envs. The model is the
paper's RWM-U (GRU 2 x 256, 5 heads of 128) with random weights and normalisation from the start histories; the
policy is the paper's 128-128-128 ELU actor (rsl_rl's MLPModel, as training uses); start histories are
synthetic, standing-like anymal_d frames. The heads' output layers are zeroed (the next state is the last
one, contacts and termination improbable): the same FLOPs as a trained model, but a random model would
"fall" every step and turn the benchmark into one of resets. Resets come from time-outs instead, with the
horizon 200 steps (the mean imagined episode length of the e2e run) and start times spread over it, so
1/200 of the envs re-encode a full 32-frame history each step. Both loops run under ``inference_mode`` and
carry their GRU states; the env draws one head per env (the authors' mode), as the model loop does.

With ``--stack K`` it also times ``head_trajectories`` (every head on its own trajectory) with the one model and
with a ``ModelStack`` of K such models (``--ensemble-with``), whose step should cost about K times the one's.

    PYTHONPATH=. python bench/bench_imagination.py [--envs 1024 4096] [--steps 30] [--threads 2] [--stack K] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import torch

from rwmu_data.profile import load_profile
from rwmu_models.config import WorldModelConfig
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_models.stack import ModelStack
from rwmu_rl.behaviour.policy import PPOConfig, build_actor
from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv, StartHistories
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

S, A, P, M = 45, 12, 8, 32
HORIZON = 200


def histories(frames: int = 20_000, seed: int = 0) -> tuple[StartHistories, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    q0 = np.asarray(VelocityTaskConfig.anymal_d().default_joint_pos, dtype=np.float32)
    state = (0.1 * rng.normal(size=(frames, S))).astype(np.float32)
    state[:, 6:9] = (0.0, 0.0, -1.0)
    state[:, 9:21] += q0
    state[:, 33:45] *= 100.0  # torques in N m
    action = (q0 + 0.1 * rng.normal(size=(frames, A))).astype(np.float32)
    privileged = (rng.random((frames, P)) < 0.5).astype(np.float32)
    privileged[:, :4] = 0.0
    cols = {"observation.state": state, "action": action, "observation.privileged": privileged}
    h = StartHistories(state=torch.from_numpy(state), action=torch.from_numpy(action),
                       privileged=torch.from_numpy(privileged), starts=torch.arange(frames - M))
    return h, cols


@torch.inference_mode()
def model_rate(model: WorldModel, envs: int, steps: int) -> float:
    state = torch.randn(envs, S)
    hidden = model.warmup(torch.randn(envs, M - 1, S), torch.randn(envs, M - 1, A))
    head = torch.randint(model.config.ensemble_size, (envs,))
    action = torch.randn(envs, A)
    for _ in range(3):
        pred, hidden = model.step(state, action, hidden, head)
    t = time.perf_counter()
    for _ in range(steps):
        pred, hidden = model.step(pred["state"], action, hidden, head)
    return envs * steps / (time.perf_counter() - t)


@torch.inference_mode()
def env_rate(env: ImaginationEnv, policy: torch.nn.Module, steps: int) -> float:
    from tensordict import TensorDict

    obs = env.get_observations()["policy"]
    for _ in range(3):
        obs = env.step(policy(TensorDict({"policy": obs}, batch_size=[env.num_envs])))[0]["policy"]
    t = time.perf_counter()
    for _ in range(steps):
        obs = env.step(policy(TensorDict({"policy": obs}, batch_size=[env.num_envs])))[0]["policy"]
    return env.num_envs * steps / (time.perf_counter() - t)


def quiet_model(cols: dict[str, np.ndarray]) -> WorldModel:
    """The paper's RWM-U with random trunk weights and zeroed output layers (no motion, no contacts, no falls)."""
    model = WorldModel(WorldModelConfig(state_dim=S, action_dim=A, privileged_dim=P, ensemble_size=5)).eval()
    model.set_normalization(normalization_stats(cols))
    with torch.no_grad():
        model.head_out.weight.zero_()
        model.head_out.bias.zero_()
        model.aux[-1].weight.zero_()
        model.aux[-1].bias.fill_(-20.0)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--steps", type=int, default=30, help="timed steps per batch size")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--stack", type=int, default=1, help="also time head trajectories on one model and on a stack of "
                                                          "this many (default: 1, off)")
    ap.add_argument("--out", help="write the figures as JSON here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    h, cols = histories()
    model = quiet_model(cols)
    stack = ModelStack([model, *(quiet_model(cols) for _ in range(args.stack - 1))]) if args.stack > 1 else None
    policy = build_actor(48, A, PPOConfig()).eval()
    result = {"machine": platform.processor() or platform.machine(), "threads": args.threads, "runs": {}}
    for envs in args.envs:
        env = ImaginationEnv(ImaginationConfig(world_model="", dataset="bench", num_envs=envs, history=M,
                                               max_episode_length=HORIZON),
                             model=model, histories=h, profile=load_profile("anymal_d"))
        env.episode_length_buf[:] = torch.randint(HORIZON, (envs,))
        wm = model_rate(model, envs, args.steps)
        full = env_rate(env, policy, args.steps)
        result["runs"][envs] = {"world_model_step_per_s": wm, "imagination_env_step_per_s": full,
                                "fraction": full / wm}
        print(f"{envs:5d} envs: world model {wm / 1e3:6.1f}k transitions/s, imagination env (policy + model + "
              f"rewards + resets) {full / 1e3:6.1f}k/s = {100 * full / wm:.0f}%")
        if stack is not None:
            rates = []
            for m in (model, stack):
                e = ImaginationEnv(ImaginationConfig(world_model="", dataset="bench", num_envs=envs, history=M,
                                                     max_episode_length=HORIZON, head_mode="head_trajectories"),
                                   model=m, histories=h, profile=load_profile("anymal_d"))
                e.episode_length_buf[:] = torch.randint(HORIZON, (envs,))
                rates.append(env_rate(e, policy, args.steps))
            result["runs"][envs] |= {"head_trajectories_step_per_s": rates[0], "stack_step_per_s": rates[1],
                                     "stack_members": args.stack}
            print(f"{envs:5d} envs, head trajectories: one model {rates[0] / 1e3:6.1f}k/s, a stack of {args.stack} "
                  f"{rates[1] / 1e3:6.1f}k/s ({rates[0] / rates[1]:.2f}x the time)")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
