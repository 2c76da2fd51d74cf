"""World-model checkpoints: one ``torch.save`` file of tensors and plain data, read with ``weights_only=True``.

A training run's folder::

    OUT/
    ├── last.pt     model, optimizer, iteration, RNG states: what ``--resume`` continues from
    ├── best.pt     the same at the best validation loss so far
    ├── run.json    configs, lineage and the latest metrics, for people (the .pt files hold the same)
    └── tb/         TensorBoard scalars

Each ``.pt`` holds::

    format            "rwmu-world-model/1"
    model_config      WorldModelConfig.to_dict()
    train_config      TrainConfig.to_dict()
    model             state_dict (weights and normalization buffers)
    optimizer         Adam state_dict, or None
    iteration         completed optimizer steps
    rng               {"sample": ByteTensor, "noise": ByteTensor}: window draws; bootstrap and feedback noise
    best_val          best validation loss so far
    metrics           latest validation metrics (str -> float)
    lineage           dataset name@vN, content hash, episodes of each split, tool versions
    model_sha256      sha256 over the model's tensors (names and bytes), checked on load: flipped bytes fail

Files are written to a temporary name and renamed: a crash never leaves a half checkpoint.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch

from rwmu_data.files import atomic_write
from rwmu_models.config import WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.model import WorldModel

FORMAT = "rwmu-world-model/1"


def tensors_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """sha256 over a state dict's names and raw bytes, in name order: what a checkpoint's weights hash to."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(name.encode() + b"\0" + str(t.dtype).encode() + str(tuple(t.shape)).encode() + b"\0")
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def check_sha256(path: Path, tensors: dict[str, torch.Tensor], recorded: str | None, error: type[Exception]) -> None:
    """Raise ``error`` when the tensors do not hash to what the file recorded (files without a hash pass)."""
    if recorded is not None and tensors_sha256(tensors) != recorded:
        raise error(f"{path}: its weights do not match the sha256 recorded when it was saved (the file was damaged "
                    "or edited); restore it or train it again")


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Write a checkpoint dict (see the module docstring) atomically, with the hash of its model's weights."""
    extra = {"model_sha256": tensors_sha256(payload["model"])} if "model" in payload else {}
    atomic_write(path, lambda tmp: torch.save({"format": FORMAT, **payload, **extra}, tmp))


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint as data (``weights_only=True``: no code runs).

    Raises:
        ModelError: the file is missing, unreadable, or not an rwmu world-model checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"no checkpoint at {path}; train one with `rwmu-train world-model --dataset NAME@vN`")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for damaged or foreign files
        raise ModelError(f"{path} is not a readable checkpoint ({type(e).__name__}: {e}); "
                         "delete it or point to another file") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ModelError(f"{path} is not an rwmu world-model checkpoint (format {found!r}, expected {FORMAT!r})")
    return ckpt


def load_world_model(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[WorldModel, dict[str, Any]]:
    """Rebuild the model of a checkpoint, in eval mode.

    Returns:
        (model, checkpoint dict) — the dict carries ``lineage``, ``train_config``, ``metrics``.
    """
    ckpt = load_checkpoint(path, map_location)
    missing = [k for k in ("model_config", "model") if k not in ckpt]
    if missing:
        raise ModelError(f"{path}: a world-model checkpoint without {', '.join(missing)}; it was not written by "
                         "`rwmu-train world-model` (or was cut short): train again or use its best.pt / last.pt")
    check_sha256(Path(path), ckpt["model"], ckpt.get("model_sha256"), ModelError)
    try:
        model = WorldModel(WorldModelConfig.from_dict(ckpt["model_config"]))
        model.load_state_dict(ckpt["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise ModelError(f"{path}: its model_config and weights do not build a world model ({type(e).__name__}: "
                         f"{str(e)[:200]})") from None
    return model.to(map_location).eval(), ckpt
