"""Configuration of the velocity-tracking task for ANYmal D and Unitree G1.

Weights, temperatures and term definitions follow rwm-u.tex, Appendix "Reward functions" and its
Table "Reward weights" (``table:reward_weights``); commands follow the authors' code (U[-1, 1]^3,
2% standing, resampled every 100-120 steps, REFERENCE.md). Where the paper is silent the field's
docstring says what we chose and where it comes from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Literal

from rwmu_data.profile import load_profile
from rwmu_rl.errors import TaskError
from rwmu_rl.robots.humanoid import humanoid_home_joint_pos
from rwmu_rl.robots.quadruped import DEFAULT_JOINT_POS

FailureRule = Literal["paper", "thigh"]
THIGH_FAILURE: tuple[str, ...] = ("LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH")
FAILURE_RULES: dict[str, tuple[str, ...]] = {"paper": (), "thigh": THIGH_FAILURE}
"""The quadruped's failure rules, by name: the ``termination_contact_bodies`` each sets. ``paper``: base contact or
tilt past the limit (rwm-u.tex, the authors' Isaac Lab task, mjlab); ``thigh``: a thigh contact as well (rwmu's
rule until the twentieth session; a setting kept to re-score old results)."""


def _check_range(name: str, value: tuple[float, float]) -> tuple[float, float]:
    if len(value) != 2 or not value[0] <= value[1]:
        raise TaskError(f"`{name}` must be a (low, high) pair with low <= high, got {value!r}")
    return (float(value[0]), float(value[1]))


def _check_positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise TaskError(f"`{name}` must be > 0, got {value!r}")


@dataclass(kw_only=True)
class RewardWeights:
    """Weight of each reward term, named as the term is logged; 0.0 switches a term off.

    Defaults are ANYmal D's column of rwm-u.tex Table "Reward weights"; see :meth:`unitree_g1`.
    """

    track_lin_vel_xy: float = 1.0
    """w_{v_xy}: exp(-|c_xy - v_xy|^2 / sigma^2)."""
    track_ang_vel_z: float = 0.5
    """w_{omega_z}: exp(-(c_z - omega_z)^2 / sigma^2)."""
    lin_vel_z: float = -2.0
    """w_{v_z}: v_z^2."""
    ang_vel_xy: float = -0.05
    """w_{omega_xy}: |omega_xy|^2."""
    joint_torque: float = -2.5e-5
    """w_{q_tau}: |tau|^2."""
    joint_acc: float = -2.5e-7
    """w_{q_ddot}: |(qd - qd_prev) / dt|^2 (from joint velocities, not positions)."""
    action_rate: float = -0.01
    """w_{a_dot}: |a - a_prev|^2."""
    feet_air_time: float = 0.5
    """w_{f_a}: sum over feet of (air time - threshold) at first contact."""
    undesired_contacts: float = -1.0
    """w_c: count of undesired body contacts."""
    flat_orientation: float = -5.0
    """w_g: |g_xy|^2."""
    foot_clearance: float = 0.0
    """w_{f_c}: swing-foot clearance kernel."""
    joint_deviation: float = 0.0
    """w_{q_d}: |q - q_0|_1."""

    def items(self) -> list[tuple[str, float]]:
        """(term name, weight) pairs in declaration order."""
        return [(f.name, getattr(self, f.name)) for f in fields(self)]

    @classmethod
    def unitree_g1(cls) -> RewardWeights:
        """Unitree G1's column of rwm-u.tex Table "Reward weights"."""
        return cls(action_rate=-0.05, feet_air_time=0.0, foot_clearance=1.0, joint_deviation=-1.0)


