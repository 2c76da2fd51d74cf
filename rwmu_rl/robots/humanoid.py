"""A humanoid robot for the ``unitree_g1`` profile: our Unitree-G1-like 29-DoF MJCF.

:class:`HumanoidModel` is the config; :meth:`HumanoidModel.compile` loads the MJCF through ``mujoco.MjSpec``,
checks every profile name (29 joints, 26 contact bodies) and the feet, sets the physics rate, adds one contact
sensor per profile contact body and one per foot, writes the PD gains of each joint group into the position
actuators and returns a :class:`CompiledHumanoid`: the ``MjModel`` plus the index arrays the environment reads.

The shipped model (``assets/humanoid.xml``, its header lists the figures and their sources) weighs 34 kg and
stands about 1.3 m. Its gains are stiffer than the RL configs' (unitree_rl_gym's G1: hip 100, knee 150,
ankle 40 Nm/rad), because there a policy balances the robot, while here fixed targets at the home pose must hold
it up. On flat feet the robot is an inverted pendulum: the two ankles together, in series with the knees and
hips, must be well above m g h = 34 kg x 9.81 x 0.66 m ~ 220 Nm/rad. Measured over 10 s from 64 noisy resets: the
unitree_rl_gym gains drop all 64, ankles at 150 Nm/rad (the rest as below) drop 59, the defaults none (also none
of 256 under the quadruped's ``real_domain()``, measured before the G1 had its own gap).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from rwmu_data.profile import load_profile
from rwmu_rl.robots.quadruped import RobotError

HUMANOID_ASSET_PATH = Path(__file__).parent / "assets" / "humanoid.xml"
HUMANOID_FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
"""Foot bodies, left then right: the order of the profile's foot height and foot speed columns."""
HUMANOID_FOOT_GEOMS = ("left_foot", "right_foot")
"""The box geoms that are the soles, left then right."""
HUMANOID_BAD_CONTACT_BODIES = ("pelvis", "torso_link")
"""Bodies whose floor contact means the robot fell (the task's termination contacts)."""
# Joint group (a regular expression searched in the profile joint name) -> PD gain. Each joint must match
# exactly one group. kv ~ kp / 40, near unitree_rl_gym's G1 leg ratios (hip 100 / 2, knee 150 / 4).
HUMANOID_KP = {"hip": 300.0, "knee": 400.0, "ankle": 300.0, "waist": 200.0, "shoulder|elbow": 40.0, "wrist": 20.0}
HUMANOID_KV = {"hip": 8.0, "knee": 10.0, "ankle": 8.0, "waist": 5.0, "shoulder|elbow": 1.0, "wrist": 0.5}
HUMANOID_HOME_POSE = {
    "left_hip_pitch_joint": -0.312, "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669, "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363, "right_ankle_pitch_joint": -0.363,
    "left_elbow_joint": 0.6, "right_elbow_joint": 0.6,
    "left_shoulder_pitch_joint": 0.2, "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2,
}
"""Unitree G1 29-DoF knees-bent home pose in rad, by joint name (mjlab / unitree_rl_lab HOME_KEYFRAME); every other
joint 0. The standing pose of :class:`HumanoidModel` and the velocity task's q_0."""
_SENSOR_PREFIX = "rwmu_contact_"


def humanoid_home_joint_pos(profile: str = "unitree_g1") -> tuple[float, ...]:
    """:data:`HUMANOID_HOME_POSE` in ``profile``'s joint order (rad). Shape: (num_joints,)."""
    return tuple(float(HUMANOID_HOME_POSE.get(j, 0.0)) for j in load_profile(profile).joints)


