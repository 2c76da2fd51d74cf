"""Resampling time-stamped streams onto an exact frame grid (integer nanoseconds).

Every function is vectorised over frames (``np.searchsorted``); none loops in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SortReport:
    out_of_order: int
    """Samples whose stamp was earlier than the previous sample's (in arrival order)."""
    duplicates: int
    """Samples dropped because another had the same stamp (the later arrival is kept)."""


def sort_dedup(stamps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, SortReport]:
    """Sort a stream by stamp (stable) and keep the last-arrived sample of each stamp.

    Shape: stamps (n,), values (n, k) -> (m,), (m, k), m <= n.
    """
    out_of_order = int(np.count_nonzero(np.diff(stamps) < 0)) if len(stamps) > 1 else 0
    order = np.argsort(stamps, kind="stable")
    s, v = stamps[order], values[order]
    keep = np.ones(len(s), dtype=bool)
    if len(s) > 1:
        keep[:-1] = s[1:] != s[:-1]  # of equal stamps keep the last (latest arrival, by stability)
    return s[keep], v[keep], SortReport(out_of_order=out_of_order, duplicates=int(len(s) - keep.sum()))


def latest(stamps: np.ndarray, values: np.ndarray, grid: np.ndarray, max_age_ns: int):
    """Latest sample at or before each grid time (as-of), if not older than ``max_age_ns``.

    Returns:
        values on the grid (len(grid), k) (rows of invalid frames are zero), valid mask (len(grid),),
        age of the sample used in ns (len(grid),), -1 where no sample exists.
    """
    idx = np.searchsorted(stamps, grid, side="right") - 1
    has = idx >= 0
    age = np.where(has, grid - stamps[np.maximum(idx, 0)], -1) if len(stamps) else np.full(len(grid), -1)
    valid = has & (age <= max_age_ns)
    out = values[np.maximum(idx, 0)] if len(stamps) else np.zeros((len(grid), values.shape[1]))
    out = np.where(valid[:, None], out, 0.0)
    return out, valid, age


def next_after(stamps: np.ndarray, values: np.ndarray, grid: np.ndarray, max_age_ns: int):
    """First sample at or after each grid time, if within ``max_age_ns`` of it (for actions)."""
    idx = np.searchsorted(stamps, grid, side="left")
    has = idx < len(stamps)
    safe = np.minimum(idx, max(len(stamps) - 1, 0))
    delay = np.where(has, stamps[safe] - grid, -1) if len(stamps) else np.full(len(grid), -1)
    valid = has & (delay <= max_age_ns)
    out = values[safe] if len(stamps) else np.zeros((len(grid), values.shape[1]))
    out = np.where(valid[:, None], out, 0.0)
    return out, valid, delay


def any_within(stamps: np.ndarray, flags: np.ndarray, grid: np.ndarray, period_ns: int, max_age_ns: int):
    """Per flag column: true if any sample in the frame interval ``(t - period, t]`` is true.

    A frame with no sample in its interval falls back to the latest sample within ``max_age_ns``,
    so a contact sensor slower than the frame rate still fills every frame.

    Shape: stamps (n,), flags (n, k) in {0, 1}, grid (f,) -> (f, k), (f,), (f,).
    """
    fallback, valid, age = latest(stamps, flags, grid, max_age_ns)
    hi = np.searchsorted(stamps, grid, side="right")
    lo = np.searchsorted(stamps, grid - period_ns, side="right")
    csum = np.concatenate([np.zeros((1, flags.shape[1])), np.cumsum(flags > 0.5, axis=0)], axis=0)
    in_interval = hi > lo
    hits = (csum[hi] - csum[lo]) > 0
    out = np.where(in_interval[:, None], hits, fallback > 0.5).astype(np.float64)
    valid = in_interval | valid
    age = np.where(in_interval, 0, age)
    return np.where(valid[:, None], out, 0.0), valid, age


def frame_grid(t0_ns: int, t_end_ns: int, period_ns: int) -> np.ndarray:
    """Exact grid ``t0 + k * period`` for all k with the time at most ``t_end``. Shape: (f,)."""
    if t_end_ns < t0_ns:
        return np.zeros(0, dtype=np.int64)
    return t0_ns + period_ns * np.arange((t_end_ns - t0_ns) // period_ns + 1, dtype=np.int64)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges ``[a, b)`` of consecutive True values."""
    if not len(mask):
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))
