"""One-line verdicts on a world model's fitness to train a policy in: what each diagnostic's numbers mean for a
user, and what to do when one fails.

The bars are the ones the experiments gated on (docs/experiments/001): an imagination in which PPO must not learn
a gait that falls on the robot calls at least half of the falls that a policy's own actions cause, with at most
10% false alarms on the same robots walking unkicked; it tilts on the way to the data's falls at least half as far
as the robot did, with the termination head firing there; and it marks states off the data by moving its latent.
And a walking step must earn more task reward than its uncertainty penalty costs: otherwise every imagined step is
worth less than none, and PPO learns to end episodes (experiment 009).
"""

from __future__ import annotations

from dataclasses import dataclass

KICK_CALLS = 0.5
KICK_FALSE_ALARMS = 0.1
OPEN_LOOP_TILT = 0.5
OPEN_LOOP_TERMINATION = 0.5
LATENT_RATIO = 2.0


@dataclass(frozen=True)
class Verdict:
    check: str
    passed: bool
    line: str

    def __str__(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  {self.check}: {self.line}"


def kick_verdict(report: dict) -> Verdict:
    """The best start mode and trajectory of the termination head whose false alarms stay within the bar."""
    if not report["rows"]:
        return Verdict("kick", False, "the kick made no robot fall: raise --kick-std or --kick-length and rerun")
    fair = [r for r in report["rows"] if r["termination_false_alarms"] <= KICK_FALSE_ALARMS]
    best = max(fair or report["rows"], key=lambda r: r["termination_calls"])
    said = (f"calls {best['termination_calls']:.0%} of {report['falls']} kick falls with "
            f"{best['termination_false_alarms']:.0%} false alarms ({best['start']} starts, {best['trajectory']})")
    if fair and best["termination_calls"] >= KICK_CALLS:
        return Verdict("kick", True, said + f"; the bar is {KICK_CALLS:.0%} with at most {KICK_FALSE_ALARMS:.0%}")
    return Verdict("kick", False, said + f", under the bar of {KICK_CALLS:.0%} with at most "
                   f"{KICK_FALSE_ALARMS:.0%}: a gait that falls on the robot may not fall in this imagination, so no "
                   "penalty prices it; train on data with the falls of gaits being learned (a PPO history, "
                   "`rwmu-train behaviour --log-history`) before any PPO budget")


def open_loop_verdict(report: dict) -> Verdict:
    ratio, p = report["tilt_ratio"], report["termination_at_fall"]
    said = (f"open loop to {report['episodes']} logged falls, the mean tilts {ratio:.0%} as far as the robot did and "
            f"the termination head gives p = {p:.2f} on the failure frame")
    if ratio >= OPEN_LOOP_TILT and p >= OPEN_LOOP_TERMINATION:
        return Verdict("open-loop falls", True, said)
    return Verdict("open-loop falls", False, said + f" (bars: {OPEN_LOOP_TILT:.0%}, p {OPEN_LOOP_TERMINATION:g}): the "
                   "model flattens falls it is not forced into; a longer --forecast in training or more failure "
                   "windows (--failure-windows) may help")


def latent_verdict(report: dict, walker: str, off_data: str) -> Verdict:
    """``off_data`` (a random policy) must move the latent ``LATENT_RATIO`` times the data's own level; the walker
    should stay near it."""
    def last(name: str) -> float | None:
        values = [v for v in report["policies"][name]["distance"].values() if v is not None]
        return values[-1] if values else None

    data, walk, off = report["data"], last(walker), last(off_data)
    if off is None:
        return Verdict("latent distance", True, f"every {off_data} episode ended in imagination before the last mark "
                                                "(its falls are called): nothing to measure")
    ratio = off / max(data, 1e-9)
    said = (f"{off_data} moves the GRU state {ratio:.1f}x the data's own distance, the walker "
            + ("ends every episode" if walk is None else f"{walk / max(data, 1e-9):.1f}x"))
    if ratio >= LATENT_RATIO:
        return Verdict("latent distance", True, said)
    return Verdict("latent distance", False, said + f" (bar {LATENT_RATIO:g}x): states off the data look like the "
                   "data to the heads, so their spread cannot price them")


def penalty_verdict(report: dict) -> Verdict:
    """Does the walker's imagined step net more than nothing at the recipe's lambda?"""
    lam, reward, cost = report["lambda"], report["reward_per_step"], report["penalty_per_step"]
    net, even = reward - lam * cost, report["break_even_lambda"]
    said = (f"in the {report['recipe']} recipe's imagination the walker's step earns {reward:.3g} of task reward and "
            f"pays {lam:g} x {cost:.3g} of penalty (u {report['epistemic']:.3g}, {report['uncertainty']}): "
            f"{net:+.3g} per step, break-even lambda {'n/a' if even is None else f'{even:.3g}'}")
    if net > 0:
        return Verdict("penalty", True, said)
    return Verdict("penalty", False, said + ": every imagined step of a walk costs more than it earns, so ending an "
                   "episode pays and PPO learns to fall in imagination; train below the break-even lambda, price u "
                   "against the data's (--penalty-reference data --penalty-form ratio, a departure), or use a model "
                   "whose heads agree more tightly")


__all__ = ["KICK_CALLS", "KICK_FALSE_ALARMS", "LATENT_RATIO", "OPEN_LOOP_TERMINATION", "OPEN_LOOP_TILT", "Verdict",
           "kick_verdict", "latent_verdict", "open_loop_verdict", "penalty_verdict"]
