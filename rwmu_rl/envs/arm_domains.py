"""Dynamics domains of the 7-DoF arm: the nominal "sim", its randomised training variant, and the fixed "real" gap.

As for the quadruped (:mod:`rwmu_rl.envs.domains`), "real" is the same MuJoCo arm with a FIXED, documented set
of differences, and the arm's "real-world" numbers are measured in it. Its gap to nominal ``sim``:

=========================  ==================  ==================  ==========================================
parameter                  sim (nominal)       real                meaning
=========================  ==================  ==================  ==========================================
end-effector payload       0 kg                +1.5 kg             mass added at the hand's centre of mass,
                                                                   NOT gravity compensated (an undeclared
                                                                   load: the controller compensates only
                                                                   the model's own link masses)
motor strength             1.0                 0.85                scales kp, kv and the torque limit
actuator latency           0 steps             1 step (20 ms)      targets act one control step late
joint friction             0 Nm                0.5 Nm              dry friction (frictionloss) at each joint
joint damping (added)      0 Nms/rad           0.5 Nms/rad         on top of the model's 1 Nms/rad
sensor noise std           0                   joint pos 1e-3 rad, Gaussian, on the observed state (policy
                                               joint vel 0.02      input and logged sensors); rewards and
                                               rad/s, ee pos 1 mm, scores use the true state
                                               ee quat 2e-3
=========================  ==================  ==================  ==========================================

The arm's PD loop is stiff (kp 2000-4500 Nm/rad, MuJoCo Menagerie's panda), so the payload and friction move
the static pose by about a milliradian; latency, weaker motors and noise change the transients a policy sees.

``arm_sim_domain(randomize=True)`` samples each parameter per env at every reset from ranges that cover the real
gap: payload 0-3 kg (the Panda's rated payload), strength 0.7-1.2, latency 0-2 steps, joint friction 0-1 Nm,
added damping 0-1 Nms/rad, and twice the real sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rwmu_rl.envs.domains import DomainError, Randomize, randomize_mode

Range = tuple[float, float]


@dataclass(kw_only=True)
class ArmDomainConfig:
    """Per-env dynamics and sensing parameters of the arm; each range (lo, hi) is drawn uniformly per env at reset."""

    name: str = "sim"
    """The domain label recorded with every episode (sim or real)."""
    payload_kg: Range = (0.0, 0.0)
    """Mass added to the hand body (kg), not gravity compensated."""
    motor_strength: Range = (1.0, 1.0)
    """Scale of the actuators' kp, kv and torque limit."""
    latency_steps: tuple[int, int] = (0, 0)
    """Actuator latency in control steps: the target applied is the one sent this many steps ago."""
    joint_friction_nm: Range = (0.0, 0.0)
    """Dry friction (MuJoCo frictionloss) added at every actuated joint (Nm)."""
    added_joint_damping_nms: Range = (0.0, 0.0)
    """Viscous damping added to every actuated joint (Nms/rad)."""
    noise_joint_pos_rad: float = 0.0
    """Std of Gaussian noise on the observed joint positions (rad)."""
    noise_joint_vel_radps: float = 0.0
    """Std of noise on the observed joint velocities (rad/s)."""
    noise_ee_pos_m: float = 0.0
    """Std of noise on the observed end-effector position (m)."""
    noise_ee_quat: float = 0.0
    """Std of noise on each observed quaternion component before renormalising (unitless, ~rad / 2)."""

    def __post_init__(self) -> None:
        for name in ("payload_kg", "motor_strength", "latency_steps", "joint_friction_nm", "added_joint_damping_nms"):
            value = getattr(self, name)
            if len(value) != 2 or value[0] > value[1]:
                raise DomainError(f"`{name}` must be (lo, hi) with lo <= hi, got {value!r}")
            if value[0] < 0:
                raise DomainError(f"`{name}` must be >= 0, got {value!r}")
        if self.motor_strength[0] <= 0:
            raise DomainError(f"`motor_strength` must be positive, got {self.motor_strength!r}")
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in self.latency_steps):
            raise DomainError(f"`latency_steps` must be integers, got {self.latency_steps!r}")
        for name, value in vars(self).items():
            if name.startswith("noise_") and not value >= 0:
                raise DomainError(f"`{name}` must be >= 0, got {value!r}")

    @property
    def max_latency_steps(self) -> int:
        """The largest latency any env can get."""
        return int(self.latency_steps[1])

    @property
    def noise_std(self) -> dict[str, float]:
        """Noise std per :class:`~rwmu_rl.tasks.reach.ReachState` field."""
        return {"joint_pos": self.noise_joint_pos_rad, "joint_vel": self.noise_joint_vel_radps,
                "ee_pos_w": self.noise_ee_pos_m, "ee_quat_w": self.noise_ee_quat}