@dataclass(kw_only=True)
class CommandConfig:
    """Planar velocity commands (c_x, c_y, c_yaw) in the base frame, resampled per env on a timer."""

    lin_vel_x_range: tuple[float, float] = (-1.0, 1.0)
    """Uniform range of c_x in m/s (authors' code: U[-1, 1])."""
    lin_vel_y_range: tuple[float, float] = (-1.0, 1.0)
    """Uniform range of c_y in m/s."""
    ang_vel_z_range: tuple[float, float] = (-1.0, 1.0)
    """Uniform range of the yaw-rate command c_z in rad/s."""
    standing_share: float = 0.02
    """Probability that a draw is the exact zero command (standing still)."""
    resample_interval_steps: tuple[int, int] = (100, 120)
    """Inclusive range, in control steps, of how long a command is held (drawn uniformly per env)."""

    def __post_init__(self):
        for name in ("lin_vel_x_range", "lin_vel_y_range", "ang_vel_z_range"):
            setattr(self, name, _check_range(name, tuple(getattr(self, name))))
        if not 0.0 <= self.standing_share <= 1.0:
            raise TaskError(f"`standing_share` must be in [0, 1], got {self.standing_share!r}")
        lo, hi = tuple(self.resample_interval_steps)
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise TaskError(f"`resample_interval_steps` must be integers 1 <= low <= high, "
                            f"got {self.resample_interval_steps!r}")
        self.resample_interval_steps = (lo, hi)


@dataclass(kw_only=True)
class SafeCommandConfig:
    """Real-robot data collection (rwm-u.tex, Appendix "Real-World Data Collection").

    A command is accepted only if its integrated pose stays in a box around the odometry origin;
    after ``max_retries`` failed draws the env gets a command toward the origin.
    """

    box_half_extent_m: tuple[float, float] = (2.0, 2.0)
    """Half sizes (x, y) of the safety box around the origin, in m (the paper gives no size)."""
    max_retries: int = 10
    """Redraws after the first draw before falling back (the paper: "a fixed number")."""
    fallback_speed_mps: float = 0.5
    """Speed of the fallback command toward the origin, capped so that it stops at the origin."""
    integration_substeps: int = 50
    """Midpoint-rule steps used to integrate a command over its duration."""
    check_full_path: bool = True
    """True: every integrated point must lie in the box (an arc can leave and re-enter it);
    False: only the final pose, literally as the paper says."""

    def __post_init__(self):
        lx, ly = (float(v) for v in self.box_half_extent_m)
        if not (lx > 0 and ly > 0):
            raise TaskError(f"`box_half_extent_m` must be two sizes > 0, got {self.box_half_extent_m!r}")
        self.box_half_extent_m = (lx, ly)
        if not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise TaskError(f"`max_retries` must be an integer >= 0, got {self.max_retries!r}")
        if not isinstance(self.integration_substeps, int) or self.integration_substeps < 1:
            raise TaskError(f"`integration_substeps` must be an integer >= 1, got {self.integration_substeps!r}")
        _check_positive(self, "fallback_speed_mps")


