"""A model-based walking controller for the G1-like humanoid (``g1-velocity``), used as a behaviour policy.

Velocity command in, joint position targets out at the control rate (50 Hz), in the task's action convention
(``targets = default_pose + action_scale * action``), tracked by the robot's own PD loop as a learned policy's
actions are. Per step, for every env at once:

1. **State in the observation.** The gait phase is an integer ``k`` in ``0 .. cycle_steps - 1``; the controller
   writes ``clock_amplitude * (cos, sin)(2 pi k / cycle_steps)`` as the actions of the two wrist yaw joints
   (``CLOCK_JOINTS``: 5 Nm motors carrying 0.35 kg hands), reads it back from the observation's ``last_action`` and
   rounds it to the lattice before adding one. The velocity reference (the command clipped to ``max_speed`` and
   rate-limited by ``accel_mps2``, ``yaw_accel_radps2``) is carried the same way by three more wrist joints
   (``REFERENCE_JOINTS``). So the policy is a pure function of the observation: no hidden per-env state, any subset
   of envs can be passed in any order (``rwmu-data collect`` splits the batch by policy), and a reset (the env zeroes
   ``last_action``) restarts the gait at ``k = 0`` from a standing reference. Action noise below half a lattice
   step (``clock_amplitude * sin(pi / cycle_steps)``, 0.13 at the defaults) does not move the clock; noise on the
   reference is pulled back toward the command at the ramp rate.
2. **Footsteps.** Left swings in the first half of the cycle, right in the second. Each ankle target, relative to
   its standing position in the level heading frame: the stance foot slides back by the stride
   ``stride_gain * v_ref * T_step`` over its half (which drives the pelvis at ``v_ref``); the swing foot moves from
   ``-stride / 2`` to ``stride / 2 + k_vel (v - v_ref)`` (Raibert's landing correction) on a cosine profile and
   lifts ``swing_height_m * sin(pi s)``. The yaw reference turns both feet about the pelvis (plus ``k_yaw_rate``
   on the swing foot from the yaw-rate error). Both feet move back by ``lean_s * v_ref`` (so the centre of mass
   stays over the short foot at speed) and by ``k_vel_stance (v_ref - v)`` (a lean that corrects speed errors).
3. **Balance.** Roll and pitch come from the observed projected gravity, their rates from the observed angular
   velocity. The swing foot's target is rotated into the tilted pelvis frame (it lands where it was placed, flat);
   the stance foot's target is rotated the other way by ``k_tilt`` times the tilt plus ``k_tilt_rate`` times its
   rate, which makes the stance hip push the pelvis upright.
4. **IK.** :class:`~rwmu_rl.behaviour.walker_kinematics.LegKinematics` solves each ankle pose; waist and arms hold
   the default pose (action 0) but for the five wrist joints that carry the state.

The gains were tuned on ``sim`` with its dynamics randomisation (``sim_domain(randomize="dynamics")``: latency 0-2
steps, friction, payload, motor strength), never on ``real`` (docs/experiments/006-humanoid-walking-plan.md).

The checkpoint is the policy file every learner writes (:func:`rwmu_rl.policy_io.save_policy`, weights only): the
leg chain and joint limits as tensors, the :class:`WalkerConfig` in ``meta["walker"]``, ``meta["algorithm"] =
"walker"`` (loaded by :func:`load_walker`). Its tiers degrade the controller (:meth:`WalkerConfig.degraded`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
from tensordict import TensorDict

from rwmu_rl.behaviour.walker_kinematics import LegKinematics, leg_chain_from_model, rotation_xyz
from rwmu_rl.errors import PolicyError
from rwmu_rl.tasks.velocity.observations import observation_slices

WALKER_ALGORITHM = "walker"
"""``meta["algorithm"]`` of a walking-controller checkpoint (:data:`rwmu_rl.policy_io.POLICY_LOADERS`)."""
WALKER_TASK = "g1-velocity"
_OBS = observation_slices(29)
"""Where the 29-joint velocity task's observation keeps each entry."""
_DT_S = 0.02
"""The velocity task's control period (``VelocityTaskConfig.dt_s``, 50 Hz)."""
CLOCK_JOINTS = ("left_wrist_yaw_joint", "right_wrist_yaw_joint")
"""Joints whose actions carry the gait clock (cos, sin): the lightest the robot has, far from the legs."""
REFERENCE_JOINTS = ("left_wrist_pitch_joint", "right_wrist_pitch_joint", "left_wrist_roll_joint")
"""Joints whose actions carry the rate-limited velocity reference (v_x, v_y, omega_z), one action unit per m/s
or rad/s."""


