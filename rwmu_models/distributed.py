"""Data-parallel world-model training over processes launched by ``torchrun`` (one process per device).

Run it on one machine with W processes (W GPUs, or W CPU processes with the gloo backend)::

    torchrun --standalone --nproc_per_node 2 -m cli.train world-model --dataset NAME@vN --device cuda
    torchrun --standalone --nproc_per_node 2 --no-python rwmu-train world-model --dataset NAME@vN

and on several machines with torchrun's rendezvous options (``--nnodes 2 --node_rank K --rdzv_endpoint HOST:PORT``);
``--out`` must then be a folder every node sees (a shared file system), since every rank reads ``last.pt`` on
``--resume``. Without torchrun (no ``WORLD_SIZE`` > 1 in the environment) nothing changes: every helper here is a
no-op and ``rwmu-train world-model`` runs as one process.

What W processes change (``WorldModelTrainer``):

- ``TrainConfig.batch_size`` stays the effective batch of one optimizer step: each rank draws
  ``batch_size / W`` windows (it must divide), so a preset's batch and learning rate keep their meaning
  whatever W is, and a run may be resumed on another W.
- Gradients are averaged over ranks after ``backward`` by one all-reduce of all gradients flattened into a
  single buffer (the step's loss metrics ride in the same buffer). ``DistributedDataParallel`` does not fit:
  its reducer is armed only by ``DDP.forward``, while training calls ``WorldModel.forecast``; and parameters
  unused by a loss variant (the log-std bounds under ``loss="mse"``) would need ``find_unused_parameters``.
  The model is small (about 1M parameters), so overlapping communication with backward would save little.
  Without bootstrap the averaged gradient equals the gradient on the union of the ranks' windows; with it,
  each rank weighs its own windows (a mean of per-rank bootstrap means, each head's weights drawn per rank).
- Each rank draws its own windows, bootstrap weights and feedback noise: rank 0 from the generators a single
  process uses (``seed``, ``seed + 1``), rank r > 0 from seeds derived from ``(seed, r)`` by
  :func:`rank_seed` (``seed + r`` would make rank 1's window draws replay rank 0's noise stream).
- The initial weights and buffers are broadcast from rank 0; as every rank then applies the same averaged
  gradient, the replicas stay identical.
- Validation is split over ranks (rank r scores its share of the fixed validation windows) and the sums are
  all-reduced, so every rank holds the same metrics and takes the same best-checkpoint decision.
- Only rank 0 writes checkpoints, ``run.json`` and TensorBoard scalars, and shows progress. A checkpoint keeps
  every rank's generator states (``rng["ranks"]``), so resuming on the same W continues exactly; on another W,
  ranks r > 0 restart their streams from ``(seed, r, iteration)``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import timedelta
from typing import Any

import numpy as np
import torch
from torch import distributed as dist

from rwmu_models.errors import ModelError

log = logging.getLogger(__name__)


def launched() -> bool:
    """Whether this process was started by ``torchrun`` (or alike) as one of several (``WORLD_SIZE`` > 1)."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1 and "RANK" in os.environ


def active() -> bool:
    """Whether a process group with more than one process is initialized."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    """This process's global rank (0 without a process group)."""
    return dist.get_rank() if active() else 0


def world_size() -> int:
    """Number of processes W (1 without a process group)."""
    return dist.get_world_size() if active() else 1


def local_rank() -> int:
    """This process's rank on its machine (``LOCAL_RANK``; 0 outside torchrun): which GPU it drives."""
    return int(os.environ.get("LOCAL_RANK", "0")) if launched() else 0


def is_main() -> bool:
    """Whether this process writes files and prints (rank 0, or the only process)."""
    return rank() == 0


def barrier() -> None:
    """Wait for every process (no-op for one)."""
    if active():
        dist.barrier()


def all_reduce_sum(tensor: torch.Tensor) -> torch.Tensor:
    """Sum ``tensor`` over processes, in place; returns it."""
    if active():
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
    return tensor


