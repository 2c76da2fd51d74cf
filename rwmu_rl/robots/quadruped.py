"""A quadruped robot for the ``anymal_d`` profile: our ANYmal-D-like MJCF, or a user's MJCF with a name map.

:class:`QuadrupedModel` is the config; :meth:`QuadrupedModel.compile` loads the MJCF through ``mujoco.MjSpec``,
checks every mapped name, sets the physics rate, optionally replaces the actuators with PD position actuators
in the profile's joint order, adds one contact sensor per profile contact (thighs, feet) and one for the base,
and returns a :class:`CompiledQuadruped`: the ``MjModel`` plus the index arrays the environment reads.

The shipped model (``assets/quadruped.xml``) follows approximate public ANYmal D figures (ANYbotics product
sheet, ~2021, rounded): about 50 kg, leg segments about 0.3 m, hips about 0.6 m x 0.4 m apart. Its PD gains
(kp 80 Nm/rad, kv 2 Nms/rad) are legged_gym's ANYmal C config; the 80 Nm torque limit is just under ANYdrive's
~85 Nm peak. A user's robot, e.g. a MuJoCo Menagerie quadruped::

    QuadrupedModel(mjcf_path="go2.xml", base_body="base",
                   joint_names={"LF_HAA": "FL_hip_joint", ...}, geom_names={"LF_FOOT": "FL", ...},
                   actuators="replace", add_floor=True)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from rwmu_data.profile import load_profile
from rwmu_rl.errors import RobotError

ASSET_PATH = Path(__file__).parent / "assets" / "quadruped.xml"
LEGS = ("LF", "RF", "LH", "RH")
THIGH_NAMES = tuple(f"{leg}_THIGH" for leg in LEGS)
FOOT_NAMES = tuple(f"{leg}_FOOT" for leg in LEGS)
CONTACT_NAMES = THIGH_NAMES + FOOT_NAMES
"""Contact order of the anymal_d profile's ``observation.privileged``: thighs, then feet."""
# legged_gym ANYmal C default joint angles, also Isaac Lab's ANYMAL_D_CFG initial joint pose (HAA, HFE, KFE per leg,
# the profile's leg order LF, RF, LH, RH; front knees back, hind knees forward). The velocity task's q_0.
DEFAULT_JOINT_POS = (0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8)
_SENSOR_PREFIX = "rwmu_contact_"