_ANYMAL_D_CONTACTS = ("LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH", "LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


@dataclass(kw_only=True)
class VelocityTaskConfig:
    """The velocity-tracking task: reward, termination, command and observation settings.

    Defaults are ANYmal D's (same as :meth:`anymal_d`); :meth:`unitree_g1` gives the humanoid's.
    """

    robot: str = "anymal_d"
    """Profile name the layouts below refer to."""
    dt_s: float = 0.02
    """Control period in s (50 Hz, rwm-u.tex): joint acceleration, air time and dt scaling use it."""
    scale_rewards_by_dt: bool = True
    """Multiply every weighted term by ``dt_s``. True, as the authors' code (Isaac Lab's reward manager)
    does: their weights and their uncertainty penalty ``-lambda * u * dt`` were tuned on that scale, so
    lambda = 1.0 keeps its meaning only if the penalty uses the same setting as the rewards."""
    episode_length_steps: int = 1000
    """Control steps before a time-out (20 s at 50 Hz); a time-out truncates, it does not terminate."""
    weights: RewardWeights = field(default_factory=RewardWeights)
    """Reward term weights (rwm-u.tex Table "Reward weights")."""
    tracking_sigma_lin_vel: float = 0.5
    """sigma_{v_xy} of the tracking kernel exp(-err^2 / sigma^2), in m/s. rwm-u.tex writes sigma = 0.25, which is
    legged_gym's ``tracking_sigma`` (a divisor of the squared error, i.e. sigma^2 = 0.25); the authors' Isaac Lab
    code uses std = sqrt(0.25) = 0.5. With 0.25 as a std, a standing robot earns nothing for tracking, and PPO
    learned to fall at once rather than pay the per-step penalties (our first run, 50 iterations)."""
    tracking_sigma_ang_vel: float = 0.5
    """sigma_{omega_z} of the yaw-rate kernel, in rad/s (same reading as above)."""
    feet_air_time_threshold_s: float = 0.5
    """Air time subtracted at each landing: shorter swings are penalised (Isaac Lab ANYmal: 0.5 s)."""
    feet_air_time_min_command: float = 0.1
    """The air-time reward is paid only while |c_xy| > this, in m/s (Isaac Lab / legged_gym: 0.1)."""
    foot_clearance_target_m: float = 0.1
    """Target swing-foot height in m for the foot-clearance kernel (Isaac Lab's Spot task: 0.1)."""
    foot_clearance_std: float = 0.05
    """Kernel width of foot clearance: exp(-sum_f (h_f - target)^2 tanh(k |v_f|) / std)."""
    foot_clearance_tanh_mult: float = 2.0
    """k in tanh(k |v_f|): how fast a moving foot counts as swinging."""
    default_joint_pos: tuple[float, ...] = DEFAULT_JOINT_POS
    """q_0 in rad, in the profile's joint order: joint deviation and relative joint observations. Default: the
    quadruped's standing pose (:data:`rwmu_rl.robots.quadruped.DEFAULT_JOINT_POS`)."""
    contact_bodies: tuple[str, ...] = _ANYMAL_D_CONTACTS
    """Names of the columns of ``RobotState.contacts``, in profile order."""
    foot_bodies: tuple[str, ...] = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
    """Contact columns that are feet (air time)."""
    undesired_contact_bodies: tuple[str, ...] = ("LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH")
    """Contact columns counted by the undesired-contacts term."""
    termination_contact_bodies: tuple[str, ...] = ()
    """Contact columns whose contact ends the episode, beside the simulator's base contact and the tilt limit.
    (): the paper's task (rwm-u.tex reward table, Isaac Lab's ANYmal-D velocity task): only the base touching
    ends it, a thigh touching is the ``undesired_contacts`` penalty. ``THIGH_FAILURE`` (``failure_rule``
    'thigh'): rwmu's rule before the twentieth session, where a thigh contact ends it too."""
    contact_threshold: float = 0.5
    """A contact value above this counts as contact (0/1 in sim, a probability from the world model)."""
    max_tilt_rad: float = math.radians(70.0)
    """Terminate when the base tilts more than this from upright: g_z > -cos(max_tilt) (mjlab: 70 deg)."""
    obs_joint_pos_relative: bool = True
    """Policy observation holds q - q_0 (Isaac Lab's joint_pos_rel, which the authors build on);
    False: absolute q."""
    commands: CommandConfig = field(default_factory=CommandConfig)
    """Command sampling for training and evaluation."""
    safe_commands: SafeCommandConfig = field(default_factory=SafeCommandConfig)
    """Safety-box command sampling for real-robot data collection."""

    def __post_init__(self):
        _check_positive(self, "dt_s", "tracking_sigma_lin_vel", "tracking_sigma_ang_vel", "foot_clearance_std",
                        "max_tilt_rad")
        if not self.max_tilt_rad < math.pi:
            raise TaskError(f"`max_tilt_rad` must be in (0, pi), got {self.max_tilt_rad!r}")
        if not isinstance(self.episode_length_steps, int) or self.episode_length_steps < 1:
            raise TaskError(f"`episode_length_steps` must be an integer >= 1, got {self.episode_length_steps!r}")
        if self.feet_air_time_threshold_s < 0 or self.feet_air_time_min_command < 0:
            raise TaskError("`feet_air_time_threshold_s` and `feet_air_time_min_command` must be >= 0, got "
                            f"{self.feet_air_time_threshold_s!r} and {self.feet_air_time_min_command!r}")
        self.default_joint_pos = tuple(float(q) for q in self.default_joint_pos)
        if not self.default_joint_pos:
            raise TaskError("`default_joint_pos` must list one position per joint, got an empty tuple")
        self.contact_bodies = tuple(self.contact_bodies)
        for name in ("foot_bodies", "undesired_contact_bodies", "termination_contact_bodies"):
            group = tuple(getattr(self, name))
            unknown = [b for b in group if b not in self.contact_bodies]
            if unknown:
                raise TaskError(f"`{name}` names {unknown}, which are not in `contact_bodies` "
                                f"{list(self.contact_bodies)}")
            setattr(self, name, group)

    @property
    def num_joints(self) -> int:
        """Joint count, from ``default_joint_pos``."""
        return len(self.default_joint_pos)

    @property
    def episode_length_s(self) -> float:
        """Episode length in seconds."""
        return self.episode_length_steps * self.dt_s

    @property
    def foot_ids(self) -> list[int]:
        """Columns of ``RobotState.contacts`` that are feet."""
        return [self.contact_bodies.index(b) for b in self.foot_bodies]

    @property
    def undesired_contact_ids(self) -> list[int]:
        """Columns of ``RobotState.contacts`` counted as undesired contacts."""
        return [self.contact_bodies.index(b) for b in self.undesired_contact_bodies]

    @property
    def termination_contact_ids(self) -> list[int]:
        """Columns of ``RobotState.contacts`` whose contact terminates."""
        return [self.contact_bodies.index(b) for b in self.termination_contact_bodies]

    @property
    def failure_rule(self) -> FailureRule:
        """``paper`` (base contact or tilt ends an episode) or ``thigh`` (a thigh contact too); ``custom`` else."""
        for name, bodies in FAILURE_RULES.items():
            if self.termination_contact_bodies == bodies:
                return name
        return "custom"

    def with_failure_rule(self, rule: str) -> VelocityTaskConfig:
        """This task with the quadruped's failure rule ``rule`` (:data:`FAILURE_RULES`).

        Raises:
            TaskError: an unknown rule, or ``thigh`` on a robot without the quadruped's thighs.
        """
        if rule not in FAILURE_RULES:
            raise TaskError(f"`failure_rule` must be one of {', '.join(FAILURE_RULES)}, got {rule!r}")
        if not set(FAILURE_RULES[rule]) <= set(self.contact_bodies):
            raise TaskError(f"`failure_rule` {rule!r} needs contact columns {list(FAILURE_RULES[rule])}, which the "
                            f"{self.robot} task lacks; use 'paper'")
        if rule == "paper" and self.robot != "anymal_d":
            return self  # the humanoid's pelvis and torso stay its failure
        return dataclasses.replace(self, termination_contact_bodies=FAILURE_RULES[rule])

    @classmethod
    def anymal_d(cls, **overrides) -> VelocityTaskConfig:
        """ANYmal D: the defaults (the paper's failures: base contact or tilt; thigh contacts undesired; feet for
        air time)."""
        return cls(**overrides)

    @classmethod
    def unitree_g1(cls, **overrides) -> VelocityTaskConfig:
        """Unitree G1 (29 DoF), layouts read from the shipped ``unitree_g1`` profile.

        Every profile contact body (all links but the ankles) is undesired; pelvis and torso contacts
        terminate. The profile has no foot contacts, so the air-time term is off (its weight is 0.0).
        """
        profile = load_profile("unitree_g1")
        bodies = profile.streams["contacts"].names
        values = {
            "robot": "unitree_g1",
            "weights": RewardWeights.unitree_g1(),
            "default_joint_pos": humanoid_home_joint_pos("unitree_g1"),  # the robot's home pose
            "contact_bodies": bodies,
            "foot_bodies": (),
            "undesired_contact_bodies": bodies,
            "termination_contact_bodies": ("pelvis", "torso_link"),
        }
        values.update(overrides)
        return cls(**values)


__all__ = ["FAILURE_RULES", "THIGH_FAILURE", "CommandConfig", "FailureRule", "RewardWeights", "SafeCommandConfig", "TaskError", "VelocityTaskConfig"]
