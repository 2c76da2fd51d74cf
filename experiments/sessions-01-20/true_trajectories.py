"""Is the world model wrong where a policy goes, and does its epistemic uncertainty say so? On true trajectories.

Each policy runs on MuJoCo (``--domain``) for ``--steps`` steps; the sensed states (with the domain's sensor noise,
as the logs have them) and joint targets are recorded in the dataset's layout. On windows that stay inside one
episode, the world model is then scored against what really happened:

- one step, teacher-forced: relative L1 of the next-state prediction and the heads' one-step spread (the
  ``random_per_env`` penalty's u);
- open loop for ``--horizon`` steps from ``--history`` true frames under the true actions: relative L1 at the last
  step, and the spread of the B heads each on its own fed-back trajectory (the ``head_trajectories`` u).

A policy that exploits the model shows a larger error than the data's own behaviour (BC); a useful uncertainty
rises with it.

    python experiments/sessions-01-20/true_trajectories.py --world-model W.pt --policy BC.pt P.pt --domain real
"""

from __future__ import annotations

import argparse

import torch

from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model
from rwmu_models.config import UncertaintyConfig
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.tasks.state import join_features


class Recorder:
    def __init__(self, profile):
        self.profile, self.states, self.targets, self.alive = profile, [], [], []

    def __call__(self, env, command, reward, alive):
        # The state the step reached, as the robot's sensors saw it; the targets that led to it.
        state = join_features(self.profile, env.robot.state(noisy=True))["observation.state"]
        self.states.append(state.clone())
        self.targets.append(env.joint_targets(env.action).clone())
        self.alive.append((alive & ~(env.last_terminated | env.last_truncated)).clone())


@torch.no_grad()
def head_trajectories(model, states: torch.Tensor, actions: torch.Tensor, future: torch.Tensor) -> torch.Tensor:
    """Every head on its own fed-back trajectory (``WorldModel.step_heads``, as ``head_trajectories`` imagines)
    from a true history (n, M, .) under true future actions (n, H - 1, A): the heads' last states (B, n, S)."""
    e, n = model.config.ensemble_size, states.shape[0]
    hidden = model.warmup(states[:, :-1], actions[:, :-1]).repeat(1, e, 1)  # head-major rows
    heads = states[:, -1].expand(e, n, -1)
    for action in (actions[:, -1], *future.unbind(1)):
        pred, hidden = model.step_heads(heads, action, hidden)
        heads = pred["head_states"]
    return heads


@torch.no_grad()
def score(model, rec: Recorder, history: int, horizon: int) -> dict[str, float]:
    states, targets = torch.stack(rec.states, 1), torch.stack(rec.targets, 1)  # (E, T, S), (E, T, A)
    alive = torch.stack(rec.alive, 1)  # the frame is a running step of the env's first episode
    # action t was applied at state t-1 and led to state t: pair state t with the action applied in it (t+1)
    s, a = states[:, :-1], targets[:, 1:]
    ok = alive[:, 1:].cumprod(dim=1).bool()
    tf = model.teacher_forced(s, a)
    pred, truth = tf["state"][:, :-1], s[:, 1:]
    keep = ok[:, 1:]
    one_step = ((pred - truth).abs().sum(-1)[keep].sum() / truth.abs().sum(-1)[keep].sum()).item()
    u1 = tf["epistemic"][:, :-1][keep].mean().item()
    window = history + horizon
    starts = [t for t in range(0, s.shape[1] - window, 25)]
    errs, spreads, frac = [], [], []
    for t0 in starts:
        rows = ok[:, t0 + window - 1]
        if rows.sum() == 0:
            continue
        hs, ha = s[rows, t0:t0 + history], a[rows, t0:t0 + history]
        fa, tru = a[rows, t0 + history:t0 + window - 1], s[rows, t0 + history:t0 + window]
        heads = head_trajectories(model, hs, ha, fa)  # (B, n, S): each head's prediction of the last frame
        mean = heads.mean(0)
        errs.append(((mean - tru[:, -1]).abs().sum(-1) / tru[:, -1].abs().sum(-1)).mean().item())
        spreads.append(model.epistemic(model.normalize_state(heads)).mean().item())
        frac.append(rows.float().mean().item())
    return {"one_step_rel_l1": one_step, "u_one_step": u1,
            "open_loop_rel_l1": sum(errs) / max(len(errs), 1), "u_trajectories": sum(spreads) / max(len(spreads), 1),
            "windows": len(errs), "alive_frac": sum(frac) / max(len(frac), 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", required=True)
    p.add_argument("--policy", nargs="+", required=True)
    p.add_argument("--domain", default="real")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--history", type=int, default=32)
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--uncertainty", default="std-sum")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_world_model(args.world_model)
    model.eval()
    model.config.uncertainty = UncertaintyConfig.parse(args.uncertainty)
    profile = load_profile("anymal_d")
    print(f"{'policy':<44}{'true ret':>9}{'falls':>7}{'1-step L1':>10}{'u 1-step':>10}"
          f"{f'{args.horizon}-step L1':>12}{'u traj':>9}{'windows':>8}")
    for path in args.policy:
        rec = Recorder(profile)
        sc = evaluate_policy(path, args.domain, args.episodes, steps=args.steps, observer=rec)
        r = score(model, rec, args.history, args.horizon)
        print(f"{path[-44:]:<44}{sc.normalized_return_mean:>9.3f}{sc.failure_rate:>7.1%}{r['one_step_rel_l1']:>10.3f}"
              f"{r['u_one_step']:>10.3f}{r['open_loop_rel_l1']:>12.3f}{r['u_trajectories']:>9.3f}{r['windows']:>8}")


if __name__ == "__main__":
    main()