@dataclass(kw_only=True)
class QuadrupedModel:
    """Where a quadruped's MJCF is and how its names map onto the profile's."""

    mjcf_path: Path | str = ASSET_PATH
    """The robot's MJCF file. Default: the shipped ANYmal-D-like model."""
    profile: str = "anymal_d"
    """The robot profile whose joint order the environment follows."""
    joint_names: dict[str, str] = field(default_factory=dict)
    """Profile joint name -> the model's joint name; joints not listed keep the profile's name."""
    geom_names: dict[str, str] = field(default_factory=dict)
    """Contact name (LF_THIGH, ..., RH_FOOT) -> the model's geom name; unlisted keep their name."""
    base_body: str = "base"
    """The body of the model's free joint."""
    default_joint_pos: tuple[float, ...] = DEFAULT_JOINT_POS
    """Standing joint angles (rad), profile joint order; also the reset targets."""
    base_height_m: float = 0.585
    """Height of the base origin at reset (m): the shipped model's feet start 2 mm above the floor."""
    actuators: Literal["keep", "replace"] = "keep"
    """keep: use the file's actuators (one per mapped joint); replace: delete them, add PD position actuators."""
    kp: float = 80.0
    """Position gain of replaced actuators (Nm/rad), legged_gym ANYmal C."""
    kv: float = 2.0
    """Velocity gain of replaced actuators (Nms/rad), legged_gym ANYmal C."""
    effort_limit_nm: float = 80.0
    """Torque limit of replaced actuators (Nm), just under ANYdrive's ~85 Nm peak."""
    timestep_s: float = 0.005
    """Physics step (s): 200 Hz."""
    decimation: int = 4
    """Physics steps per control step: 50 Hz control at the default timestep."""
    add_floor: bool = False
    """Add a flat plane to the world (for robot files without a scene)."""

    def __post_init__(self) -> None:
        if len(self.default_joint_pos) != 12:
            raise RobotError(f"`default_joint_pos` must have 12 angles, got {len(self.default_joint_pos)}")
        if self.actuators not in ("keep", "replace"):
            raise RobotError(f"`actuators` must be 'keep' or 'replace', got {self.actuators!r}")
        for name in ("kp", "kv", "effort_limit_nm", "timestep_s", "base_height_m"):
            if getattr(self, name) <= 0:
                raise RobotError(f"`{name}` must be positive, got {getattr(self, name)}")
        if self.decimation < 1:
            raise RobotError(f"`decimation` must be >= 1, got {self.decimation}")
        bad = set(self.geom_names) - set(CONTACT_NAMES)
        if bad:
            raise RobotError(f"`geom_names` keys must be among {CONTACT_NAMES}, got {sorted(bad)}")

    @property
    def control_dt_s(self) -> float:
        """Control period (s)."""
        return self.timestep_s * self.decimation

    def compile(self) -> CompiledQuadruped:
        """Load, check and compile the model.

        Raises:
            RobotError: the file is missing or does not parse, or a mapped joint, geom or body is absent.
        """
        path = Path(self.mjcf_path)
        if not path.is_file():
            raise RobotError(f"{path}: no such MJCF file; set `mjcf_path` to the robot's XML")
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot parse it: {err}") from err
        joints = load_profile(self.profile).joints
        if len(joints) != 12:
            raise RobotError(f"profile {self.profile!r} has {len(joints)} joints; a quadruped needs 12")
        model_joints = [self.joint_names.get(j, j) for j in joints]
        model_geoms = [self.geom_names.get(c, c) for c in CONTACT_NAMES]
        _require(path, "joint", model_joints, {j.name for j in spec.joints}, "joint_names")
        _require(path, "geom", model_geoms, {g.name for g in spec.geoms}, "geom_names")
        _require(path, "body", [self.base_body], {b.name for b in spec.bodies}, "base_body")

        spec.option.timestep = self.timestep_s
        if self.add_floor:
            # Explicit collision bits and friction: the file's default class may set others for its robot geoms.
            spec.worldbody.add_geom(name="rwmu_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                    contype=1, conaffinity=1, friction=[1.0, 0.005, 0.0001])
        if self.actuators == "replace":
            for act in list(spec.actuators):
                spec.delete(act)
            for name in model_joints:
                act = spec.add_actuator(name=f"rwmu_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
                act.set_to_position(kp=self.kp, kv=self.kv)
                act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
                act.forcerange = [-self.effort_limit_nm, self.effort_limit_nm]
        # Contact sensors: data "found" (intprm[0] = 1), no reduction, one match; against every world geom.
        for contact, geom in zip(CONTACT_NAMES, model_geoms, strict=True):
            spec.add_sensor(name=_SENSOR_PREFIX + contact, type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom,
                            reftype=mujoco.mjtObj.mjOBJ_BODY, refname="world", intprm=[1, 0, 1])
        spec.add_sensor(name=_SENSOR_PREFIX + "BASE", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=self.base_body,
                        reftype=mujoco.mjtObj.mjOBJ_BODY, refname="world", intprm=[1, 0, 1])
        try:
            model = spec.compile()
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot compile it: {err}") from err
        return CompiledQuadruped.build(self, model, joints, model_joints, model_geoms)


@dataclass(frozen=True, kw_only=True)
class CompiledQuadruped:
    """A compiled quadruped and where its profile-ordered quantities sit in MuJoCo's arrays."""

    config: QuadrupedModel
    model: mujoco.MjModel
    joint_names: tuple[str, ...]
    """Profile joint names, in profile order."""
    qpos_adr: np.ndarray
    """(12,) qpos index of each profile joint."""
    dof_adr: np.ndarray
    """(12,) qvel index of each profile joint."""
    actuator_ids: np.ndarray
    """(12,) actuator driving each profile joint."""
    contact_adr: np.ndarray
    """(8,) sensordata index of each profile contact (thighs, then feet)."""
    base_contact_adr: int
    """sensordata index of the base-on-world contact sensor."""
    foot_geom_ids: np.ndarray
    """(4,) geom ids of the feet, LF, RF, LH, RH."""
    base_body_id: int
    root_qpos_adr: int
    """qpos index of the free joint (pos 3, then quat w, x, y, z)."""
    root_dof_adr: int
    """qvel index of the free joint (linear velocity world 3, then angular velocity body 3)."""
    default_qpos: np.ndarray
    """(nq,) standing pose: base at ``base_height_m``, level, default joint angles."""

    @property
    def bad_contact_adr(self) -> np.ndarray:
        """sensordata indices of the contacts that end an episode whatever the task: the base. A thigh contact is
        the task's to judge (``VelocityTaskConfig.termination_contact_bodies``, the paper's: a penalty only)."""
        return np.r_[self.base_contact_adr]

    @classmethod
    def build(cls, config: QuadrupedModel, model: mujoco.MjModel, joints: tuple[str, ...],
              model_joints: list[str], model_geoms: list[str]) -> CompiledQuadruped:
        """Resolve the index arrays of a compiled model (see :meth:`QuadrupedModel.compile`)."""
        path = config.mjcf_path
        jnt_ids = np.array([model.joint(n).id for n in model_joints])
        if np.any(model.jnt_type[jnt_ids] != mujoco.mjtJoint.mjJNT_HINGE):
            raise RobotError(f"{path}: every mapped joint must be a hinge")
        base_id = model.body(config.base_body).id
        root = model.body_jntadr[base_id]
        if root < 0 or model.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
            raise RobotError(f"{path}: body {config.base_body!r} has no free joint; set `base_body`")
        actuator_ids = np.full(12, -1)
        for a in range(model.nu):
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                hits = np.flatnonzero(jnt_ids == model.actuator_trnid[a, 0])
                actuator_ids[hits] = a
        if np.any(actuator_ids < 0) or model.nu != 12:
            raise RobotError(f"{path}: needs exactly one actuator per mapped joint (has {model.nu}); "
                             "set `actuators='replace'` to add PD position actuators")
        sensor_adr = {model.sensor(i).name: model.sensor_adr[i] for i in range(model.nsensor)}
        default_qpos = model.qpos0.copy()
        qpos_adr = model.jnt_qposadr[jnt_ids]
        default_qpos[model.jnt_qposadr[root]:model.jnt_qposadr[root] + 7] = [0, 0, config.base_height_m, 1, 0, 0, 0]
        default_qpos[qpos_adr] = config.default_joint_pos
        return cls(
            config=config, model=model, joint_names=tuple(joints), qpos_adr=qpos_adr,
            dof_adr=model.jnt_dofadr[jnt_ids], actuator_ids=actuator_ids,
            contact_adr=np.array([sensor_adr[_SENSOR_PREFIX + c] for c in CONTACT_NAMES]),
            base_contact_adr=int(sensor_adr[_SENSOR_PREFIX + "BASE"]),
            foot_geom_ids=np.array([model.geom(g).id for g in model_geoms[4:]]),
            base_body_id=int(base_id), root_qpos_adr=int(model.jnt_qposadr[root]),
            root_dof_adr=int(model.jnt_dofadr[root]), default_qpos=default_qpos,
        )

    @property
    def total_mass_kg(self) -> float:
        """Mass of the robot (the base's subtree), kg."""
        return float(self.model.body_subtreemass[self.base_body_id])


def _require(path: Path, kind: str, names: list[str], present: set[str], field_name: str) -> None:
    missing = [n for n in names if n not in present]
    if missing:
        raise RobotError(f"{path}: no {kind} named {missing}; map the profile's names with `{field_name}` "
                         f"(the file has {sorted(n for n in present if n)[:20]})")


__all__ = ["ASSET_PATH", "CONTACT_NAMES", "DEFAULT_JOINT_POS", "FOOT_NAMES", "LEGS", "THIGH_NAMES",
           "CompiledQuadruped", "QuadrupedModel", "RobotError"]
