"""Dynamics domains: one :class:`DomainConfig` for every robot, and the legged robots' presets: the nominal "sim",
its randomised training variant, and the fixed "real" gap (the arm's presets: :mod:`rwmu_rl.envs.arm_domains`).

Both "sim" and "real" are MuJoCo; "real" is the same robot with a FIXED, documented set of differences, and the
numbers we report as "real-world" are measured in it. Its gap to nominal ``sim``:

=========================  ==================  ==================  ==========================================
parameter                  sim (nominal)       real                meaning
=========================  ==================  ==================  ==========================================
floor/robot friction       1.0 (the model)     0.6                 sliding friction of every geom (MuJoCo
                                                                   takes the larger of a pair's two values)
added base mass            0 kg                +5 kg               a payload on the base (about 10 %)
motor strength             1.0                 0.9                 scales kp, kv and the torque limit
actuator latency           0 steps             1 step (20 ms)      targets act one control step late
joint friction             0 Nm                0.5 Nm              dry friction (frictionloss) at each joint
joint damping (added)      0 Nms/rad           0.2 Nms/rad         on top of the model's 0.1 Nms/rad
sensor noise std           0                   lin vel 0.05 m/s,   Gaussian, added to the observed state;
                                               ang vel 0.05 rad/s, joint pos, torque and contacts exact
                                               gravity 0.02,
                                               joint vel 0.1 rad/s
pushes                     none                none                (training perturbation, see randomize)
=========================  ==================  ==================  ==========================================

``sim_domain(randomize=True)`` samples each parameter per env at every reset from ranges that cover the real
gap (legged_gym's ANYmal defaults widened): friction 0.4-1.25, added mass -2..+6 kg, strength 0.8-1.2, latency
0-2 steps, joint friction 0-1 Nm, added damping 0-0.5 Nms/rad, the noise of legged_gym's ``noise_scales``, and
pushes of up to 1 m/s every 15 s (legged_gym ``push_interval_s``, ``max_push_vel_xy``). ``randomize="dynamics"``
draws the same physics ranges without the noise and the pushes: data for a world model to learn a family of
dynamics from, whose sensors are as clean as nominal sim's and whose motion comes from its actions alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

import torch

from rwmu_rl.errors import DomainError

Range = tuple[float, float]
Randomize = Literal["none", "dynamics", "full"]
RANDOMIZE_MODES: tuple[str, ...] = get_args(Randomize)


def randomize_mode(randomize: bool | str) -> str:
    """``randomize`` as one of :data:`RANDOMIZE_MODES`: True is ``full``, False ``none``.

    Raises:
        DomainError: an unknown mode.
    """
    if isinstance(randomize, bool):
        return "full" if randomize else "none"
    if randomize not in RANDOMIZE_MODES:
        raise DomainError(f"`randomize` must be one of {', '.join(RANDOMIZE_MODES)}, got {randomize!r}")
    return randomize


@dataclass(kw_only=True)
class DomainConfig:
    """Per-env dynamics and sensing parameters of any robot; each range (lo, hi) is drawn uniformly per env at reset.

    One config for every robot: the legged envs and the arm's apply the same fields, each to its own bodies
    (:attr:`added_mass_kg` to the load body) and its own state fields (:attr:`noise_std`).
    """

    name: str = "sim"
    """The domain label recorded with every episode (sim or real)."""
    friction: Range | None = None
    """Sliding friction coefficient of every geom, floor and robot; None: the model's own values."""
    added_mass_kg: Range = (0.0, 0.0)
    """Mass added to the robot's load body (kg): a legged robot's base (a payload on its back), the arm's hand (a
    load its gravity compensation does not know of)."""
    motor_strength: Range = (1.0, 1.0)
    """Scale of the actuators' kp, kv and torque limit."""
    latency_steps: tuple[int, int] = (0, 0)
    """Actuator latency in control steps: the target applied is the one sent this many steps ago."""
    joint_friction_nm: Range = (0.0, 0.0)
    """Dry friction (MuJoCo frictionloss) added at every actuated joint (Nm)."""
    added_joint_damping_nms: Range = (0.0, 0.0)
    """Viscous damping added to every actuated joint (Nms/rad)."""
    noise_std: dict[str, float] = field(default_factory=dict)
    """Std of Gaussian noise on each observed state field, by the robot state's field names, in its units: the
    legged robots' ``base_lin_vel_b`` (m/s), ``base_ang_vel_b`` (rad/s), ``projected_gravity_b``, ``joint_pos`` (rad),
    ``joint_vel`` (rad/s), ``joint_torque`` (Nm); the arm's ``joint_pos``, ``joint_vel``, ``ee_pos_w`` (m) and
    ``ee_quat_w`` (per component, before renormalising). A field not named is observed exactly. Noise is drawn in
    this order, so a preset keeps it."""
    push_interval_s: float | None = None
    """Push every env's base this often (s); None: never. Floating bases only."""
    push_vel_mps: float = 0.0
    """Each push adds a planar base velocity uniform in [-push_vel_mps, push_vel_mps] per axis (m/s)."""

    def __post_init__(self) -> None:
        for name in ("friction", "added_mass_kg", "motor_strength", "latency_steps", "joint_friction_nm",
                     "added_joint_damping_nms"):
            value = getattr(self, name)
            if value is None:
                continue
            if len(value) != 2 or value[0] > value[1]:
                raise DomainError(f"`{name}` must be (lo, hi) with lo <= hi, got {tuple(value)!r}")
        for name in ("friction", "motor_strength"):
            if getattr(self, name) is not None and getattr(self, name)[0] <= 0:
                raise DomainError(f"`{name}` must be positive, got {getattr(self, name)}")
        for name in ("latency_steps", "joint_friction_nm", "added_joint_damping_nms"):
            if getattr(self, name)[0] < 0:
                raise DomainError(f"`{name}` must be >= 0, got {getattr(self, name)}")
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in self.latency_steps):
            raise DomainError(f"`latency_steps` must be integers, got {self.latency_steps}")
        for name, value in self.noise_std.items():
            if not value >= 0:
                raise DomainError(f"`noise_std[{name!r}]` must be >= 0, got {value!r}")
        if self.push_interval_s is not None and self.push_interval_s <= 0:
            raise DomainError(f"`push_interval_s` must be positive or None, got {self.push_interval_s}")

    @property
    def max_latency_steps(self) -> int:
        """The largest latency any env can get."""
        return int(self.latency_steps[1])

    def check_noise_fields(self, state_fields: set[str], robot: str) -> None:
        """Refuse noise on a field the robot's state does not have (a typo would silently observe it exactly).

        Raises:
            DomainError: an unknown field.
        """
        unknown = sorted(set(self.noise_std) - state_fields)
        if unknown:
            raise DomainError(f"domain {self.name!r}: `noise_std` names {unknown}, not fields of the {robot}'s state; "
                              f"use {sorted(state_fields)}")


