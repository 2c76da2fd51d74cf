"""The 7-DoF arm's domain presets (:class:`~rwmu_rl.envs.domains.DomainConfig`): the nominal "sim", its randomised
training variant, and the fixed "real" gap.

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

from rwmu_rl.envs.domains import DomainConfig, DomainError, Randomize, randomize_mode


def arm_real_domain() -> DomainConfig:
    """The fixed "real" arm: the documented gap of the module docstring's table."""
    return DomainConfig(name="real", added_mass_kg=(1.5, 1.5), motor_strength=(0.85, 0.85), latency_steps=(1, 1),
                        joint_friction_nm=(0.5, 0.5), added_joint_damping_nms=(0.5, 0.5),
                        noise_std={"joint_pos": 1e-3, "joint_vel": 0.02, "ee_pos_w": 1e-3, "ee_quat_w": 2e-3})


def arm_sim_domain(*, randomize: bool | Randomize = False) -> DomainConfig:
    """Nominal MuJoCo dynamics; with ``randomize``, per-env randomisation that covers the real gap: ``full`` (or
    True) with twice the real arm's sensor noise, ``dynamics`` without noise."""
    mode = randomize_mode(randomize)
    if mode == "none":
        return DomainConfig(name="sim")
    noise = {k: 2 * v for k, v in arm_real_domain().noise_std.items()} if mode == "full" else {}
    return DomainConfig(name="sim", added_mass_kg=(0.0, 3.0), motor_strength=(0.7, 1.2), latency_steps=(0, 2),
                        joint_friction_nm=(0.0, 1.0), added_joint_damping_nms=(0.0, 1.0), noise_std=noise)


def make_arm_domain(name: str, *, randomize: bool | Randomize = False) -> DomainConfig:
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


__all__ = ["arm_real_domain", "arm_sim_domain", "make_arm_domain"]
