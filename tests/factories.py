"""Small in-memory episodes and catalogs for tests (no MCAP needed)."""

from __future__ import annotations

import numpy as np

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Episode
from rwmu_data.profile import Profile, load_profile


def make_episode(profile: Profile, n: int, *, first_row: int = 0, domain: str = "sim", tier: str | None = None,
                 failed: bool = False) -> Episode:
    """An episode whose state[:, 0] counts rows from ``first_row``, so every frame is identifiable."""
    data = {}
    for key, f in profile.features.items():
        x = np.random.default_rng(first_row).normal(size=(n, f.dim)).astype(np.float32)
        if key == "observation.state":
            x[:, 0] = np.arange(first_row, first_row + n, dtype=np.float32)
        data[key] = x
    done = np.zeros(n, dtype=bool)
    done[-1] = failed
    data[DONE_KEY] = done
    meta = {"domain": domain, "source": {"file": f"ep{first_row}.mcap", "sha256": "0" * 64}}
    if tier:
        meta["tier"] = tier
    return Episode(data=data, meta=meta)


def make_dataset(catalog: Catalog, name: str, lengths: list[int], *, domain: str = "sim",
                 tiers: list[str] | None = None, failed: list[bool] | None = None, profile: str = "anymal_d"):
    prof = load_profile(profile)
    eps, row = [], 0
    for i, n in enumerate(lengths):
        eps.append(make_episode(prof, n, first_row=row, domain=domain, tier=tiers[i] if tiers else None,
                                failed=bool(failed and failed[i])))
        row += n
    return catalog.create(name, prof, eps, {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
