"""Does the world model answer an action change as strongly as the robot does? A kick test on true trajectories.

A policy (``--policy``, e.g. BC's) walks on MuJoCo (``--domain``) twice with the same seed, so both runs are
identical (sensor noise included) until step ``--at``; in the second, a fixed random offset of ``--kick`` policy
units is added to every joint's action for ``--length`` steps. Each world model is warmed up on the 32 logged
frames before the kick, then rolled out open loop (ensemble mean) under each run's true joint targets. Printed:
the model's state difference between the two rollouts over the true one, per state group (mean over envs of the
group's norm in the model's normalised units), k steps after the first kicked target. 1 is a model that moves as
much as the robot; below 1, the model damps what the actions do, and a gait that needs its actions to fall need
not fall in imagination. Only envs that run through both are compared there.

First, the envs the kick made fall (the plain run keeps walking): does the model call those falls open loop, under
the kicked run's true targets, from the same 32 frames? By the task's failure rules on the ensemble mean's state and
contacts, by its termination head, and by any head on its own trajectory (``--fall-rule any_head``), and one step ahead from the true frames
(teacher-forced: is it the head or the drift); beside each,
the false alarms on the same envs' plain run over the same steps. An imagination that calls few of these falls
cannot make PPO pay for a gait that falls this way.

    python experiments/sessions-01-20/action_gain.py --policy BC.pt --world-model A.pt B.pt --kick 0.5 --length 5
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from true_trajectories import Recorder

from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.policy import load_policy
from rwmu_rl.imagination.tasks import imagined_task
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

GROUPS = {"base lin vel": slice(0, 3), "base ang vel": slice(3, 6), "gravity": slice(6, 9),
          "joint pos": slice(9, 21), "joint vel": slice(21, 33), "joint torque": slice(33, 45)}
AFTER = (1, 2, 3, 5, 10, 20, 35)


def run(policy, args, offset: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """States (E, T, S), joint targets (E, T, A) and running mask (E, T) of one seeded run; ``offset`` (E, A) is
    added to the actions of calls ``at`` .. ``at + length - 1``. Target t led to state t (``Recorder``)."""
    rec, calls = Recorder(load_profile(args.profile)), [0]

    def act(obs: torch.Tensor) -> torch.Tensor:
        calls[0] += 1
        a = policy(obs)
        return a + offset if offset is not None and args.at <= calls[0] < args.at + args.length else a

    evaluate_policy(act, args.domain, args.episodes, steps=args.at + max(AFTER) + 5, task=args.task, observer=rec)
    return torch.stack(rec.states, 1), torch.stack(rec.targets, 1), torch.stack(rec.alive, 1)


@torch.no_grad()
def rollout(model, h0: torch.Tensor, states: torch.Tensor, targets: torch.Tensor, t0: int, end: int) -> torch.Tensor:
    """Ensemble mean open loop from state t0 - 1 (GRU state ``h0``) under targets t0 .. end: states t0 .. end."""
    x, h, out = states[:, t0 - 1], h0, []
    for i in range(t0, end + 1):
        pred, h = model.step(x, targets[:, i], h)
        x = pred["state"]
        out.append(x)
    return torch.stack(out, 1)


def tilt_deg(g: torch.Tensor) -> torch.Tensor:
    """Base tilt from upright in degrees, from projected gravity (..., 3)."""
    return torch.rad2deg(torch.acos((-g[..., 2] / g.norm(dim=-1).clamp_min(1e-6)).clamp(-1, 1)))


@torch.no_grad()
def open_loop_flags(model, rules, args, s, tg, lastf, t0, end) -> dict[str, torch.Tensor]:
    """Open loop from the 32 frames before ``t0`` under the true targets ``tg``, up to the step after frame ``lastf``
    (n,): the ensemble mean's tilt on frame ``lastf``, and per env whether a fall was called by the task's rules on
    the mean's state and contacts, by its termination head (p > 0.5), or by any head on its own trajectory."""
    hist = slice(t0 - args.history, t0 - 1)
    h, x = model.warmup(s[:, hist], tg[:, hist.start + 1:hist.stop + 1]), s[:, t0 - 1]
    e, n = model.config.ensemble_size, len(s)
    heads, hh = x.expand(e, -1, -1), h.repeat(1, e, 1)  # every head on its own trajectory (head_trajectories)
    out = {k: torch.zeros(n, dtype=torch.bool) for k in ("rules", "termination", "any head")}
    tilt = torch.zeros(n)
    for i in range(t0, end + 1):
        on = i <= lastf + 1
        pred, h = model.step(x, tg[:, i], h)
        x = pred["state"]
        tilt = torch.where(i == lastf, tilt_deg(x[:, 6:9]), tilt)
        out["rules"] |= on & rules.failures(x, pred.get("privileged"))
        out["termination"] |= on & (pred["termination"] > 0.5)
        hp, hh = model.step_heads(heads, tg[:, i], hh)
        heads = hp["head_states"]
        out["any head"] |= on & (rules.failures(heads, hp["privileged"]) | (hp["termination"] > 0.5)).any(0)
    out["mean"] = out["rules"] | out["termination"]
    out["tilt"] = tilt
    # One step ahead instead: the true frames up to each step in, the mean's prediction of the next (teacher-forced).
    h, one = model.warmup(s[:, hist], tg[:, hist.start + 1:hist.stop + 1]), torch.zeros(n, dtype=torch.bool)
    for i in range(t0, end + 1):
        pred, h = model.step(s[:, i - 1], tg[:, i], h)
        on = i <= lastf + 1
        one |= on & (rules.failures(pred["state"], pred.get("privileged")) | (pred["termination"] > 0.5))
    out["one step"] = one
    return out


