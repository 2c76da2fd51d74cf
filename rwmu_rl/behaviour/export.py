"""Exporting a policy for deployment: TorchScript or ONNX, with the observation layout written beside it.

The exported graph maps (batch, 48) float32 observations to (batch, 12) mean actions, the observation
normalizer included; a robot applies ``targets = default_pose + action_scale * action`` (both in the
layout file). Observation order: :func:`rwmu_rl.tasks.velocity.observations.observation_slices`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Literal

import torch

from rwmu_rl.behaviour.ppo import PolicyError, load_policy
from rwmu_rl.tasks.velocity.observations import observation_slices


def export_policy(policy_path: str | Path, out: str | Path, fmt: Literal["onnx", "torchscript"] = "onnx") -> Path:
    """Write ``out`` (the model) and ``out`` + ``.json`` (observation layout, action mapping, provenance)."""
    policy = load_policy(policy_path)
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    obs_dim, num_actions = policy.meta["obs_dim"], policy.meta["num_actions"]
    if fmt == "torchscript":
        torch.jit.save(torch.jit.script(policy.actor.as_jit().to("cpu")), str(tmp))
    elif fmt == "onnx":
        model = policy.actor.as_onnx(verbose=False).to("cpu").eval()
        # The TorchScript-based exporter: it needs only `onnx`, and this graph is a plain MLP.
        torch.onnx.export(model, torch.zeros(1, obs_dim), str(tmp), input_names=["obs"], output_names=["actions"],
                          dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}}, dynamo=False)
    else:
        raise PolicyError(f"`format` must be 'onnx' or 'torchscript', got {fmt!r}")
    os.replace(tmp, out)
    layout = {"input": "obs", "output": "actions", "obs_dim": obs_dim, "num_actions": num_actions,
              "observation": {k: [v.start, v.stop] for k, v in observation_slices(num_actions).items()},
              "targets": "default_pose + action_scale * actions (rad, profile joint order)",
              "default_pose": policy.meta["default_pose"], "action_scale": policy.meta["action_scale"],
              "source": str(policy_path), "meta": policy.meta}
    out.with_name(out.name + ".json").write_text(json.dumps(layout, indent=2))
    return out
