"""Counts of frames and transitions as messages write them (the inverse of :func:`rwmu_data.mix.parse_budget`)."""

from __future__ import annotations


def fmt_count(n: int) -> str:
    """1234567 -> '1.23M', 800000 -> '800k', 156 -> '156'."""
    if n >= 1_000_000:
        return f"{n / 1e6:.3g}M"
    if n >= 1_000:
        return f"{n / 1e3:.3g}k"
    return str(n)


__all__ = ["fmt_count"]