def fall_table(model, args, sa, ta, sb, tb, fell, last, t0, end) -> None:
    """The envs the kick made fall: how many falls the model calls open loop under the kicked run's true targets,
    and how many false alarms on the same envs' plain run over the same steps."""
    if not fell.any():
        return
    idx = fell.nonzero().squeeze(-1)
    rules = imagined_task(VelocityTaskConfig.anymal_d(), load_profile(args.profile), len(idx), torch.Generator(),
                          torch.device("cpu"))
    kicked = open_loop_flags(model, rules, args, sb[idx], tb[idx], last[idx], t0, end)
    plain = open_loop_flags(model, rules, args, sa[idx], ta[idx], last[idx], t0, end)
    true = tilt_deg(sb[idx, last[idx], 6:9])
    calls = ", ".join(f"{k} {kicked[k].float().mean():.0%} / {plain[k].float().mean():.0%}"
                      for k in ("rules", "termination", "mean", "any head", "one step"))
    print(f"  {len(idx)} falls; tilt on the last frame before the fall: true {true.median():.0f} deg, ensemble mean "
          f"{kicked['tilt'].median():.0f} deg (medians). Falls called open loop (kicked run / the same envs' plain "
          f"run): {calls}")


@torch.no_grad()
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True)
    p.add_argument("--world-model", nargs="+", required=True)
    p.add_argument("--domain", default="real")
    p.add_argument("--task", default="anymal-velocity")
    p.add_argument("--profile", default="anymal_d")
    p.add_argument("--episodes", type=int, default=128)
    p.add_argument("--at", type=int, default=100, help="first kicked policy call")
    p.add_argument("--length", type=int, default=5, help="kicked steps")
    p.add_argument("--kick", type=float, default=0.5, help="std of the per-joint offset, policy units")
    p.add_argument("--history", type=int, default=32)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.policy)
    offset = torch.randn(args.episodes, 12, generator=torch.Generator().manual_seed(5)) * args.kick
    sa, ta, la = run(policy, args, None)
    sb, tb, lb = run(policy, args, offset)
    t0, end = args.at - 1, args.at - 1 + max(AFTER)  # index of the first kicked target; the last state compared
    same = (sa[:, :t0] - sb[:, :t0]).abs().max().item()
    keep = la[:, :end + 1].all(1) & lb[:, :end + 1].all(1)
    print(f"{args.domain}, {args.policy}: {int(keep.sum())} of {args.episodes} envs run through both; largest "
          f"difference before the kick {same:.1e}; kick {args.kick} x {args.length} steps from step {args.at}")
    # Envs the kick made fall: the kicked run ends within the window, the plain run does not.
    fell = la[:, :end + 1].all(1) & lb[:, :t0].all(1) & ~lb[:, t0:end + 1].all(1)
    last = torch.where(fell, t0 + (~lb[:, t0:end + 1]).float().argmax(1) - 1, 0)  # last running frame
    print(f"the kick made {int(fell.sum())} of {args.episodes} fall within {max(AFTER)} steps")
    for path in args.world_model:
        print(Path(path).name)
        fall_table(load_world_model(path)[0], args, sa, ta, sb, tb, fell, last, t0, end)
    sa, ta, sb, tb = sa[keep], ta[keep], sb[keep], tb[keep]
    for path in args.world_model:
        model = load_world_model(path)[0]
        # The action applied at state i is target i + 1: warm up on pairs before the kick, step from state t0 - 1.
        hist = slice(t0 - args.history, t0 - 1)
        h0 = model.warmup(sa[:, hist], ta[:, hist.start + 1:hist.stop + 1])
        dm = (rollout(model, h0, sb, tb, t0, end) - rollout(model, h0, sa, ta, t0, end)) / model.state_std
        dt = (sb[:, t0:end + 1] - sa[:, t0:end + 1]) / model.state_std
        print(f"\n{Path(path).name}: model difference / true difference, k steps after the first kicked target")
        print(f"{'k':>4s}" + "".join(f"{g:>14s}" for g in GROUPS) + f"{'true, all':>14s}")
        for k in AFTER:
            true = [dt[:, k - 1, s].norm(dim=-1).mean() for s in GROUPS.values()]
            ratio = [dm[:, k - 1, s].norm(dim=-1).mean() / t if t > 0 else float("nan")
                     for s, t in zip(GROUPS.values(), true)]
            print(f"{k:4d}" + "".join(f"{r:14.2f}" for r in ratio) + f"{dt[:, k - 1].norm(dim=-1).mean():14.2f}")


if __name__ == "__main__":
    main()
