"""Mixing datasets to exact transition budgets: ``--sim 800k --real 200k`` or ``--tier expert=250k``.

Each budget selects episodes from its sources by domain or tier, draws them in a seeded random
order, takes whole episodes and trims the last one so the budget is met exactly. A trimmed
episode loses its failure flag (the failure happened in the part cut off). No piece is cut shorter
than ``min_episode_frames`` (it would fit no training window): when the rest of a budget is smaller,
the previous episode gives up the difference.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from rwmu_data.catalog import Catalog, DatasetRef
from rwmu_data.dataset import DONE_KEY, MIN_EPISODE_FRAMES, REWARD_KEY, Episode
from rwmu_data.errors import MixError

log = logging.getLogger(__name__)

_BUDGET = re.compile(r"(?P<num>\d+(?:\.\d+)?)(?P<unit>[kKmM]?)")  # fullmatch: `$` passes a trailing newline


def parse_budget(text: str) -> int:
    """``"800k"`` -> 800000, ``"1.2M"`` -> 1200000, ``"200_000"`` -> 200000.

    Raises:
        MixError: not a whole, positive number of transitions.
    """
    t = str(text).strip().replace("_", "").replace(",", "")
    m = _BUDGET.fullmatch(t)
    if not m:
        raise MixError(f"budget {text!r} must be a count like 200000, 800k or 1.2M")
    scale = {"": 1, "k": 1_000, "m": 1_000_000}[m["unit"].lower()]
    value = Fraction(m["num"]) * scale  # exact: 4.1M is 4100000, not 4099999.999...
    if value.denominator != 1 or value <= 0:
        raise MixError(f"budget {text!r} must be a positive whole number of transitions, got {float(value):g}")
    return int(value)


@dataclass(kw_only=True)
class Budget:
    """``frames`` transitions of episodes whose ``field`` (domain or tier) equals ``value``."""

    field: str
    value: str
    frames: int
    sources: list[str] = field(default_factory=list)
    """Dataset references to draw from (resolved to ``name@vN``)."""

    def __post_init__(self):
        if self.field not in ("domain", "tier"):
            raise MixError(f"a budget selects by 'domain' or 'tier', got {self.field!r}")
        if self.frames <= 0:
            raise MixError(f"budget for {self.field} {self.value!r} must be > 0, got {self.frames}")

    @property
    def label(self) -> str:
        return f"{self.field} {self.value}"


@dataclass(kw_only=True)
class MixConfig:
    name: str
    """Output dataset name (a new version is created)."""
    budgets: list[Budget]
    seed: int = 0
    min_episode_frames: int = MIN_EPISODE_FRAMES
    """No episode is trimmed below this many frames."""

    def __post_init__(self):
        if not isinstance(self.seed, int) or self.seed < 0:
            raise MixError(f"`seed` (--seed) must be a whole number >= 0, got {self.seed!r}")
        if not self.budgets:
            raise MixError("a mix needs at least one budget, e.g. --sim 800k --real 200k or --tier expert=250k")
        fields = {b.field for b in self.budgets}
        if len(fields) > 1:
            raise MixError("mix budgets either by domain (--sim/--real) or by tier (--tier), not both in one mix")
        labels = [b.label for b in self.budgets]
        if len(set(labels)) != len(labels):
            raise MixError(f"each domain or tier may have one budget, got {labels}")


@dataclass
class MixResult:
    ref: DatasetRef
    taken: dict[str, int]
    """Budget label -> frames taken."""
    episodes: dict[str, int]
    trimmed: list[str]


def mix(catalog: Catalog, config: MixConfig, progress: Callable[[int, int], None] | None = None) -> MixResult:
    """Create a new version of ``config.name`` from the budgets' sources; ``progress(episodes written, of)`` is
    called every 10% of the episodes."""
    sources = sorted({catalog.resolve(s) for b in config.budgets for s in b.sources}, key=str)
    if not sources:
        raise MixError("no source datasets; give --sim-from/--real-from/--from, or ingest some first")
    profiles = {str(r): catalog.lineage(r)["profile"] for r in sources}
    names = {p["name"] for p in profiles.values()}
    if len(names) > 1:
        raise MixError(f"sources use different profiles {sorted(names)}: "
                       + ", ".join(f"{r}={p['name']}" for r, p in profiles.items()))
    if len({repr(p["toml"]) for p in profiles.values()}) > 1:
        raise MixError(f"sources use different versions of profile {names.pop()!r}; their layouts may differ")
    profile = catalog.profile(sources[0])
    frames_of = {str(r): catalog.frames(r) for r in sources}

    plan: list[tuple[Budget, list[tuple[str, int, int]]]] = []  # (source, episode, frames to take)
    trimmed: list[str] = []
    for i, b in enumerate(config.budgets):
        refs = [str(catalog.resolve(s)) for s in b.sources]
        if len(set(refs)) != len(refs):
            dup = sorted({r for r in refs if refs.count(r) > 1})
            raise MixError(f"{b.label}: source {', '.join(dup)} is given more than once; name each source once")
        pool = [(r, e, int(hi - lo)) for r in refs
                for e, (lo, hi) in enumerate(frames_of[r].episode_bounds())
                if str(frames_of[r].episodes[e].get(b.field)) == b.value]
        have = sum(n for _, _, n in pool)
        if have < b.frames:
            per = ", ".join(f"{r}: {sum(n for rr, _, n in pool if rr == r):,}" for r in refs)
            raise MixError(f"asked for {b.frames:,} frames of {b.label} but the sources hold {have:,} ({per}); "
                           f"lower the budget or add sources")
        order = np.random.default_rng([config.seed, i]).permutation(len(pool))
        take = _draw([pool[j] for j in order], b.frames, config.min_episode_frames, b.label)
        full = {(r, e): n for r, e, n in pool}
        trimmed += [f"{b.label}: episode {e} of {r} trimmed from {full[r, e]} to {k} frames to meet the budget"
                    for r, e, k in take if k < full[r, e]]
        plan.append((b, take))

    count = sum(len(take) for _, take in plan)

    def episodes():
        for n, (r, e, k) in enumerate((x for _, take in plan for x in take), 1):
            if progress and (n == count or n % max(1, count // 10) == 0):
                progress(n, count)
            ep = frames_of[r].episode(e)
            data = {key: v[:k] for key, v in ep.data.items()}
            if k < len(ep):
                data[DONE_KEY] = data[DONE_KEY].copy()
                data[DONE_KEY][-1] = False
                if REWARD_KEY in data:  # the new last frame has no next frame in this dataset
                    data[REWARD_KEY] = data[REWARD_KEY].copy()
                    data[REWARD_KEY][-1] = 0.0
            yield Episode(data=data, meta={**ep.meta, "parent": {"dataset": r, "episode_index": e, "frames": k}})

    lineage = {
        "kind": "mix",
        "parents": [{"dataset": str(r), "content_hash": catalog.lineage(r)["content_hash"]} for r in sources],
        "parameters": {"budgets": [{"select": b.field, "value": b.value, "frames": b.frames,
                                    "sources": [str(catalog.resolve(s)) for s in b.sources]} for b in config.budgets],
                       "trimmed": trimmed},
        "seed": config.seed,
    }
    ref = catalog.create(config.name, profile, episodes(), lineage)
    return MixResult(ref=ref, taken={b.label: sum(k for _, _, k in t) for b, t in plan},
                     episodes={b.label: len(t) for b, t in plan}, trimmed=trimmed)


def _draw(pool: list[tuple[str, int, int]], budget: int, shortest: int, label: str) -> list[tuple[str, int, int]]:
    """Whole episodes in pool order until ``budget`` is met exactly; at most two are trimmed, none below ``shortest``.

    When the remainder r is under ``shortest``, the latest episode taken that can spare ``shortest - r`` frames
    (and stay at least ``shortest`` long) gives them up and the next one is cut to ``shortest``: with short
    episodes in the pool (a policy that falls in a second), the last one taken often cannot.
    """
    take, total = [], 0
    for r, e, n in pool:
        need = budget - total
        if n <= need:
            take.append((r, e, n))
            total += n
        elif need >= shortest:
            take.append((r, e, need))
            total = budget
        elif n >= shortest and (donor := next((j for j in range(len(take) - 1, -1, -1)
                                               if take[j][2] - (shortest - need) >= shortest), None)) is not None:
            pr, pe, pk = take[donor]
            take[donor] = (pr, pe, pk - (shortest - need))
            take.append((r, e, shortest))
            total = budget
        else:
            continue
        if total == budget:
            return take
    raise MixError(f"{label}: no whole or trimmed episodes of at least {shortest} frames add up to exactly "
                   f"{budget:,} frames; raise the budget to {shortest} or more, or add episodes")


def default_sources(catalog: Catalog, domain: str, profile: str | None) -> list[str]:
    """The latest single-domain dataset of ``domain`` for the profile, if exactly one exists."""
    found = catalog.find(profile=profile, domain=domain)
    if len(found) == 1:
        return [str(found[0])]
    if not found:
        raise MixError(f"no {domain}-only dataset in {catalog.root}" + (f" for profile {profile!r}" if profile else "")
                       + f"; pass --{domain}-from NAME@vN")
    profiles = {catalog.lineage(r)["profile"]["name"] for r in found}
    raise MixError(f"several {domain}-only datasets could serve: {', '.join(map(str, found))}; "
                   f"choose with --{domain}-from NAME@vN" + ("" if profile or len(profiles) == 1 else " or --profile"))


def make_budgets(catalog: Catalog, *, sim: str | None = None, real: str | None = None, sim_from: Sequence[str] = (),
                 real_from: Sequence[str] = (), tiers: Sequence[str] = (), sources: Sequence[str] = (),
                 profile: str | None = None) -> list[Budget]:
    """The budgets of ``rwmu-data mix``, one per domain amount given and one per ``TIER=BUDGET``.

    A domain's sources are its own (``sim_from``/``real_from``), else the shared ``sources``, else the catalog's one
    single-domain dataset of that domain (:func:`default_sources`); tier budgets draw from ``sources`` only.

    Raises:
        MixError: a tier is not ``TIER=BUDGET``, tier budgets lack sources, no budget is given, or a budget or the
            default sources are bad.
    """
    budgets = []
    for domain, amount, own in (("sim", sim, sim_from), ("real", real, real_from)):
        if amount is None:
            continue
        chosen = list(own) or list(sources) or default_sources(catalog, domain, profile)
        budgets.append(Budget(field="domain", value=domain, frames=parse_budget(amount), sources=chosen))
    for item in tiers:
        if "=" not in item:
            raise MixError(f"--tier {item!r} must be TIER=BUDGET, e.g. expert=250k")
        tier, amount = item.split("=", 1)
        if not sources:
            raise MixError("--tier budgets need their sources: --from NAME@vN (repeatable)")
        budgets.append(Budget(field="tier", value=tier, frames=parse_budget(amount), sources=list(sources)))
    if not budgets:
        raise MixError("give budgets: --sim 800k --real 200k, or --tier expert=250k ... --from NAME@vN")
    return budgets


def default_mix_name(catalog: Catalog, budgets: list[Budget]) -> str:
    """``PROFILE-mix`` (underscores as dashes), the profile being that of the first budget's first source."""
    first = catalog.resolve(budgets[0].sources[0])
    return f"{catalog.lineage(first)['profile']['name'].replace('_', '-')}-mix"