@dataclass(kw_only=True)
class HumanoidModel:
    """Where the humanoid's MJCF is, its standing pose, PD gains and rates."""

    mjcf_path: Path | str = HUMANOID_ASSET_PATH
    """The robot's MJCF file; it must use the profile's joint and contact-body names. Default: the shipped one."""
    profile: str = "unitree_g1"
    """The robot profile whose joint and contact order the environment follows."""
    base_body: str = "pelvis"
    """The body of the model's free joint (the base whose velocities and gravity are observed)."""
    default_joint_pos: tuple[float, ...] = field(default_factory=humanoid_home_joint_pos)
    """Standing joint angles (rad), profile joint order; also the reset targets. Default: the G1 home pose
    (:data:`HUMANOID_HOME_POSE`, knees bent), which the velocity task also takes as its q_0."""
    base_height_m: float = 0.757
    """Height of the pelvis origin at reset (m): the shipped model's soles start 2 mm above the floor."""
    kp: dict[str, float] = field(default_factory=lambda: dict(HUMANOID_KP))
    """Position gain (Nm/rad) per joint group: regular expression searched in the joint name -> gain."""
    kv: dict[str, float] = field(default_factory=lambda: dict(HUMANOID_KV))
    """Velocity gain (Nms/rad) per joint group; the same groups as ``kp``."""
    timestep_s: float = 0.005
    """Physics step (s): 200 Hz."""
    decimation: int = 4
    """Physics steps per control step: 50 Hz control at the default timestep."""

    def __post_init__(self) -> None:
        self.default_joint_pos = tuple(float(q) for q in self.default_joint_pos)
        for name in ("timestep_s", "base_height_m"):
            if getattr(self, name) <= 0:
                raise RobotError(f"`{name}` must be positive, got {getattr(self, name)}")
        if self.decimation < 1:
            raise RobotError(f"`decimation` must be >= 1, got {self.decimation}")
        if set(self.kp) != set(self.kv):
            raise RobotError(f"`kp` and `kv` must name the same joint groups, got {sorted(self.kp)} and "
                             f"{sorted(self.kv)}")
        for name in ("kp", "kv"):
            bad = {k: v for k, v in getattr(self, name).items() if not v >= 0}
            if bad:
                raise RobotError(f"`{name}` gains must be >= 0, got {bad}")

    @property
    def control_dt_s(self) -> float:
        """Control period (s)."""
        return self.timestep_s * self.decimation

    def gains(self, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(kp, kv) per joint, in the order of ``joints``.

        Raises:
            RobotError: a joint matches no group or several, or a group matches no joint.
        """
        groups = {j: [g for g in self.kp if re.search(g, j)] for j in joints}
        bad = {j: g for j, g in groups.items() if len(g) != 1}
        if bad:
            raise RobotError(f"each joint must match exactly one `kp`/`kv` group, got {bad}; "
                             f"groups are {list(self.kp)}")
        unused = set(self.kp) - {g[0] for g in groups.values()}
        if unused:
            raise RobotError(f"`kp`/`kv` groups {sorted(unused)} match no joint of {list(joints)}")
        return (np.array([self.kp[groups[j][0]] for j in joints]),
                np.array([self.kv[groups[j][0]] for j in joints]))

    def compile(self) -> CompiledHumanoid:
        """Load, check and compile the model.

        Raises:
            RobotError: the file is missing or does not parse, a profile joint or contact body, a foot or the
                base is absent, the joint count or actuators do not fit, or the gains do not cover the joints.
        """
        path = Path(self.mjcf_path)
        if not path.is_file():
            raise RobotError(f"{path}: no such MJCF file; set `mjcf_path` to the robot's XML")
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot parse it: {err}") from err
        profile = load_profile(self.profile)
        joints, contacts = profile.joints, profile.streams["contacts"].names
        if len(self.default_joint_pos) != len(joints):
            raise RobotError(f"`default_joint_pos` must have {len(joints)} angles (profile {self.profile!r}), "
                             f"got {len(self.default_joint_pos)}")
        kp, kv = self.gains(joints)
        bodies = {b.name for b in spec.bodies}
        _require(path, "joint", joints, {j.name for j in spec.joints}, f"profile {self.profile!r}'s `joints`")
        _require(path, "body", contacts, bodies, f"profile {self.profile!r}'s contact bodies")
        _require(path, "body", HUMANOID_FOOT_BODIES, bodies, "the feet")
        _require(path, "geom", HUMANOID_FOOT_GEOMS, {g.name for g in spec.geoms}, "the soles")
        _require(path, "body", [self.base_body], bodies, "`base_body`")

        spec.option.timestep = self.timestep_s
        # Contact sensors: data "found" (intprm[0] = 1), no reduction, one match; the body's own geoms against
        # every world geom (the floor).
        for body in (*contacts, *HUMANOID_FOOT_BODIES):
            spec.add_sensor(name=_SENSOR_PREFIX + body, type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body,
                            reftype=mujoco.mjtObj.mjOBJ_BODY, refname="world", intprm=[1, 0, 1])
        try:
            model = spec.compile()
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot compile it: {err}") from err
        robot = CompiledHumanoid.build(self, model, joints, contacts)
        # Position actuator: force = kp (target - q) - kv qdot, i.e. gainprm[0] = kp, biasprm[1:3] = -kp, -kv.
        model.actuator_gainprm[robot.actuator_ids, 0] = kp
        model.actuator_biasprm[robot.actuator_ids, 1] = -kp
        model.actuator_biasprm[robot.actuator_ids, 2] = -kv
        return robot


@dataclass(frozen=True, kw_only=True)
class CompiledHumanoid:
    """A compiled humanoid and where its profile-ordered quantities sit in MuJoCo's arrays."""

    config: HumanoidModel
    model: mujoco.MjModel
    joint_names: tuple[str, ...]
    """Profile joint names, in profile order."""
    contact_names: tuple[str, ...]
    """Profile contact bodies, in the order of ``observation.privileged``."""
    qpos_adr: np.ndarray
    """(29,) qpos index of each profile joint."""
    dof_adr: np.ndarray
    """(29,) qvel index of each profile joint."""
    actuator_ids: np.ndarray
    """(29,) actuator driving each profile joint."""
    contact_adr: np.ndarray
    """(26,) sensordata index of each profile contact body's floor-contact sensor."""
    bad_contact_ids: np.ndarray
    """(2,) columns of ``contact_adr`` that are pelvis and torso."""
    foot_contact_adr: np.ndarray
    """(2,) sensordata index of the left and right foot's floor-contact sensor."""
    foot_body_ids: np.ndarray
    """(2,) left and right ankle roll link."""
    foot_geom_ids: np.ndarray
    """(2,) left and right sole box."""
    base_body_id: int
    root_qpos_adr: int
    """qpos index of the free joint (pos 3, then quat w, x, y, z)."""
    root_dof_adr: int
    """qvel index of the free joint (linear velocity world 3, then angular velocity body 3)."""
    default_qpos: np.ndarray
    """(nq,) standing pose: base at ``base_height_m``, level, default joint angles."""

    @classmethod
    def build(cls, config: HumanoidModel, model: mujoco.MjModel, joints: tuple[str, ...],
              contacts: tuple[str, ...]) -> CompiledHumanoid:
        """Resolve the index arrays of a compiled model (see :meth:`HumanoidModel.compile`)."""
        path = config.mjcf_path
        jnt_ids = np.array([model.joint(n).id for n in joints])
        if np.any(model.jnt_type[jnt_ids] != mujoco.mjtJoint.mjJNT_HINGE):
            raise RobotError(f"{path}: every profile joint must be a hinge")
        base_id = model.body(config.base_body).id
        root = model.body_jntadr[base_id]
        if root < 0 or model.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
            raise RobotError(f"{path}: body {config.base_body!r} has no free joint; set `base_body`")
        actuator_ids = np.full(len(joints), -1)
        for a in range(model.nu):
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                actuator_ids[jnt_ids == model.actuator_trnid[a, 0]] = a
        is_position = model.actuator_biastype[actuator_ids] == mujoco.mjtBias.mjBIAS_AFFINE
        if np.any(actuator_ids < 0) or model.nu != len(joints) or not is_position.all():
            raise RobotError(f"{path}: needs exactly one <position> actuator per profile joint "
                             f"({len(joints)}), has {model.nu} actuators")
        sensor_adr = {model.sensor(i).name: int(model.sensor_adr[i]) for i in range(model.nsensor)}
        qpos_adr = model.jnt_qposadr[jnt_ids]
        default_qpos = model.qpos0.copy()
        q = model.jnt_qposadr[root]
        default_qpos[q:q + 7] = [0, 0, config.base_height_m, 1, 0, 0, 0]
        default_qpos[qpos_adr] = config.default_joint_pos
        return cls(
            config=config, model=model, joint_names=tuple(joints), contact_names=tuple(contacts),
            qpos_adr=qpos_adr, dof_adr=model.jnt_dofadr[jnt_ids], actuator_ids=actuator_ids,
            contact_adr=np.array([sensor_adr[_SENSOR_PREFIX + b] for b in contacts]),
            bad_contact_ids=np.array([contacts.index(b) for b in HUMANOID_BAD_CONTACT_BODIES]),
            foot_contact_adr=np.array([sensor_adr[_SENSOR_PREFIX + b] for b in HUMANOID_FOOT_BODIES]),
            foot_body_ids=np.array([model.body(b).id for b in HUMANOID_FOOT_BODIES]),
            foot_geom_ids=np.array([model.geom(g).id for g in HUMANOID_FOOT_GEOMS]),
            base_body_id=int(base_id), root_qpos_adr=int(q), root_dof_adr=int(model.jnt_dofadr[root]),
            default_qpos=default_qpos,
        )

    @property
    def num_joints(self) -> int:
        """Actuated joints (29)."""
        return len(self.joint_names)

    @property
    def bad_contact_adr(self) -> np.ndarray:
        """sensordata indices of the contacts that end an episode: pelvis and torso."""
        return self.contact_adr[self.bad_contact_ids]

    @property
    def total_mass_kg(self) -> float:
        """Mass of the robot (the base's subtree), kg."""
        return float(self.model.body_subtreemass[self.base_body_id])


def _require(path: Path, kind: str, names, present: set[str], what: str) -> None:
    missing = [n for n in names if n not in present]
    if missing:
        raise RobotError(f"{path}: no {kind} named {missing} (required by {what}); rename them in the file "
                         f"(it has {sorted(n for n in present if n)[:20]})")


__all__ = ["HUMANOID_ASSET_PATH", "HUMANOID_BAD_CONTACT_BODIES", "HUMANOID_FOOT_BODIES", "HUMANOID_FOOT_GEOMS",
           "HUMANOID_HOME_POSE", "HUMANOID_KP", "HUMANOID_KV", "CompiledHumanoid", "HumanoidModel",
           "humanoid_home_joint_pos"]