def all_reduce_mean(tensor: torch.Tensor) -> torch.Tensor:
    """Average ``tensor`` over processes, in place; returns it."""
    if active():
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
        tensor.div_(dist.get_world_size())
    return tensor


def all_reduce_mean_(tensors: Sequence[torch.Tensor]) -> None:
    """Average several tensors (e.g. every gradient) over processes with one all-reduce of a flat buffer.

    Every process must pass tensors of the same shapes in the same order; dtypes are promoted to the first's.
    """
    if not active() or not tensors:
        return
    flat = torch.cat([t.reshape(-1).to(tensors[0].dtype) for t in tensors])
    all_reduce_mean(flat)
    for t, part in zip(tensors, flat.split([t.numel() for t in tensors]), strict=True):
        t.copy_(part.view_as(t))


def broadcast_module_(module: torch.nn.Module, src: int = 0) -> None:
    """Copy rank ``src``'s parameters and buffers into every process's ``module``, in place."""
    if not active():
        return
    with torch.no_grad():
        for t in [*module.parameters(), *module.buffers()]:
            dist.broadcast(t.data, src=src)


def all_gather_object(obj: Any) -> list[Any]:
    """Every process's ``obj`` (picklable), in rank order; ``[obj]`` for one process."""
    if not active():
        return [obj]
    out: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(out, obj)
    return out


def rank_seed(seed: int, rank_: int | None = None, *extra: int) -> int:
    """The seed of rank ``rank_``'s random streams: ``seed`` itself on rank 0 (a single process is unchanged).

    Ranks r > 0 (and any ``extra`` words, e.g. an iteration) get a 32-bit seed hashed from ``(seed, r, *extra)``
    by NumPy's ``SeedSequence``, so streams of different ranks (and of ``seed`` and ``seed + 1``) do not overlap.
    """
    r = rank() if rank_ is None else rank_
    if r == 0 and not extra:
        return seed
    return int(np.random.SeedSequence([seed, r, *extra]).generate_state(1)[0])


def resolve_device(device: str) -> str:
    """The device this process trains on: under torchrun, ``cuda`` means ``cuda:LOCAL_RANK``.

    Raises:
        ModelError: a fixed ``cuda:N`` under torchrun (every process would drive the same GPU), or fewer
            visible GPUs than processes on this machine.
    """
    dev = torch.device(device)
    if dev.type != "cuda" or not launched():
        return device
    if dev.index is not None:
        raise ModelError(f"--device {device} under torchrun would put every process on one GPU; pass --device "
                         "cuda and each process takes the GPU of its LOCAL_RANK")
    count = torch.cuda.device_count()
    if local_rank() >= count:
        raise ModelError(f"process LOCAL_RANK {local_rank()} has no GPU: {count} visible here; start at most {count} "
                         "processes per machine (torchrun --nproc_per_node) or train with --device cpu")
    return f"cuda:{local_rank()}"


@contextmanager
def process_group(device: str = "cpu", *, timeout_s: float | None = None) -> Iterator[str]:
    """Join the torchrun process group for the duration of the block (a no-op for a single process).

    The backend is NCCL for a CUDA device and gloo otherwise; a CUDA process binds its ``LOCAL_RANK`` GPU.
    A group initialized by the caller is used as it is and left open.

    Args:
        device: the requested training device (``cpu``, ``cuda``).
        timeout_s: how long a collective waits for the other processes; None: torch's default.

    Yields:
        The device this process trains on (:func:`resolve_device`).
    """
    dev = resolve_device(device)
    if not launched() or (dist.is_available() and dist.is_initialized()):
        yield dev
        return
    cuda = torch.device(dev).type == "cuda"
    if cuda:
        torch.cuda.set_device(dev)
    backend = "nccl" if cuda else "gloo"
    kwargs = {"timeout": timedelta(seconds=timeout_s)} if timeout_s is not None else {}
    dist.init_process_group(backend, **kwargs)
    log.info("rank %d of %d (local rank %d) on %s, backend %s", rank(), world_size(), local_rank(), dev, backend)
    try:
        yield dev
    finally:
        dist.destroy_process_group()
