"""What every rwmu command shares: the catalog option, logging set-up and user-facing errors."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path


def add_catalog_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--catalog", type=Path, default=None,
                   help="catalog folder (default: $RWMU_CATALOG, else ~/.cache/rwmu/catalog)")


def fmt_count(n: int) -> str:
    """1234567 -> '1.23M', 800000 -> '800k'."""
    if n >= 1_000_000:
        return f"{n / 1e6:.3g}M"
    if n >= 1_000:
        return f"{n / 1e3:.3g}k"
    return str(n)


def run_main(fn: Callable[[], int | None]) -> int:
    """Run a command: warnings as one line each, user errors as one line and exit code 2, no traceback."""
    from rwmu_data.errors import RwmuError

    logging.basicConfig(level=os.environ.get("RWMU_LOG", "WARNING"), format="%(levelname)s: %(message)s")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # datasets are local; never reach for a hub
    try:
        return int(fn() or 0)
    except RwmuError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing half-written was kept", file=sys.stderr)
        return 130