@dataclass(kw_only=True)
class DomainSample:
    """One draw of a domain's parameters for n envs. Shapes: (n,), float64 (latency int64)."""

    friction: torch.Tensor | None
    """None: the model's own friction."""
    added_mass_kg: torch.Tensor
    motor_strength: torch.Tensor
    latency_steps: torch.Tensor
    joint_friction_nm: torch.Tensor
    added_joint_damping_nms: torch.Tensor


def sample_domain(config: DomainConfig, n: int, generator: torch.Generator) -> DomainSample:
    """Draw each parameter uniformly from its range for n envs (CPU, float64), friction first when it varies."""

    def draw(lo: float, hi: float) -> torch.Tensor:
        u = torch.rand(n, generator=generator, dtype=torch.float64)
        return lo + (hi - lo) * u

    lo, hi = config.latency_steps
    return DomainSample(
        friction=None if config.friction is None else draw(*config.friction),
        added_mass_kg=draw(*config.added_mass_kg),
        motor_strength=draw(*config.motor_strength),
        latency_steps=torch.randint(lo, hi + 1, (n,), generator=generator),
        joint_friction_nm=draw(*config.joint_friction_nm),
        added_joint_damping_nms=draw(*config.added_joint_damping_nms),
    )


def sim_domain(*, randomize: bool | Randomize = False) -> DomainConfig:
    """Nominal MuJoCo dynamics; with ``randomize``, per-env domain randomisation: ``full`` (or True) the heavy
    training-time kind, ``dynamics`` its physics ranges alone (module docstring)."""
    mode = randomize_mode(randomize)
    if mode == "none":
        return DomainConfig(name="sim")
    physics = {"friction": (0.4, 1.25), "added_mass_kg": (-2.0, 6.0), "motor_strength": (0.8, 1.2),
               "latency_steps": (0, 2), "joint_friction_nm": (0.0, 1.0), "added_joint_damping_nms": (0.0, 0.5)}
    if mode == "dynamics":
        return DomainConfig(name="sim", **physics)
    # Noise: legged_gym LeggedRobotCfg.noise.noise_scales at noise_level 1 (lin_vel 0.1, ang_vel 0.2,
    # gravity 0.05, dof_pos 0.01, dof_vel 1.5); pushes: legged_gym domain_rand (15 s, 1 m/s).
    noise = {"base_lin_vel_b": 0.1, "base_ang_vel_b": 0.2, "projected_gravity_b": 0.05, "joint_pos": 0.01,
             "joint_vel": 1.5}
    return DomainConfig(name="sim", **physics, noise_std=noise, push_interval_s=15.0, push_vel_mps=1.0)


