"""The kick test: does a world model call the falls that actions cause? (``rwmu-eval world-model --kick``).

A walking policy runs on a MuJoCo world twice with the same seed, so both runs are identical to the bit until step
``at``; in the second, every joint's action gets a fixed random offset for ``length`` steps, and part of the robots
fall. The world model starts at the last frame before the kick, either ``warm`` (its GRU run over the ``history`` true
frames before it) or ``cold`` (that frame alone, a zero GRU state: the authors' imagined starts), and runs open loop
under the kicked run's true joint targets. A fall is *called* when the model would end the imagined episode before
the true fall is one step old: its termination head above a threshold, or (``rules``) the task's failure rules on
its predicted state and contacts. False alarms are the same calls on the same envs' plain run. An imagination that
calls few of these falls cannot make PPO pay for a gait that falls the way a kick makes a walk fall (docs/results/quadruped.md,
the nineteenth session: every model then called at most 24%; under the paper's rule, experiment 001: 3-19%).

Both trajectories are reported: the ensemble mean, and one random head per env (the authors' imagination). The
curve over the termination threshold shows whether a lower threshold buys calls without false alarms.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import torch

from rwmu_data.profile import load_profile
from rwmu_rl.errors import PolicyError
from rwmu_rl.tasks.registry import TASKS

THRESHOLDS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)


@dataclass(kw_only=True)
class KickConfig:
    """One kick test: the walk, the kick, and the window in which a fall counts."""

    policy: str
    """A walking policy checkpoint (BC's or the collecting expert's): its plain runs must keep walking."""
    task: str = "anymal-velocity"
    """The legged task the policy runs."""
    domain: Literal["sim", "real"] = "real"
    """The MuJoCo world the true runs come from."""
    episodes: int = 128
    """Robots walking at once (one env each)."""
    at: int = 100
    """First kicked policy call (2 s at 50 Hz: the walk is in its stride by then)."""
    length: int = 10
    """Kicked policy calls."""
    kick: float = 1.5
    """Std of each joint's fixed action offset, in policy units (at 1.5 for 10 steps about half of BC's walks fall)."""
    window: int = 35
    """Steps after the first kicked target in which a fall counts."""
    history: int = 32
    """True frames a ``warm`` start runs the GRU over (M); a ``cold`` start uses the last one alone."""
    failure_rule: Literal["paper", "thigh"] = "paper"
    """What a true fall is, and what the ``rules`` calls check on the prediction (``VelocityTaskConfig``)."""
    thresholds: tuple[float, ...] = THRESHOLDS
    """Termination thresholds of the curve."""
    seed: int = 5
    """Seed of the kick offsets and of the random heads."""
    eval_seed: int = 1
    """Seed of the true runs' commands and sensor noise (``evaluate_policy``)."""

    def __post_init__(self):
        if self.task not in TASKS or TASKS[self.task].kind != "velocity":
            raise PolicyError(f"the kick test runs a legged task, got {self.task!r}; use "
                              f"{sorted(t for t, s in TASKS.items() if s.kind == 'velocity')}")
        for name, low in (("episodes", 1), ("length", 1), ("window", 2), ("history", 2)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise PolicyError(f"kick test: `{name}` must be an integer >= {low}, got {value!r}")
        if not isinstance(self.at, int) or self.at <= self.history:
            raise PolicyError(f"kick test: `at` must be an integer above `history` ({self.history}), got {self.at!r}")
        if not self.kick > 0:
            raise PolicyError(f"kick test: `kick` must be > 0, got {self.kick!r}")
        self.thresholds = tuple(float(t) for t in self.thresholds)
        if not self.thresholds or not all(0 < t < 1 for t in self.thresholds):
            raise PolicyError(f"kick test: `thresholds` must lie in (0, 1), got {self.thresholds!r}")
        if not Path(self.policy).is_file():
            raise PolicyError(f"kick test: policy {self.policy!r}: no such file; give a walking policy checkpoint")


@dataclass
class KickRuns:
    """The two true runs. States (E, T, S) as the sensors saw them, the joint targets (E, T, A) that led to each
    state, and (E, T) whether the env was running its first episode there."""

    plain_states: torch.Tensor
    plain_targets: torch.Tensor
    plain_alive: torch.Tensor
    kicked_states: torch.Tensor
    kicked_targets: torch.Tensor
    kicked_alive: torch.Tensor
    first: int
    """Index of the first kicked target."""
    end: int
    """Index of the last state in the window."""
    fell: torch.Tensor = field(init=False)
    """(E,) bool: the kicked run fell in the window, the plain run ran through it."""
    last: torch.Tensor = field(init=False)
    """(E,) the kicked run's last running frame (0 where it did not fall)."""

    def __post_init__(self):
        t0, end = self.first, self.end
        self.fell = (self.plain_alive[:, :end + 1].all(1) & self.kicked_alive[:, :t0].all(1)
                     & ~self.kicked_alive[:, t0:end + 1].all(1))
        self.last = torch.where(self.fell, t0 + (~self.kicked_alive[:, t0:end + 1]).float().argmax(1) - 1, 0)

    @property
    def identical_before_kick(self) -> float:
        """Largest state difference between the runs before the kick (0.0: the same seed gave the same run)."""
        return float((self.plain_states[:, :self.first] - self.kicked_states[:, :self.first]).abs().max())


def true_runs(config: KickConfig) -> KickRuns:
    """Walk twice on MuJoCo with the same seed, the second time kicked."""
    from rwmu_rl.behaviour.evaluate import evaluate_policy
    from rwmu_rl.behaviour.policy import load_policy
    from rwmu_rl.tasks.state import join_features

    policy = load_policy(config.policy)
    profile = load_profile(TASKS[config.task].profile)
    num_actions = TASKS[config.task].num_actions
    offset = config.kick * torch.randn(config.episodes, num_actions,
                                       generator=torch.Generator().manual_seed(config.seed))
    runs = []
    for kicked in (False, True):
        states, targets, alive, calls = [], [], [], [0]

        def act(obs: torch.Tensor, kicked=kicked, calls=calls) -> torch.Tensor:
            calls[0] += 1
            a = policy(obs)
            return a + offset if kicked and config.at <= calls[0] < config.at + config.length else a

        def record(env, command, reward, running, states=states, targets=targets, alive=alive) -> None:
            states.append(join_features(profile, env.robot.state(noisy=True))["observation.state"].clone())
            targets.append(env.joint_targets(env.action).clone())
            alive.append((running & ~(env.last_terminated | env.last_truncated)).clone())

        evaluate_policy(act, config.domain, config.episodes, seed=config.eval_seed,
                        steps=config.at + config.window + 5, task=config.task, observer=record,
                        failure_rule=config.failure_rule)
        runs += [torch.stack(states, 1), torch.stack(targets, 1), torch.stack(alive, 1)]
    first = config.at - 1
    return KickRuns(*runs, first=first, end=first + config.window)


@torch.no_grad()
def _max_termination(model, rules, states, targets, last, first, end, start: str, history: int,
                     head: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """Open loop from frame ``first - 1`` under the true targets: per env the largest termination probability and
    whether the task's rules fired, over the steps up to the one after frame ``last`` (n,)."""
    n = len(states)
    x = states[:, first - 1]
    if start == "warm":
        hist = slice(first - history, first - 1)
        h = model.warmup(states[:, hist], targets[:, hist.start + 1:hist.stop + 1])
    else:
        h = model.init_hidden(n)
    p_max, ruled = torch.zeros(n), torch.zeros(n, dtype=torch.bool)
    for i in range(first, end + 1):
        on = i <= last + 1
        pred, h = model.step(x, targets[:, i], h, head)
        x = rules.project(pred["state"])
        contacts = pred["privileged"] if pred["privileged"].shape[-1] else None
        p_max = torch.where(on, torch.maximum(p_max, pred["termination"]), p_max)
        ruled |= on & rules.failures(x, contacts)
    return p_max, ruled


@torch.no_grad()
def kick_report(model, runs: KickRuns, config: KickConfig) -> dict:
    """The calls and false alarms of one world model, for both start modes and both trajectories.

    Returns:
        ``{"falls", "episodes", "rows": [{"start", "trajectory", "termination_calls", "termination_false_alarms",
        "rule_calls", "rule_false_alarms", "either_calls", "either_false_alarms", "curve": [{"threshold",
        "calls", "false_alarms"}]}]}``; shares in [0, 1], at threshold 0.5 outside the curve.
    """
    from rwmu_rl.imagination.tasks import imagined_task
    from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

    idx = runs.fell.nonzero().squeeze(-1)
    out = {"falls": len(idx), "episodes": len(runs.fell), "rows": []}
    if not len(idx):
        return out
    task = TASKS[config.task].resolve("task_config")()
    if isinstance(task, VelocityTaskConfig):
        task = task.with_failure_rule(config.failure_rule)
    rules = imagined_task(task, load_profile(TASKS[config.task].profile), len(idx), torch.Generator(),
                          torch.device("cpu"))
    rules.check(model.config, model.config.state_dim)
    heads = torch.randint(model.config.ensemble_size, (len(idx),), generator=torch.Generator().manual_seed(config.seed))
    last = runs.last[idx]
    for start in ("warm", "cold"):
        for trajectory, head in (("ensemble mean", None), ("random head", heads)):
            args = (runs.first, runs.end, start, config.history, head)
            pk, rk = _max_termination(model, rules, runs.kicked_states[idx], runs.kicked_targets[idx], last, *args)
            pp, rp = _max_termination(model, rules, runs.plain_states[idx], runs.plain_targets[idx], last, *args)
            row = {"start": start, "trajectory": trajectory,
                   "termination_calls": float((pk > 0.5).float().mean()),
                   "termination_false_alarms": float((pp > 0.5).float().mean()),
                   "rule_calls": float(rk.float().mean()), "rule_false_alarms": float(rp.float().mean()),
                   "either_calls": float(((pk > 0.5) | rk).float().mean()),
                   "either_false_alarms": float(((pp > 0.5) | rp).float().mean()),
                   "curve": [{"threshold": t, "calls": float((pk > t).float().mean()),
                              "false_alarms": float((pp > t).float().mean())} for t in config.thresholds]}
            out["rows"].append(row)
    return out


def format_kick(report: dict, config: KickConfig) -> str:
    """The report as a table, one row per start mode and trajectory, then the threshold curves."""
    if not report["falls"]:
        return (f"the kick made none of {report['episodes']} robots fall within {config.window} steps: raise --kick "
                "or --kick-length")
    head = (f"{report['falls']} of {report['episodes']} robots fell after the kick ({config.kick} x {config.length} "
            f"steps, {config.domain}); falls called / false alarms on the same envs' plain run:")
    lines = [head,
             f"{'start':<6} {'trajectory':<14} {'termination head':>18} {'task rules':>14} {'either':>14}"]

    def pair(row, key):
        return f"{row[key + '_calls']:.0%} / {row[key + '_false_alarms']:.0%}"

    for row in report["rows"]:
        lines.append(f"{row['start']:<6} {row['trajectory']:<14} {pair(row, 'termination'):>18} "
                     f"{pair(row, 'rule'):>14} {pair(row, 'either'):>14}")
    lines.append("termination head over its threshold (calls / false alarms):")
    lines.append(f"{'':<21}" + "".join(f"{f'p > {t:g}':>12}" for t in config.thresholds))
    for row in report["rows"]:
        lines.append(f"{row['start']:<6} {row['trajectory']:<14}" + "".join(
            f"{c['calls']:>6.0%} /{c['false_alarms']:>4.0%}" for c in row["curve"]))
    return "\n".join(lines)


def config_dict(config: KickConfig) -> dict:
    """The config as plain data for the report."""
    return asdict(config) | {"thresholds": list(config.thresholds)}


__all__ = ["THRESHOLDS", "KickConfig", "KickRuns", "config_dict", "format_kick", "kick_report", "true_runs"]
