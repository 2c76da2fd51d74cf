"""Data-layer benchmarks: ingest vs raw MCAP decode, dataset write paths, mixing 1M transitions.

    python bench/bench_data.py                       # defaults: 120 s log, 100k-frame write, 1M mix
    python bench/bench_data.py --mix-frames 0        # skip the (slow) mix part

Prints a table and writes bench/out/bench_data.json. Timings drift on shared machines: compare the
ratios printed here, which are measured in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Episode, write_lerobot
from rwmu_data.demo import DemoLogConfig, write_demo_log
from rwmu_data.ingest import read_log
from rwmu_data.profile import load_profile


def raw_decode(path: Path) -> tuple[int, float]:
    """Every message decoded with mcap + mcap-ros2-support, nothing else: the baseline."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t, n = time.perf_counter(), 0
    with open(path, "rb") as f:
        for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=False):
            n += 1
    return n, time.perf_counter() - t


def bench_ingest(tmp: Path, seconds: float) -> dict:
    path = tmp / "real.mcap"
    write_demo_log(path, "anymal_d", DemoLogConfig(duration_s=seconds, habits="real"))
    profile = load_profile("anymal_d")
    n, t_raw = raw_decode(path)
    t = time.perf_counter()
    episodes, _ = read_log(path, profile)
    t_ingest = time.perf_counter() - t
    return {"log_s": seconds, "messages": n, "frames": sum(len(e) for e in episodes),
            "raw_decode_msgs_per_s": n / t_raw, "ingest_msgs_per_s": n / t_ingest, "ingest_vs_raw": t_raw / t_ingest}


def synthetic_episodes(profile, frames: int, length: int = 1000, domain: str = "sim", seed: int = 0):
    rng = np.random.default_rng(seed)
    left, i = frames, 0
    while left > 0:
        n = min(length, left)
        data = {k: rng.normal(size=(n, f.dim)).astype(np.float32) for k, f in profile.features.items()}
        done = np.zeros(n, dtype=bool)
        done[-1] = i % 5 == 0
        data[DONE_KEY] = done
        yield Episode(data=data, meta={"domain": domain, "source": {"file": f"{domain}{i}.mcap", "sha256": "0" * 64}})
        left -= n
        i += 1


def bench_write(tmp: Path, frames: int) -> dict:
    profile = load_profile("anymal_d")
    out = {"frames": frames}
    for fast in (True, False):
        t = time.perf_counter()
        write_lerobot(tmp / f"w{fast}", profile, synthetic_episodes(profile, frames), "rwmu/bench", fast=fast)
        out["save_episode_fast" if fast else "save_episode_lerobot"] = frames / (time.perf_counter() - t)
    # lerobot's per-frame path, on a tenth of the frames.
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rwmu_data.dataset import lerobot_features

    n = max(frames // 10, 1000)
    ds = LeRobotDataset.create(repo_id="rwmu/slow", fps=50, features=lerobot_features(profile), root=tmp / "slow",
                               use_videos=False, video_backend="pyav")
    t = time.perf_counter()
    for ep in synthetic_episodes(profile, n):
        for k in range(len(ep)):
            frame = {key: ep.data[key][k] for key in profile.features}
            frame[DONE_KEY] = ep.data[DONE_KEY][k:k + 1]
            frame["task"] = profile.task
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    out["add_frame"] = n / (time.perf_counter() - t)
    return out


def bench_mix(tmp: Path, frames: int) -> dict:
    profile = load_profile("anymal_d")
    catalog = Catalog(tmp / "catalog")
    t = time.perf_counter()
    sim_n, real_n = int(frames * 0.9), int(frames * 0.3)  # sources larger than the budgets
    catalog.create("bench-sim", profile, synthetic_episodes(profile, sim_n, domain="sim", seed=1),
                   {"kind": "ingest", "sources": []})
    catalog.create("bench-real", profile, synthetic_episodes(profile, real_n, domain="real", seed=2),
                   {"kind": "ingest", "sources": []})
    t_sources = time.perf_counter() - t
    sim_b, real_b = int(frames * 0.8), frames - int(frames * 0.8)
    cmd = [sys.executable, "-m", "cli.data", "mix", "--sim", str(sim_b), "--real", str(real_b),
           "--catalog", str(catalog.root), "--name", "bench-mix"]
    t = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=Path(__file__).resolve().parents[1], stdout=subprocess.DEVNULL)
    t_mix = time.perf_counter() - t
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"frames": frames, "sources_frames": sim_n + real_n, "sources_write_frames_per_s": (sim_n + real_n) / t_sources,
            "mix_s": t_mix, "mix_peak_rss_mb": peak_mb}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ingest-seconds", type=float, default=120.0, help="length of the real-like log to ingest")
    p.add_argument("--write-frames", type=int, default=100_000)
    p.add_argument("--mix-frames", type=int, default=1_000_000, help="0 skips the mix benchmark")
    args = p.parse_args()
    results = {"cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        os.environ["HF_HOME"] = str(tmp / "hf")
        results["ingest"] = r = bench_ingest(tmp, args.ingest_seconds)
        print(f"ingest   {r['messages']:,} messages ({r['log_s']:g} s real-like log) -> {r['frames']:,} frames: "
              f"{r['ingest_msgs_per_s']:,.0f} msg/s vs raw mcap-ros2 decode {r['raw_decode_msgs_per_s']:,.0f} msg/s "
              f"= {100 * r['ingest_vs_raw']:.0f}%")
        if args.write_frames:
            results["write"] = w = bench_write(tmp, args.write_frames)
            print(f"write    {w['frames']:,} frames: save_episode (rwmu fast path) {w['save_episode_fast']:,.0f} frames/s, "
                  f"save_episode (lerobot as is) {w['save_episode_lerobot']:,.0f}, add_frame {w['add_frame']:,.0f}")
        if args.mix_frames:
            results["mix"] = m = bench_mix(tmp, args.mix_frames)
            print(f"mix      {m['frames']:,} frames (80:20 from {m['sources_frames']:,}): {m['mix_s']:.1f} s, "
                  f"peak RSS {m['mix_peak_rss_mb']:,.0f} MB; sources written at {m['sources_write_frames_per_s']:,.0f} "
                  "frames/s")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "bench_data.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