def real_domain(robot: str = "anymal_d") -> DomainConfig:
    """The fixed "real" robot of a profile: the documented gap of the module docstring's table for the quadruped.

    ``unitree_g1`` gets its own numbers, sized to the 34 kg humanoid as the quadruped's are to its 50 kg: a payload
    of 10 % of its mass (+3.5 kg), joint friction 0.15 Nm (3 % of its weakest joints', the wrists', 5 Nm limit;
    the quadruped's 0.5 Nm would be 10 %), added damping 0.05 Nms/rad; floor friction, motor strength, latency and
    sensor noise as the quadruped's.

    Raises:
        DomainError: no real gap for ``robot``.
    """
    common = {"name": "real", "friction": (0.6, 0.6), "motor_strength": (0.9, 0.9), "latency_steps": (1, 1),
              "noise_std": {"base_lin_vel_b": 0.05, "base_ang_vel_b": 0.05, "projected_gravity_b": 0.02,
                            "joint_vel": 0.1}}
    gaps = {"anymal_d": {"added_mass_kg": (5.0, 5.0), "joint_friction_nm": (0.5, 0.5),
                         "added_joint_damping_nms": (0.2, 0.2)},
            "unitree_g1": {"added_mass_kg": (3.5, 3.5), "joint_friction_nm": (0.15, 0.15),
                           "added_joint_damping_nms": (0.05, 0.05)}}
    if robot not in gaps:
        raise DomainError(f"no real gap for robot {robot!r}; the robots with one are {sorted(gaps)}")
    return DomainConfig(**common, **gaps[robot])


def make_domain(name: str, *, randomize: bool | Randomize = False) -> DomainConfig:
    """The preset called ``name``.

    Raises:
        DomainError: ``name`` is not ``sim`` or ``real``, or ``randomize`` is asked of ``real``.
    """
    if name == "sim":
        return sim_domain(randomize=randomize)
    if name == "real":
        if randomize_mode(randomize) != "none":
            raise DomainError("the `real` domain is fixed; `randomize` applies to `sim` only")
        return real_domain()
    raise DomainError(f"domain must be one of ['sim', 'real'], got {name!r}")


__all__ = ["RANDOMIZE_MODES", "DomainConfig", "DomainError", "DomainSample", "Randomize", "make_domain", "randomize_mode",
           "real_domain", "sample_domain", "sim_domain"]
