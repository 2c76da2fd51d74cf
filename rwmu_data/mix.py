"""Mixing datasets to exact transition budgets: ``--sim 800k --real 200k`` or ``--tier expert=250k``.

Each budget selects episodes from its sources by domain or tier, draws them in a seeded random
order, takes whole episodes and trims the last one so the budget is met exactly. A trimmed
episode loses its failure flag (the failure happened in the part cut off).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from rwmu_data.catalog import Catalog, DatasetRef
from rwmu_data.dataset import DONE_KEY, Episode
from rwmu_data.errors import MixError

log = logging.getLogger(__name__)

_BUDGET = re.compile(r"^(?P<num>\d+(?:\.\d+)?)(?P<unit>[kKmM]?)$")


def parse_budget(text: str) -> int:
    """``"800k"`` -> 800000, ``"1.2M"`` -> 1200000, ``"200_000"`` -> 200000.

    Raises:
        MixError: not a whole, positive number of transitions.
    """
    t = str(text).strip().replace("_", "").replace(",", "")
    m = _BUDGET.match(t)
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


def mix(catalog: Catalog, config: MixConfig) -> MixResult:
    """Create a new version of ``config.name`` from the budgets' sources."""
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
        take, total = [], 0
        for j in order:
            r, e, n = pool[j]
            k = min(n, b.frames - total)
            take.append((r, e, k))
            total += k
            if k < n:
                trimmed.append(f"{b.label}: episode {e} of {r} trimmed from {n} to {k} frames to meet the budget")
            if total == b.frames:
                break
        plan.append((b, take))

    def episodes():
        for _, take in plan:
            for r, e, k in take:
                ep = frames_of[r].episode(e)
                data = {key: v[:k] for key, v in ep.data.items()}
                if k < len(ep):
                    data[DONE_KEY] = data[DONE_KEY].copy()
                    data[DONE_KEY][-1] = False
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


def default_sources(catalog: Catalog, domain: str, profile: str | None) -> list[str]:
    """The latest single-domain dataset of ``domain`` for the profile, if exactly one exists."""
    found = catalog.find(profile=profile, domain=domain)
    if len(found) == 1:
        return [str(found[0])]
    if not found:
        raise MixError(f"no {domain}-only dataset in {catalog.root}" + (f" for profile {profile!r}" if profile else "")
                       + f"; pass --{domain}-from NAME@vN")
    raise MixError(f"several {domain}-only datasets could serve: {', '.join(map(str, found))}; "
                   f"choose with --{domain}-from NAME@vN" + ("" if profile else " or --profile"))
