"""The MuJoCo G1-like humanoid and its batched env: model facts, standing, profile layout, resets, errors."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from rwmu_data.profile import load_profile
from rwmu_rl.envs import EnvError, HumanoidEnv, HumanoidEnvConfig, real_domain
from rwmu_rl.robots import HUMANOID_ASSET_PATH, HumanoidModel, RobotError
from rwmu_rl.tasks.state import join_features
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig


@pytest.fixture(scope="module")
def g1():
    """The shipped ``unitree_g1`` profile."""
    return load_profile("unitree_g1")


def make_env(num_envs: int = 2, **kwargs) -> HumanoidEnv:
    return HumanoidEnv(HumanoidEnvConfig(num_envs=num_envs, **kwargs))


def home_targets(env: HumanoidEnv) -> torch.Tensor:
    return torch.tensor(env.robot.config.default_joint_pos, dtype=torch.float64).expand(env.num_envs, 29)


def tilt_rad(env: HumanoidEnv) -> torch.Tensor:
    """(num_envs,) angle between the pelvis z axis and world up: acos(-g_z)."""
    return torch.acos(-env.state(noisy=False).projected_gravity_b[:, 2].clamp(-1, 1))


def test_model_has_the_profile_joints_mass_rates_and_floor_only_collisions(g1):
    robot = HumanoidModel().compile()
    model = robot.model
    assert robot.joint_names == g1.joints and robot.num_joints == 29 and model.nu == 29
    assert [model.joint(j).name for j in model.dof_jntid[robot.dof_adr]] == list(g1.joints)
    assert [model.joint(model.actuator_trnid[a, 0]).name for a in robot.actuator_ids] == list(g1.joints)
    assert robot.contact_names == g1.streams["contacts"].names and len(robot.contact_adr) == 26
    assert 30.0 <= robot.total_mass_kg <= 40.0
    assert model.opt.timestep == 0.005 and robot.config.decimation == 4
    assert robot.config.control_dt_s == pytest.approx(0.02)
    assert robot.config.default_joint_pos == VelocityTaskConfig.unitree_g1().default_joint_pos
    kp, kv = robot.config.gains(g1.joints)
    np.testing.assert_allclose(model.actuator_gainprm[robot.actuator_ids, 0], kp)
    np.testing.assert_allclose(model.actuator_biasprm[robot.actuator_ids, 1:3], -np.stack([kp, kv], axis=1))
    assert kp[g1.joints.index("left_knee_joint")] == 400.0 and kp[g1.joints.index("right_wrist_yaw_joint")] == 20.0
    for side in ("left", "right"):
        foot = model.geom(f"{side}_foot")
        assert foot.type == mujoco.mjtGeom.mjGEOM_BOX and model.body(model.geom_bodyid[foot.id]).name == f"{side}_ankle_roll_link"
    # Robot geoms collide with the floor, never with each other: (contype_a & conaffinity_b) | (b & a) == 0.
    robot_geoms = np.flatnonzero(model.geom_bodyid > 0)
    ct, ca = model.geom_contype[robot_geoms], model.geom_conaffinity[robot_geoms]
    assert not ((ct[:, None] & ca[None, :]) | (ct[None, :] & ca[:, None])).any()
    floor = model.geom("floor").id
    colliding = robot_geoms[(ct & model.geom_conaffinity[floor]) > 0]
    assert set(robot.foot_geom_ids) <= set(colliding) and model.geom("torso").id in colliding


def test_stands_for_10_seconds_under_pd_at_the_home_pose():
    env = make_env(num_envs=4)
    targets = home_targets(env)
    start_height = env.base_height.clone()
    min_ratio, max_tilt = 1.0, 0.0
    for _ in range(500):  # 10 s at 50 Hz
        env.step(targets)
        assert not env.bad_contact.any() and not env.sim_warning.any()
        min_ratio = min(min_ratio, (env.base_height / start_height).min().item())
        max_tilt = max(max_tilt, tilt_rad(env).max().item())
    assert min_ratio > 0.6 and max_tilt < math.radians(15)
    state = env.state(noisy=False)
    assert env.foot_contacts.eq(1).all() and state.contacts.eq(0).all()
    assert state.base_lin_vel_b.abs().max() < 0.02 and state.joint_vel.abs().max() < 0.1
    # The bent knees carry the weight: 34 kg x 9.81 / 2 legs ~ 167 N on a ~0.1 m lever -> over 5 Nm each.
    knees = [env.robot.joint_names.index(j) for j in ("left_knee_joint", "right_knee_joint")]
    assert state.joint_torque[:, knees].abs().min() > 5.0


def test_state_is_the_profiles_96_wide_observation_and_privileged_is_30_wide(g1):
    env = make_env(num_envs=3)
    gen = torch.Generator().manual_seed(0)
    for _ in range(50):  # settle, then move so that velocities and torques are not trivial
        env.step(home_targets(env))
    env.step(home_targets(env) + 0.1 * torch.randn(3, 29, generator=gen, dtype=torch.float64))
    state = env.state(noisy=False)
    obs = join_features(g1, state)["observation.state"]
    names = g1.features["observation.state"].names
    assert obs.shape == (3, 96) and obs.dtype == torch.float32 and len(names) == 96
    # Independent of the env's index arrays: MuJoCo's own data of sim 1, by name.
    model, data = env.batch.get_model(1), env.batch.get_data(1)
    mujoco.mj_forward(model, data)
    pelvis = model.body("pelvis").id
    vel_local = np.zeros(6)  # (angular, linear) at the pelvis origin, pelvis frame (XBODY: not the CoM frame)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, pelvis, vel_local, 1)
    expected = {"base_lin_vel_x_b": vel_local[3], "base_lin_vel_z_b": vel_local[5],
                "base_ang_vel_y_b": vel_local[1],
                "gravity_x_b": -data.xmat[pelvis][6], "gravity_z_b": -data.xmat[pelvis][8],  # R^T (0, 0, -1)
                "joint_pos.left_knee_joint": data.joint("left_knee_joint").qpos[0],
                "joint_pos.waist_yaw_joint": data.joint("waist_yaw_joint").qpos[0],
                "joint_vel.right_ankle_pitch_joint": data.joint("right_ankle_pitch_joint").qvel[0],
                "joint_vel.left_wrist_yaw_joint": data.joint("left_wrist_yaw_joint").qvel[0]}
    for name, value in expected.items():
        assert obs[1, names.index(name)].item() == pytest.approx(value, abs=1e-5), name

    privileged = env.privileged()
    assert privileged.shape == (3, 30) == (3, len(g1.features["observation.privileged"].names))
    torch.testing.assert_close(privileged[:, :26], state.contacts)
    settled = make_env(num_envs=3)
    for _ in range(50):
        settled.step(home_targets(settled))
    privileged = settled.privileged()
    # Torques are those applied during the last physics step; mj_forward recomputes them one step later, which
    # for a robot standing still changes them little.
    torque = join_features(g1, settled.state(noisy=False))["observation.state"][1, names.index(
        "joint_torque.left_knee_joint")].item()
    data = settled.batch.get_data(1)
    mujoco.mj_forward(settled.batch.get_model(1), data)
    assert torque == pytest.approx(data.actuator("left_knee_joint").force[0], abs=0.1) and abs(torque) > 5.0
    # Standing: no body contact, both feet on the floor (heights within 5 mm of it), feet still.
    assert privileged[:, :26].eq(0).all() and settled.foot_contacts.eq(1).all()
    assert privileged[:, 26:28].abs().max() < 0.005 and privileged[:, 28:30].max() < 0.01


def test_reset_by_index_touches_only_those_envs():
    env = make_env(num_envs=4)
    gen = torch.Generator().manual_seed(1)
    for _ in range(10):
        env.step(home_targets(env) + 0.1 * torch.randn(4, 29, generator=gen, dtype=torch.float64))
    before, pos_before, priv_before = env.state(noisy=False), env.base_pos_w.clone(), env.privileged()
    env.reset(torch.tensor([1, 3]))
    after = env.state(noisy=False)
    for name in ("joint_pos", "joint_vel", "base_lin_vel_b", "joint_torque", "contacts"):
        torch.testing.assert_close(getattr(after, name)[[0, 2]], getattr(before, name)[[0, 2]], rtol=0, atol=0)
    torch.testing.assert_close(env.base_pos_w[[0, 2]], pos_before[[0, 2]], rtol=0, atol=0)
    torch.testing.assert_close(env.privileged()[[0, 2], :28], priv_before[[0, 2], :28], rtol=0, atol=0)
    np.testing.assert_allclose(env.base_height[[1, 3]], HumanoidModel().base_height_m)
    offsets = after.joint_pos[[1, 3]] - torch.tensor(HumanoidModel().default_joint_pos, dtype=torch.float32)
    assert 0 < offsets.abs().max() <= env.config.reset_joint_noise_rad + 1e-6
    assert after.joint_vel[[1, 3]].eq(0).all() and env.step_count.tolist() == [10, 0, 10, 0]
    with pytest.raises(EnvError, match=r"\(4, 29\)"):
        env.step(torch.zeros(4, 12))


def test_the_real_domain_applies_to_the_humanoid():
    sim_env, real_env = make_env(num_envs=2), make_env(num_envs=2, domain=real_domain("unitree_g1"))
    sim_m, real_m = sim_env.batch.get_model(1), real_env.batch.get_model(1)
    pelvis, acts, dofs = sim_env.robot.base_body_id, sim_env.robot.actuator_ids, sim_env.robot.dof_adr
    # The G1's own gap: 10 % of its 34 kg as payload, joint friction and damping sized to its joints.
    assert real_m.body_mass[pelvis] == pytest.approx(sim_m.body_mass[pelvis] + 3.5)
    np.testing.assert_allclose(real_m.dof_frictionloss[dofs], sim_m.dof_frictionloss[dofs] + 0.15)
    np.testing.assert_allclose(real_m.dof_damping[dofs], sim_m.dof_damping[dofs] + 0.05)
    from rwmu_rl.envs.velocity_env import g1_world_config

    assert g1_world_config("real", num_envs=1).env.domain == real_domain("unitree_g1")
    with pytest.raises(Exception, match="no real gap for robot 'spot'"):
        real_domain("spot")
    np.testing.assert_allclose(real_m.geom_friction[:, 0], 0.6)
    np.testing.assert_allclose(real_m.actuator_gainprm[acts, 0], 0.9 * sim_m.actuator_gainprm[acts, 0])
    assert real_env.domain_params.latency_steps.tolist() == [1, 1]
    real_env.step(home_targets(real_env))
    assert not torch.equal(real_env.state().joint_vel, real_env.state(noisy=False).joint_vel)


def test_bad_robot_files_are_clear_errors(tmp_path):
    with pytest.raises(RobotError, match=r"absent\.xml: no such MJCF"):
        HumanoidModel(mjcf_path=tmp_path / "absent.xml").compile()
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='pelvis'>")
    with pytest.raises(RobotError, match=r"broken\.xml: MuJoCo cannot parse it"):
        HumanoidModel(mjcf_path=broken).compile()
    renamed = tmp_path / "renamed.xml"
    renamed.write_text(HUMANOID_ASSET_PATH.read_text().replace('"left_knee_joint"', '"l_knee"'))
    with pytest.raises(RobotError, match=r"renamed\.xml: no joint named \['left_knee_joint'\]"):
        HumanoidModel(mjcf_path=renamed).compile()
    with pytest.raises(RobotError, match="exactly one `kp`/`kv` group"):
        HumanoidModel(kp={"hip": 1.0, "leg": 1.0}, kv={"hip": 1.0, "leg": 1.0}).compile()
    with pytest.raises(RobotError, match="`default_joint_pos` must have 29"):
        HumanoidModel(default_joint_pos=(0.0,) * 12).compile()
