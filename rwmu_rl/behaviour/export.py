"""Exporting a policy for deployment: TorchScript or ONNX, with the observation layout written beside it.

The exported graph maps (batch, obs_dim) float32 observations to (batch, num_actions) mean actions (48 -> 12
for the quadruped, 35 -> 7 for the arm), the observation normalizer included; a robot applies
``targets = default_pose + action_scale * action`` (both in the layout file). Observation order: the quadruped's
:func:`rwmu_rl.tasks.velocity.observations.observation_slices`; the arm's :data:`REACH_OBSERVATION` (its
franka_reach ``observation.state``, the target pose, the last action).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Literal

import torch

from rwmu_data.files import atomic_write
from rwmu_rl.behaviour.ppo import PolicyError, load_policy
from rwmu_rl.tasks.registry import TASKS
from rwmu_rl.tasks.velocity.observations import observation_slices

REACH_OBSERVATION = {"joint_pos": slice(0, 7), "joint_vel": slice(7, 14), "ee_pos_w": slice(14, 17),
                     "ee_quat_w": slice(17, 21), "command": slice(21, 28), "last_action": slice(28, 35)}
"""Where each entry sits in the reach-franka policy observation (:class:`rwmu_rl.envs.reach_env.ReachEnv`)."""


class DeployedPolicy(torch.nn.Module):
    """Our own deployment graph: observation normalizer, then the actor MLP, whose output is the mean action.

    Built from the actor's public parts (``obs_normalizer``, ``mlp``) instead of rsl_rl's export helpers, whose
    signatures change between releases (``as_onnx(verbose=...)`` went away in rsl-rl-lib 5.5.2).
    """

    def __init__(self, policy):
        super().__init__()
        actor = policy.actor
        if not (hasattr(actor, "mlp") and hasattr(actor, "obs_normalizer")):
            raise PolicyError(f"this {policy.meta.get('algorithm', 'policy')} checkpoint has no exportable PPO actor "
                              "(an MLP with an observation normalizer); export supports PPO policies")
        self.obs_normalizer = copy.deepcopy(actor.obs_normalizer).cpu().eval()
        self.mlp = copy.deepcopy(actor.mlp).cpu().eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.obs_normalizer(obs))


def export_policy(policy_path: str | Path, out: str | Path, fmt: Literal["onnx", "torchscript"] = "onnx") -> Path:
    """Write ``out`` (the model) and ``out`` + ``.json`` (observation layout, action mapping, provenance)."""
    policy = load_policy(policy_path)
    out = Path(out)
    obs_dim, num_actions = policy.meta["obs_dim"], policy.meta["num_actions"]
    if fmt not in ("onnx", "torchscript"):
        raise PolicyError(f"`format` must be 'onnx' or 'torchscript', got {fmt!r}")
    model = DeployedPolicy(policy)
    with torch.no_grad():
        got, want = model(torch.zeros(2, obs_dim)), policy(torch.zeros(2, obs_dim).to(next(policy.parameters()).device))
    if got.shape != (2, num_actions) or not torch.allclose(got, want.cpu(), atol=1e-5):
        raise PolicyError(f"{policy_path}: the actor's MLP output {tuple(got.shape)} is not its mean action "
                          f"(2, {num_actions}); export supports Gaussian PPO actors with a state-independent std")

    def write(tmp: Path) -> None:
        if fmt == "torchscript":
            torch.jit.save(torch.jit.script(model), str(tmp))
        else:  # the TorchScript-based exporter: it needs only `onnx`, and this graph is a plain MLP
            torch.onnx.export(model, (torch.zeros(1, obs_dim),), str(tmp), input_names=["obs"],
                              output_names=["actions"], dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
                              dynamo=False)

    atomic_write(out, write)
    task = TASKS.get(policy.meta.get("task", "anymal-velocity"))
    slices = REACH_OBSERVATION if task is not None and task.kind == "reach" else observation_slices(num_actions)
    layout = {"input": "obs", "output": "actions", "obs_dim": obs_dim, "num_actions": num_actions,
              "observation": {k: [v.start, v.stop] for k, v in slices.items()},
              "targets": "default_pose + action_scale * actions (rad, profile joint order)",
              "default_pose": policy.meta["default_pose"], "action_scale": policy.meta["action_scale"],
              "source": str(policy_path), "meta": policy.meta}
    out.with_name(out.name + ".json").write_text(json.dumps(layout, indent=2))
    return out