@dataclass(kw_only=True)
class ArmDomainSample:
    """One draw of an arm domain's parameters for n envs. Shapes: (n,), float64 (latency int64)."""

    payload_kg: torch.Tensor
    motor_strength: torch.Tensor
    latency_steps: torch.Tensor
    joint_friction_nm: torch.Tensor
    added_joint_damping_nms: torch.Tensor


def sample_arm_domain(config: ArmDomainConfig, n: int, generator: torch.Generator) -> ArmDomainSample:
    """Draw each parameter uniformly from its range for n envs (CPU)."""

    def draw(lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(n, generator=generator, dtype=torch.float64)

    lo, hi = config.latency_steps
    return ArmDomainSample(payload_kg=draw(*config.payload_kg), motor_strength=draw(*config.motor_strength),
                           latency_steps=torch.randint(lo, hi + 1, (n,), generator=generator),
                           joint_friction_nm=draw(*config.joint_friction_nm),
                           added_joint_damping_nms=draw(*config.added_joint_damping_nms))


def arm_real_domain() -> ArmDomainConfig:
    """The fixed "real" arm: the documented gap of the module docstring's table."""
    return ArmDomainConfig(name="real", payload_kg=(1.5, 1.5), motor_strength=(0.85, 0.85), latency_steps=(1, 1),
                           joint_friction_nm=(0.5, 0.5), added_joint_damping_nms=(0.5, 0.5),
                           noise_joint_pos_rad=1e-3, noise_joint_vel_radps=0.02, noise_ee_pos_m=1e-3,
                           noise_ee_quat=2e-3)


def arm_sim_domain(*, randomize: bool | Randomize = False) -> ArmDomainConfig:
    """Nominal MuJoCo dynamics; with ``randomize``, per-env randomisation that covers the real gap: ``full`` (or
    True) with twice the real arm's sensor noise, ``dynamics`` without noise."""
    mode = randomize_mode(randomize)
    if mode == "none":
        return ArmDomainConfig(name="sim")
    noise = {k: 2 * v for k, v in vars(arm_real_domain()).items() if k.startswith("noise_")} if mode == "full" else {}
    return ArmDomainConfig(name="sim", payload_kg=(0.0, 3.0), motor_strength=(0.7, 1.2), latency_steps=(0, 2),
                           joint_friction_nm=(0.0, 1.0), added_joint_damping_nms=(0.0, 1.0), **noise)


def make_arm_domain(name: str, *, randomize: bool | Randomize = False) -> ArmDomainConfig:
    """The arm preset called ``name``.

    Raises:
        DomainError: ``name`` is not ``sim`` or ``real``, or ``randomize`` is asked of ``real``.
    """
    if name == "sim":
        return arm_sim_domain(randomize=randomize)
    if name == "real":
        if randomize_mode(randomize) != "none":
            raise DomainError("the `real` domain is fixed; `randomize` applies to `sim` only")
        return arm_real_domain()
    raise DomainError(f"domain must be one of ['sim', 'real'], got {name!r}")


__all__ = ["ArmDomainConfig", "ArmDomainSample", "arm_real_domain", "arm_sim_domain", "make_arm_domain",
           "sample_arm_domain"]