@dataclass(kw_only=True)
class WalkerConfig:
    """Gait timing, footstep and balance gains of the walking controller (tuned on ``sim``)."""

    gait: Literal["walk", "stand"] = "walk"
    """``walk``: the controller; ``stand``: the standing pose held (leg actions 0), the random tier's base."""
    cycle_steps: int = 24
    """Control steps per gait cycle (two steps); 24 at 50 Hz: 0.48 s, 0.24 s per step."""
    swing_height_m: float = 0.08
    """Peak lift of the swing ankle above its standing height (m)."""
    stride_gain: float = 1.0
    """Scale of the stride ``v_ref * T_step`` the stance foot sweeps."""
    k_vel_x: float = 0.2
    """Raibert gain (s): the swing foot lands ``k_vel_x (v_x - v_ref_x)`` further forward."""
    k_vel_y: float = 0.2
    """Raibert gain (s) of the lateral landing point."""
    accel_mps2: float = 0.5
    """Rate limit of the velocity reference (m/s^2): the stride follows the command through this ramp."""
    yaw_accel_radps2: float = 2.0
    """Rate limit of the yaw-rate reference (rad/s^2)."""
    max_speed: tuple[float, float, float] = (0.6, 0.3, 0.6)
    """Bounds of the reference |v_x|, |v_y| (m/s) and |omega_z| (rad/s): commands beyond are walked at the bound."""
    k_vel_stance: float = 0.03
    """Gain (s) of both feet's shift on the velocity error ``v - v_ref``: the body leans back when too fast."""
    k_yaw_rate: float = 0.1
    """Gain (s) of the swing foot's extra turn on the yaw-rate error ``omega_z - omega_ref``."""
    sway_m: float = 0.0
    """Lateral pelvis sway toward the stance foot (m, amplitude)."""
    lean_s: float = 0.03
    """Feet moved back by ``lean_s * v_ref`` (s), x and y: the body leans into the walking direction."""
    stance_x_m: float = 0.01
    """Both feet moved forward of the standing stance by this (m): trims a forward or backward drift."""
    extra_width_m: float = 0.0
    """Added to each foot's lateral distance from the standing stance (m)."""
    height_offset_m: float = 0.0
    """Added to the ankles' standing height relative to the pelvis (m); > 0 crouches."""
    k_tilt: float = 1.0
    """Stance-leg correction of the pelvis tilt (rad per rad of roll and pitch)."""
    k_tilt_rate: float = 0.05
    """Stance-leg damping of the pelvis roll and pitch rates (s)."""
    max_stride_m: float = 0.4
    """Largest landing offset from the standing position, forward or lateral (m)."""
    clock_amplitude: float = 1.0
    """Amplitude of the clock actions (policy units; x action scale 0.25 rad at the wrist yaws)."""
    command_scale: float = 1.0
    """Scale of the command the controller follows (< 1: a slower walker, a degraded tier)."""
    action_noise_std: float = 0.0
    """Gaussian noise added to the leg, waist and arm actions (policy units; 0 for the expert)."""
    foot_noise_m: float = 0.0
    """Gaussian noise on the swing foot's landing point (m; 0 for the expert)."""
    seed: int = 0
    """Seed of the noise generator."""
    ik_iterations: int = 6
    """Levenberg-Marquardt iterations of the leg IK per step."""

    def __post_init__(self) -> None:
        if self.gait not in ("walk", "stand"):
            raise PolicyError(f"`gait` must be 'walk' or 'stand', got {self.gait!r}")
        self.max_speed = tuple(float(v) for v in self.max_speed)
        if len(self.max_speed) != 3 or not all(v >= 0 for v in self.max_speed):
            raise PolicyError(f"`max_speed` must be three bounds >= 0 (v_x, v_y, omega_z), got {self.max_speed!r}")
        if not isinstance(self.cycle_steps, int) or self.cycle_steps < 4 or self.cycle_steps % 2:
            raise PolicyError(f"`cycle_steps` must be an even integer >= 4, got {self.cycle_steps!r}")
        for name in ("swing_height_m", "max_stride_m", "clock_amplitude", "accel_mps2", "yaw_accel_radps2"):
            if not getattr(self, name) > 0:
                raise PolicyError(f"`{name}` must be > 0, got {getattr(self, name)!r}")
        for name in ("action_noise_std", "foot_noise_m", "command_scale", "stride_gain"):
            if not getattr(self, name) >= 0:
                raise PolicyError(f"`{name}` must be >= 0, got {getattr(self, name)!r}")

    def degraded(self, **changes) -> WalkerConfig:
        """A copy with ``changes`` (e.g. a slower, noisier tier)."""
        return dataclasses.replace(self, **changes)


