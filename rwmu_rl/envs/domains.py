"""Dynamics domains: the nominal "sim", its randomised training variant, and the fixed "real" gap.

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

from dataclasses import dataclass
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
    """Per-env dynamics and sensing parameters; each range (lo, hi) is sampled uniformly per env at reset."""

    name: str = "sim"
    """The domain label recorded with every episode (sim or real)."""
    friction: Range | None = None
    """Sliding friction coefficient of every geom, floor and robot; None: the model's own values."""
    added_base_mass_kg: Range = (0.0, 0.0)
    """Mass added to the base body (kg)."""
    motor_strength: Range = (1.0, 1.0)
    """Scale of the actuators' kp, kv and torque limit."""
    latency_steps: tuple[int, int] = (0, 0)
    """Actuator latency in control steps: the target applied is the one sent this many steps ago."""
    joint_friction_nm: Range = (0.0, 0.0)
    """Dry friction (MuJoCo frictionloss) at every actuated joint (Nm)."""
    added_joint_damping_nms: Range = (0.0, 0.0)
    """Viscous damping added to every actuated joint (Nms/rad)."""
    noise_base_lin_vel_mps: float = 0.0
    """Std of Gaussian noise on the observed base linear velocity (m/s)."""
    noise_base_ang_vel_radps: float = 0.0
    """Std of noise on the observed base angular velocity (rad/s)."""
    noise_gravity: float = 0.0
    """Std of noise on the observed projected gravity (unitless)."""
    noise_joint_pos_rad: float = 0.0
    """Std of noise on the observed joint positions (rad)."""
    noise_joint_vel_radps: float = 0.0
    """Std of noise on the observed joint velocities (rad/s)."""
    noise_joint_torque_nm: float = 0.0
    """Std of noise on the observed joint torques (Nm)."""
    push_interval_s: float | None = None
    """Push every env's base this often (s); None: never."""
    push_vel_mps: float = 0.0
    """Each push adds a planar base velocity uniform in [-push_vel_mps, push_vel_mps] per axis (m/s)."""

    def __post_init__(self) -> None:
        for name in ("friction", "added_base_mass_kg", "motor_strength", "latency_steps", "joint_friction_nm",
                     "added_joint_damping_nms"):
            if getattr(self, name) is None:
                continue
            lo, hi = getattr(self, name)
            if lo > hi:
                raise DomainError(f"`{name}` must be (lo, hi) with lo <= hi, got {(lo, hi)}")
        for name in ("friction", "motor_strength"):
            if getattr(self, name) is not None and getattr(self, name)[0] <= 0:
                raise DomainError(f"`{name}` must be positive, got {getattr(self, name)}")
        for name in ("latency_steps", "joint_friction_nm", "added_joint_damping_nms"):
            if getattr(self, name)[0] < 0:
                raise DomainError(f"`{name}` must be >= 0, got {getattr(self, name)}")
        if any(isinstance(v, float) for v in self.latency_steps):
            raise DomainError(f"`latency_steps` must be integers, got {self.latency_steps}")
        for name, value in vars(self).items():
            if name.startswith("noise_") and value < 0:
                raise DomainError(f"`{name}` must be >= 0, got {value}")
        if self.push_interval_s is not None and self.push_interval_s <= 0:
            raise DomainError(f"`push_interval_s` must be positive or None, got {self.push_interval_s}")

    @property
    def max_latency_steps(self) -> int:
        """The largest latency any env can get."""
        return int(self.latency_steps[1])

    @property
    def noise_std(self) -> dict[str, float]:
        """Noise std per :class:`~rwmu_rl.tasks.state.RobotState` field."""
        return {"base_lin_vel_b": self.noise_base_lin_vel_mps, "base_ang_vel_b": self.noise_base_ang_vel_radps,
                "projected_gravity_b": self.noise_gravity, "joint_pos": self.noise_joint_pos_rad,
                "joint_vel": self.noise_joint_vel_radps, "joint_torque": self.noise_joint_torque_nm}


@dataclass(kw_only=True)
class DomainSample:
    """One draw of a domain's parameters for n envs. Shapes: (n,)."""

    friction: torch.Tensor | None
    """None: the model's own friction."""
    added_base_mass_kg: torch.Tensor
    motor_strength: torch.Tensor
    latency_steps: torch.Tensor
    """int64."""
    joint_friction_nm: torch.Tensor
    added_joint_damping_nms: torch.Tensor


def sample_domain(config: DomainConfig, n: int, generator: torch.Generator) -> DomainSample:
    """Draw each parameter uniformly from its range for n envs (CPU, float64)."""

    def draw(lo: float, hi: float) -> torch.Tensor:
        u = torch.rand(n, generator=generator, dtype=torch.float64)
        return lo + (hi - lo) * u

    lo, hi = config.latency_steps
    return DomainSample(
        friction=None if config.friction is None else draw(*config.friction),
        added_base_mass_kg=draw(*config.added_base_mass_kg),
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
    if mode == "dynamics":
        return DomainConfig(name="sim", friction=(0.4, 1.25), added_base_mass_kg=(-2.0, 6.0), motor_strength=(0.8, 1.2),
                            latency_steps=(0, 2), joint_friction_nm=(0.0, 1.0), added_joint_damping_nms=(0.0, 0.5))
    # Noise: legged_gym LeggedRobotCfg.noise.noise_scales at noise_level 1 (lin_vel 0.1, ang_vel 0.2,
    # gravity 0.05, dof_pos 0.01, dof_vel 1.5); pushes: legged_gym domain_rand (15 s, 1 m/s).
    return DomainConfig(
        name="sim", friction=(0.4, 1.25), added_base_mass_kg=(-2.0, 6.0), motor_strength=(0.8, 1.2),
        latency_steps=(0, 2), joint_friction_nm=(0.0, 1.0), added_joint_damping_nms=(0.0, 0.5),
        noise_base_lin_vel_mps=0.1, noise_base_ang_vel_radps=0.2, noise_gravity=0.05, noise_joint_pos_rad=0.01,
        noise_joint_vel_radps=1.5, push_interval_s=15.0, push_vel_mps=1.0,
    )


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
              "noise_base_lin_vel_mps": 0.05, "noise_base_ang_vel_radps": 0.05, "noise_gravity": 0.02,
              "noise_joint_vel_radps": 0.1}
    gaps = {"anymal_d": {"added_base_mass_kg": (5.0, 5.0), "joint_friction_nm": (0.5, 0.5),
                         "added_joint_damping_nms": (0.2, 0.2)},
            "unitree_g1": {"added_base_mass_kg": (3.5, 3.5), "joint_friction_nm": (0.15, 0.15),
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
