"""A 7-DoF arm for the ``franka_reach`` profile: our Franka-Panda-like MJCF.

:class:`ArmModel` is the config; :meth:`ArmModel.compile` loads the MJCF through ``mujoco.MjSpec``, checks the
profile's joint names and the end-effector body, sets the physics rate and returns a :class:`CompiledArm`: the
``MjModel`` plus the profile-ordered index arrays the environment reads.

The shipped model (``assets/arm7.xml``) follows approximate public Panda figures (datasheet and DH table,
rounded): link offsets 0.333 / 0.316 / 0.0825 / 0.384 / 0.088 / 0.107 m, the datasheet's joint and torque limits,
link masses of a few kg (16.8 kg moving, hand included), Menagerie's panda PD gains, every link gravity compensated.
Its ready pose puts the hand at (0.307, 0, 0.590) m and the TCP at (0.307, 0, 0.487) m, pointing down,
as the real Panda's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from rwmu_data.profile import load_profile
from rwmu_rl.robots.quadruped import RobotError

ARM_ASSET_PATH = Path(__file__).parent / "assets" / "arm7.xml"
# Franka's "ready" pose (franka_ros / MoveIt default), rad.
ARM_DEFAULT_JOINT_POS = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


@dataclass(kw_only=True)
class ArmModel:
    """Where an arm's MJCF is, its reset pose and its rates."""

    mjcf_path: Path | str = ARM_ASSET_PATH
    """The robot's MJCF file: hinge joints and one position actuator each, named as the profile's joints."""
    profile: str = "franka_reach"
    """The robot profile whose joint order the environment follows."""
    ee_body: str = "ee"
    """The end-effector (TCP) body; its frame is the end-effector pose of the state."""
    default_joint_pos: tuple[float, ...] = ARM_DEFAULT_JOINT_POS
    """Reset joint angles (rad), profile joint order; the action offsets are relative to it."""
    timestep_s: float = 0.002
    """Physics step (s): 500 Hz."""
    decimation: int = 10
    """Physics steps per control step: 50 Hz control (the profile's fps) at the default timestep."""

    def __post_init__(self) -> None:
        if len(self.default_joint_pos) != 7:
            raise RobotError(f"`default_joint_pos` must have 7 angles, got {len(self.default_joint_pos)}")
        if self.timestep_s <= 0:
            raise RobotError(f"`timestep_s` must be positive, got {self.timestep_s}")
        if self.decimation < 1:
            raise RobotError(f"`decimation` must be >= 1, got {self.decimation}")

    @property
    def control_dt_s(self) -> float:
        """Control period (s)."""
        return self.timestep_s * self.decimation

    def compile(self) -> CompiledArm:
        """Load, check and compile the model.

        Raises:
            RobotError: the file is missing or does not parse, or a profile joint, its actuator or the
                end-effector body is absent.
        """
        path = Path(self.mjcf_path)
        if not path.is_file():
            raise RobotError(f"{path}: no such MJCF file; set `mjcf_path` to the robot's XML")
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot parse it: {err}") from err
        joints = load_profile(self.profile).joints
        present = {j.name for j in spec.joints}
        missing = [j for j in joints if j not in present]
        if missing:
            raise RobotError(f"{path}: no joint named {missing}; the file has {sorted(n for n in present if n)}")
        if self.ee_body not in {b.name for b in spec.bodies}:
            raise RobotError(f"{path}: no body named {self.ee_body!r}; set `ee_body`")
        spec.option.timestep = self.timestep_s
        try:
            model = spec.compile()
        except ValueError as err:
            raise RobotError(f"{path}: MuJoCo cannot compile it: {err}") from err
        return CompiledArm.build(self, model, joints)


@dataclass(frozen=True, kw_only=True)
class CompiledArm:
    """A compiled arm and where its profile-ordered quantities sit in MuJoCo's arrays."""

    config: ArmModel
    model: mujoco.MjModel
    joint_names: tuple[str, ...]
    """Profile joint names, in profile order."""
    qpos_adr: np.ndarray
    """(7,) qpos index of each profile joint."""
    dof_adr: np.ndarray
    """(7,) qvel index of each profile joint."""
    actuator_ids: np.ndarray
    """(7,) actuator driving each profile joint."""
    joint_range: np.ndarray
    """(7, 2) joint limits (rad), profile order."""
    ee_body_id: int
    default_qpos: np.ndarray
    """(nq,) the default joint angles."""

    @classmethod
    def build(cls, config: ArmModel, model: mujoco.MjModel, joints: tuple[str, ...]) -> CompiledArm:
        """Resolve the index arrays of a compiled model (see :meth:`ArmModel.compile`)."""
        path = config.mjcf_path
        jnt_ids = np.array([model.joint(n).id for n in joints])
        if np.any(model.jnt_type[jnt_ids] != mujoco.mjtJoint.mjJNT_HINGE):
            raise RobotError(f"{path}: every profile joint must be a hinge")
        actuator_ids = np.full(len(joints), -1)
        for a in range(model.nu):
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                actuator_ids[np.flatnonzero(jnt_ids == model.actuator_trnid[a, 0])] = a
        if np.any(actuator_ids < 0) or model.nu != len(joints):
            raise RobotError(f"{path}: needs exactly one position actuator per profile joint (has {model.nu})")
        qpos_adr = model.jnt_qposadr[jnt_ids]
        default_qpos = model.qpos0.copy()
        default_qpos[qpos_adr] = config.default_joint_pos
        return cls(config=config, model=model, joint_names=tuple(joints), qpos_adr=qpos_adr,
                   dof_adr=model.jnt_dofadr[jnt_ids], actuator_ids=actuator_ids,
                   joint_range=model.jnt_range[jnt_ids].copy(), ee_body_id=int(model.body(config.ee_body).id),
                   default_qpos=default_qpos)

    @property
    def total_mass_kg(self) -> float:
        """Mass of the moving links (the first joint's body subtree), kg."""
        first = self.model.actuator_trnid[self.actuator_ids[0], 0]
        return float(self.model.body_subtreemass[self.model.jnt_bodyid[first]])


__all__ = ["ARM_ASSET_PATH", "ARM_DEFAULT_JOINT_POS", "ArmModel", "CompiledArm"]