class WalkingController(torch.nn.Module):
    """The walker as a policy: observation (num_envs, 99) -> action (num_envs, 29) (module docstring).

    Args:
        config: gait and gains.
        kinematics: the legs (its buffers are the checkpoint's tensors).
        default_pose: (29,) the task's q_0 (rad), profile order.
        action_scale: rad per unit action (the task's).
        clock_ids: the two action columns of the clock (:data:`CLOCK_JOINTS`).
        meta: the checkpoint's metadata (``task``, ``obs_dim``, ``num_actions``, ``action_scale``, ...).
    """

    def __init__(self, config: WalkerConfig, kinematics: LegKinematics, default_pose: torch.Tensor,
                 action_scale: float, clock_ids: tuple[int, int], reference_ids: tuple[int, int, int], meta: dict):
        super().__init__()
        self.config, self.kinematics, self.action_scale = config, kinematics, float(action_scale)
        self.clock_ids = tuple(int(i) for i in clock_ids)
        self.reference_ids = tuple(int(i) for i in reference_ids)
        self.meta = meta
        self.register_buffer("default_pose", default_pose.float())
        self._gen: torch.Generator | None = None
        with torch.no_grad():
            home = self.default_pose[:12].reshape(1, 2, 6)
            pos, _ = kinematics.forward_kinematics(home)
        self.register_buffer("stand_pos", pos[0], persistent=False)  # (2, 3) ankles at the standing pose
        self.actor = _ActorView(self)

    @property
    def step_s(self) -> float:
        """Duration of one step, half a cycle (s), at the task's 50 Hz."""
        return self.config.cycle_steps / 2 * _DT_S

    def phase(self, obs: torch.Tensor) -> torch.Tensor:
        """The clock ``k`` of this step (0 after a reset), read from ``last_action``. Shape: (num_envs,) int64."""
        n = self.config.cycle_steps
        last = obs[:, _OBS["last_action"]][:, list(self.clock_ids)]
        angle = torch.atan2(last[:, 1], last[:, 0])
        k_prev = torch.round(angle / (2 * math.pi / n)).long() % n
        fresh = torch.linalg.vector_norm(last, dim=-1) < 0.5 * self.config.clock_amplitude
        return torch.where(fresh, torch.zeros_like(k_prev), (k_prev + 1) % n)

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions for a batch of observations. Shape: (num_envs, 99) -> (num_envs, 29).

        Args:
            obs: the task's policy observation (``rwmu_rl.tasks.velocity.observations``).

        A degraded tier's noise (``action_noise_std``, ``foot_noise_m``) is part of its behaviour and always applied;
        it never touches the clock and reference actions.
        """
        cfg = self.config
        b = obs.shape[0]
        v_b, omega_b = obs[:, _OBS["base_lin_vel_b"]], obs[:, _OBS["base_ang_vel_b"]]
        gravity_b, command = obs[:, _OBS["projected_gravity_b"]], obs[:, _OBS["command"]] * cfg.command_scale
        k = self.phase(obs)
        # The reference: last step's (from last_action; 0 after a reset) moved toward the command, rate-limited.
        ref_prev = obs[:, _OBS["last_action"]][:, list(self.reference_ids)]
        limit = torch.tensor([cfg.accel_mps2, cfg.accel_mps2, cfg.yaw_accel_radps2], device=obs.device) * _DT_S
        bound = torch.tensor(cfg.max_speed, device=obs.device)
        target = torch.maximum(torch.minimum(command, bound), -bound)
        ref = ref_prev + torch.maximum(torch.minimum(target - ref_prev, limit), -limit)
        half = cfg.cycle_steps // 2
        # Progress of the current step in [0, 1]: reaches 1 on the step's last control step, then the other leg.
        s = ((k % half).float() + 1.0) / half
        left_swings = k < half
        swing = torch.stack([left_swings, ~left_swings], dim=1)  # (b, 2) per leg
        progress = s[:, None].expand(b, 2)
        blend = 0.5 - 0.5 * torch.cos(math.pi * progress)

        # Strides of one step in the heading frame, and the Raibert landing correction toward the reference.
        v_ref = ref[:, :2]
        stride = cfg.stride_gain * v_ref * self.step_s  # (b, 2): x, y (m)
        turn = ref[:, 2] * self.step_s  # (b,) rad
        gains = torch.tensor([cfg.k_vel_x, cfg.k_vel_y], device=obs.device)
        landing = gains * (v_b[:, :2] - v_ref)
        if cfg.foot_noise_m > 0:
            landing = landing + cfg.foot_noise_m * self._randn(b, 2, like=obs)
        swing_xy = -stride[:, None] / 2 + (stride[:, None] + landing[:, None]) * blend[..., None]
        stance_xy = stride[:, None] * (0.5 - progress[..., None])
        offset_xy = torch.where(swing[..., None], swing_xy, stance_xy).clamp(-cfg.max_stride_m, cfg.max_stride_m)
        turn_extra = cfg.k_yaw_rate * (omega_b[:, 2] - ref[:, 2])
        swing_yaw = -turn[:, None] / 2 + (turn + turn_extra)[:, None] * blend
        stance_yaw = turn[:, None] * (0.5 - progress)
        yaw = torch.where(swing, swing_yaw, stance_yaw)  # (b, 2)

        side = torch.tensor([1.0, -1.0], device=obs.device)
        sway = cfg.sway_m * torch.sin(2 * math.pi * (k.float() + 1.0) / cfg.cycle_steps)
        foot = self.stand_pos.expand(b, 2, 3).clone()
        foot[..., 1] = foot[..., 1] + side * cfg.extra_width_m + sway[:, None]
        foot[..., 0] = foot[..., 0] + cfg.stance_x_m
        foot[..., 2] = foot[..., 2] + cfg.height_offset_m
        foot[..., :2] = (foot[..., :2] + offset_xy - cfg.lean_s * v_ref[:, None]
                         + cfg.k_vel_stance * (v_b[:, None, :2] - v_ref[:, None]))
        foot[..., 2] = foot[..., 2] + torch.where(swing, cfg.swing_height_m * torch.sin(math.pi * progress), 0.0)
        # Turning: both feet about the pelvis's vertical axis by their yaw.
        cos_y, sin_y = torch.cos(yaw), torch.sin(yaw)
        x, y = foot[..., 0].clone(), foot[..., 1].clone()
        foot[..., 0], foot[..., 1] = cos_y * x - sin_y * y, sin_y * x + cos_y * y

        # Balance: pelvis roll and pitch from gravity in the body frame (g_b = (sin p, -sin r cos p, ...)).
        pitch = torch.asin(gravity_b[:, 0].clamp(-1.0, 1.0))
        roll = torch.atan2(-gravity_b[:, 1], -gravity_b[:, 2])
        zero = torch.zeros_like(roll)
        level = rotation_xyz(-roll, -pitch, zero)  # heading frame -> tilted pelvis frame (small angles)
        push = rotation_xyz(cfg.k_tilt * roll + cfg.k_tilt_rate * omega_b[:, 0],
                            cfg.k_tilt * pitch + cfg.k_tilt_rate * omega_b[:, 1], zero)
        frame = torch.where(swing[..., None, None], level[:, None], push[:, None])  # (b, 2, 3, 3)
        foot_rot = rotation_xyz(torch.zeros_like(yaw), torch.zeros_like(yaw), yaw)
        pos_target = (frame @ foot[..., None]).squeeze(-1)
        rot_target = frame @ foot_rot
        q0 = self.default_pose[:12].reshape(1, 2, 6).expand(b, 2, 6)
        legs = self.kinematics.inverse(pos_target, rot_target, q0, iterations=cfg.ik_iterations).reshape(b, 12)

        action = torch.zeros(b, self.default_pose.shape[0], device=obs.device)
        if cfg.gait == "walk":
            action[:, :12] = (legs - self.default_pose[:12]) / self.action_scale
        if cfg.action_noise_std > 0:
            action = action + cfg.action_noise_std * self._randn(*action.shape, like=obs)
        angle = 2 * math.pi * k.float() / cfg.cycle_steps
        action[:, self.clock_ids[0]] = cfg.clock_amplitude * torch.cos(angle)
        action[:, self.clock_ids[1]] = cfg.clock_amplitude * torch.sin(angle)
        action[:, list(self.reference_ids)] = ref
        return action

    def _randn(self, *shape: int, like: torch.Tensor) -> torch.Tensor:
        if self._gen is None or self._gen.device != like.device:
            self._gen = torch.Generator(device=like.device).manual_seed(self.config.seed)
        return torch.randn(shape, generator=self._gen, device=like.device)


class _ActorView:
    """``policy.actor(td, stochastic_output=...)``, the call ``rwmu-data collect`` makes of a behaviour policy.

    Not a submodule (the controller's state dict stays its own). The walker has no action distribution:
    ``stochastic_output`` changes nothing (a tier's noise is its own, :meth:`WalkingController.forward`).
    """

    def __init__(self, controller: WalkingController):
        self._controller = controller

    def __call__(self, td: TensorDict, stochastic_output: bool = False) -> torch.Tensor:
        return self._controller(td["policy"])


def build_walker(config: WalkerConfig | None = None, *, name: str = "expert") -> WalkingController:
    """The walker for ``g1-velocity``, its leg chain and limits read from the task's compiled robot."""
    from rwmu_rl.robots.humanoid import HumanoidModel
    from rwmu_rl.tasks.registry import TASKS

    config = config or WalkerConfig()
    info = TASKS[WALKER_TASK]
    robot = HumanoidModel().compile()
    offsets, axes = leg_chain_from_model(robot.model)
    ranges = torch.tensor(robot.model.actuator_ctrlrange[robot.actuator_ids[:12]], dtype=torch.float32)
    kin = LegKinematics(offsets, axes, ranges[:, 0].reshape(2, 6), ranges[:, 1].reshape(2, 6))
    default = torch.tensor(robot.config.default_joint_pos, dtype=torch.float32)
    clock_ids = tuple(robot.joint_names.index(j) for j in CLOCK_JOINTS)
    reference_ids = tuple(robot.joint_names.index(j) for j in REFERENCE_JOINTS)
    meta = {"algorithm": WALKER_ALGORITHM, "task": WALKER_TASK, "obs_dim": info.obs_dim,
            "num_actions": info.num_actions, "action_scale": info.action_scale,
            "default_pose": [float(q) for q in default], "clock_ids": list(clock_ids),
            "reference_ids": list(reference_ids), "tier": name,
            "walker": dataclasses.asdict(config)}
    return WalkingController(config, kin, default, info.action_scale, clock_ids, reference_ids, meta)


def save_walker(path: str | Path, controller: WalkingController) -> None:
    """Write the controller as a policy checkpoint (:func:`rwmu_rl.policy_io.save_policy`)."""
    from rwmu_rl.policy_io import save_policy

    save_policy(Path(path), controller, controller.meta)


def load_walker(path: str | Path, blob: dict, meta: dict, device: str = "cpu") -> WalkingController:
    """The :data:`~rwmu_rl.policy_io.PolicyLoader` of ``"walker"`` checkpoints.

    Raises:
        PolicyError: the metadata or tensors do not build a walker.
    """
    try:
        config = WalkerConfig(**meta["walker"])
        weights = blob["actor"]
        kin = LegKinematics(weights["kinematics.offsets"], weights["kinematics.axes"], weights["kinematics.lower"],
                            weights["kinematics.upper"])
        controller = WalkingController(config, kin, weights["default_pose"], meta["action_scale"],
                                       tuple(meta["clock_ids"]), tuple(meta["reference_ids"]), meta)
        controller.load_state_dict(weights)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise PolicyError(f"{path}: its metadata and tensors do not build a walking controller "
                          f"({type(e).__name__}: {str(e)[:200]})") from None
    return controller.to(device).eval()


__all__ = ["CLOCK_JOINTS", "REFERENCE_JOINTS", "WALKER_ALGORITHM", "WalkerConfig", "WalkingController", "build_walker", "load_walker",
           "save_walker"]
