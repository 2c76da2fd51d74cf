"""What every rwmu command shares: the catalog option, logging set-up and user-facing errors."""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path


def add_catalog_arg(p: argparse.ArgumentParser, top: bool = False) -> None:
    """``--catalog DIR``, before the command (``top``) or after it; after wins, absent leaves the top's value."""
    p.add_argument("--catalog", type=Path, default=None if top else argparse.SUPPRESS,
                   help="catalog folder (default: $RWMU_CATALOG, else ~/.cache/rwmu/catalog)")


def positive_seconds(text: str) -> float:
    """argparse type: a finite number > 0 (not 0, negative, nan or inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def assignment(text: str) -> tuple[str, str]:
    """argparse type: ``NAME=VALUE`` (e.g. ``--topic imu=/sensors/imu``) -> (NAME, VALUE); collect with ``dict()``."""
    name, sep, value = text.partition("=")
    if not (sep and name and value):
        raise argparse.ArgumentTypeError(f"must be NAME=VALUE, got {text!r}")
    return name, value


def seed(text: str) -> int:
    """argparse type: a whole number >= 0."""
    if not text.strip().isdigit():
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return int(text)


def port(text: str) -> int:
    """argparse type: a TCP port, 1..65535."""
    if not text.strip().isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"must be a TCP port in 1..65535, got {text!r}")
    return int(text)


def run_main(fn: Callable[[], int | None]) -> int:
    """Run a command: warnings as one line each, user errors as one line and exit code 2, no traceback."""
    from rwmu_data.errors import RwmuError

    logging.basicConfig(level=os.environ.get("RWMU_LOG", "WARNING"), format="%(levelname)s: %(message)s")
    signal.signal(signal.SIGTERM, _interrupt)  # a `kill` cleans up like Ctrl-C: temporaries removed, exit 143
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # datasets are local; never reach for a hub
    try:
        return int(fn() or 0)
    except RwmuError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print("interrupted; nothing half-written was kept", file=sys.stderr)
        return 143 if "SIGTERM" in str(e) else 130
    except BrokenPipeError:  # `rwmu-data info ... | head`: the reader left; not an error
        sys.stderr.close()
        return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt("SIGTERM")
