"""Fuzz ingest and inspect with damaged copies of a demo log, over four MCAP layouts; print the tally.

    python scripts/fuzz_logs.py --mutants 5000 --seed 1
    python scripts/fuzz_logs.py --mutants 500 --layouts zstd-crc,lz4-crc

Each mutant is one bit flip, byte-range overwrite, truncation, duplicated or deleted record of the demo log
(``rwmu-data demo``'s writer) in one layout (see :mod:`rwmu_data.log_fuzz`). Exit 1 if any mutant crashed,
or changed frames silently in a log with CRCs.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

from rwmu_data.demo import DemoLogConfig, write_demo_log
from rwmu_data.ingest import IngestConfig
from rwmu_data.log_fuzz import LAYOUTS, OUTCOMES, fuzz, write_layout
from rwmu_data.profile import load_profile

CHECKED = ("zstd-crc", "lz4-crc")
"""Layouts whose chunks carry CRCs: a silent change in them is a bug."""


def layouts(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in LAYOUTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"layouts must be among {', '.join(LAYOUTS)}, got {text!r}")
    return names


def positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return int(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mutants", type=positive, default=1000, help="mutants in all, shared by the layouts "
                                                                  "(default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the demo log and of the mutations (default: 0)")
    p.add_argument("--layouts", type=layouts, default=list(LAYOUTS),
                   help=f"comma-separated, among {', '.join(LAYOUTS)} (default: all)")
    p.add_argument("--duration-s", type=float, default=0.6, help="seconds of demo log (default: %(default)s)")
    p.add_argument("--chunk-kb", type=positive, default=8, help="chunk size of chunked layouts (default: 8)")
    args = p.parse_args(argv)
    logging.disable(logging.WARNING)  # every mutant warns about its damage; the tally is the output
    profile = load_profile("anymal_d")
    config = IngestConfig(min_frames=5)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="rwmu-fuzz-") as tmp:
        work = Path(tmp)
        demo = write_demo_log(work / "demo.mcap", profile,
                              DemoLogConfig(duration_s=args.duration_s, habits="real", seed=args.seed))
        logs = {name: write_layout(demo, work / f"demo-{name}.mcap", name, chunk_size=args.chunk_kb * 1024)
                for name in args.layouts}
        tally = fuzz(logs, profile, args.mutants, args.seed, work, config,
                     progress=lambda done, n: print(f"  {done:,} of {n:,} mutants, {time.perf_counter() - t0:.0f} s",
                                                    flush=True))
    crashes, silent = tally.total("crash"), tally.total("silent")
    print(f"mutants run:     {tally.total():,} in {time.perf_counter() - t0:.0f} s "
          f"(slowest mutant {tally.slowest_s:.2f} s)")
    print(f"crashes:         {crashes:,}")
    print(f"silent changes:  {silent:,} ({sum(tally.counts[n]['silent'] for n in tally.counts if n in CHECKED):,} "
          "in logs with CRCs; the others' reports say damage cannot be detected)")
    print(f"unflagged:       {tally.unflagged_silent:,} (silent changes whose report did not say damage is undetectable)")
    print(f"reported damage: {tally.total('reported'):,}")
    print(f"identical:       {tally.total('identical'):,}")
    print(f"project errors:  {tally.total('error'):,}")
    print("per layout:      " + "  ".join(OUTCOMES))
    for name, row in tally.counts.items():
        print(f"  {name:12s}   " + "  ".join(f"{row[o]:>{len(o)}}" for o in OUTCOMES))
    for line in tally.examples:
        print(f"  {line}")
    bad = crashes + sum(tally.counts[n]["silent"] for n in tally.counts if n in CHECKED) + tally.unflagged_silent
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
