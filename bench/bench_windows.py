"""How fast WindowSampler draws training windows, against how fast a training step consumes them.

Builds an in-memory dataset of anymal_d widths (``--frames`` transitions, episodes of ~1000 frames,
some ending in a failure), times the sampler's build and ``sample()`` for history 32 + forecast 8,
then one forward + backward + Adam step of a stand-in world model of the paper's size
(GRU, input 45 + 12, hidden 256, 2 layers) on a batch of the same shape.

    PYTHONPATH=. python bench/bench_windows.py --frames 1000000 --batch 1024 --iters 50 [--device cuda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rwmu_data.dataset import DONE_KEY, Frames
from rwmu_data.windows import WindowConfig, WindowSampler

WIDTHS = {"observation.state": 45, "observation.privileged": 8, "observation.command": 3, "action": 12}


def synthetic_frames(num_frames: int, fail_rate: float = 0.1, seed: int = 0) -> Frames:
    """Random float32 frames in episodes of 900..1100 frames; ``fail_rate`` of them end in a failure."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(900, 1101, size=num_frames // 900 + 1)
    ends = np.cumsum(lengths)
    lengths = lengths[: np.searchsorted(ends, num_frames) + 1]
    lengths[-1] -= lengths.sum() - num_frames
    starts = np.cumsum(lengths) - lengths
    done = np.zeros(num_frames, dtype=bool)
    done[(starts + lengths - 1)[rng.random(len(lengths)) < fail_rate]] = True
    cols = {k: rng.standard_normal((num_frames, d), dtype=np.float32) for k, d in WIDTHS.items()}
    cols[DONE_KEY] = done
    cols["episode_index"] = np.repeat(np.arange(len(lengths)), lengths)
    cols["frame_index"] = np.arange(num_frames) - np.repeat(starts, lengths)
    return Frames(columns=cols, episodes=[{"episode_index": i, "length": int(n)} for i, n in enumerate(lengths)])


def timed(fn, iters: int, device: torch.device) -> float:
    """Mean seconds per call of ``fn`` after one warm-up call."""
    fn()
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    sync()
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    sync()
    return (time.perf_counter() - t0) / iters


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000, help="transitions in the synthetic dataset")
    ap.add_argument("--batch", type=int, default=1024, help="windows per batch")
    ap.add_argument("--iters", type=int, default=50, help="timed sample() calls")
    ap.add_argument("--train-iters", type=int, default=5, help="timed training steps")
    ap.add_argument("--device", default="cpu", help="torch device for the sampler and the training step")
    args = ap.parse_args()
    device = torch.device(args.device)

    t0 = time.perf_counter()
    frames = synthetic_frames(args.frames)
    print(f"synthetic dataset: {len(frames):,} frames, {len(frames.episodes)} episodes, "
          f"{int(frames.columns[DONE_KEY].sum())} failures ({time.perf_counter() - t0:.2f} s)")

    cfg = WindowConfig(history=32, forecast=8, batch_size=args.batch, device=args.device)
    t0 = time.perf_counter()
    sampler = WindowSampler(frames, cfg)
    if device.type == "cuda":
        torch.cuda.synchronize()
    print(f"sampler build: {time.perf_counter() - t0:.3f} s ({sampler.num_windows:,} valid windows)")

    s_sample = timed(sampler.sample, args.iters, device)
    sample_rate = args.batch / s_sample
    print(f"sample(): {s_sample * 1e3:.3f} ms per batch of {args.batch} x {cfg.length} -> {sample_rate:,.0f} windows/s")

    model = torch.nn.GRU(45 + 12, 256, num_layers=2, batch_first=True).to(device)
    head = torch.nn.Linear(256, 45).to(device)
    opt = torch.optim.Adam([*model.parameters(), *head.parameters()], lr=1e-3)
    batch = sampler.sample()
    x = torch.cat([batch["observation.state"], batch["action"]], dim=-1)  # (batch, 40, 57)
    target = batch["observation.state"]

    def train_step():
        opt.zero_grad(set_to_none=True)
        out, _ = model(x)
        loss = torch.nn.functional.mse_loss(head(out), target)
        loss.backward()
        opt.step()

    s_train = timed(train_step, args.train_iters, device)
    train_rate = args.batch / s_train
    print(f"train step (GRU 57->256x2, MSE, Adam): {s_train * 1e3:.1f} ms per batch -> {train_rate:,.0f} windows/s")
    print(f"ratio sampler / train step: {sample_rate / train_rate:.1f}x (requirement: >= 10x)")
    print(f"device: {device}, torch threads: {torch.get_num_threads()}")


if __name__ == "__main__":
    main()
