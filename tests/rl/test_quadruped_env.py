"""The MuJoCo quadruped and its batched env: layout, standing, frames, resets, determinism, domains, name maps."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest
import torch

from rwmu_rl.envs import DomainConfig, DomainError, QuadrupedEnv, QuadrupedEnvConfig, real_domain, sim_domain
from rwmu_rl.quat import quat_yaw
from rwmu_rl.robots import ASSET_PATH, QuadrupedModel, RobotError
from rwmu_rl.tasks.state import RobotState, join_features

STANDING_HEIGHT_M = 0.562  # the shipped model settles here under the default pose (knees sag under kp 80)


def make_env(num_envs: int = 2, **kwargs) -> QuadrupedEnv:
    return QuadrupedEnv(QuadrupedEnvConfig(num_envs=num_envs, **kwargs))


def default_targets(env: QuadrupedEnv) -> torch.Tensor:
    return torch.tensor(env.robot.config.default_joint_pos, dtype=torch.float64).expand(env.num_envs, 12)


def random_targets(env: QuadrupedEnv, gen: torch.Generator, scale: float = 0.2) -> torch.Tensor:
    return default_targets(env) + scale * torch.randn(env.num_envs, 12, generator=gen)


def test_robot_has_profile_joints_mass_and_rates(anymal):
    robot = QuadrupedModel().compile()
    model = robot.model
    assert robot.joint_names == anymal.joints
    assert [model.joint(j).name for j in model.dof_jntid[robot.dof_adr]] == list(anymal.joints)
    assert [model.actuator(int(a)).name for a in robot.actuator_ids] == list(anymal.joints)
    assert robot.total_mass_kg == pytest.approx(50.0, abs=1.0)
    assert model.opt.timestep == 0.005 and robot.config.decimation == 4
    assert robot.config.control_dt_s == pytest.approx(0.02)
    for leg in ("LF", "RF", "LH", "RH"):
        np.testing.assert_array_equal(model.joint(f"{leg}_HAA").axis, [1, 0, 0])
        np.testing.assert_array_equal(model.joint(f"{leg}_HFE").axis, [0, 1, 0])
        np.testing.assert_array_equal(model.joint(f"{leg}_KFE").axis, [0, 1, 0])
        assert model.geom(f"{leg}_FOOT").type == mujoco.mjtGeom.mjGEOM_SPHERE
        assert model.geom(f"{leg}_THIGH").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 80.0)
    np.testing.assert_allclose(model.actuator_forcerange, np.tile([-80.0, 80.0], (12, 1)))
    assert model.site("imu").id >= 0


def test_stands_for_10_seconds_under_default_pose():
    env = make_env(num_envs=2)
    targets = default_targets(env)
    for _ in range(500):  # 10 s at 50 Hz
        env.step(targets)
        assert not env.bad_contact.any() and not env.sim_warning.any()
    state = env.state(noisy=False)
    np.testing.assert_allclose(env.base_height, STANDING_HEIGHT_M, atol=0.02)
    tilt_rad = torch.acos(-state.projected_gravity_b[:, 2].clamp(-1, 1))
    assert (tilt_rad < math.radians(2)).all()
    assert state.contacts[:, 4:].eq(1).all() and state.contacts[:, :4].eq(0).all()
    assert state.base_lin_vel_b.abs().max() < 0.01 and state.joint_vel.abs().max() < 0.05
    # Knees carry the weight: 50 kg x 9.81 / 4 feet ~ 123 N at ~0.1 m lever -> 10-15 Nm.
    assert state.joint_torque[:, [2, 5, 8, 11]].abs().min() > 5.0


def test_state_has_the_profile_feature_dims(anymal):
    env = make_env(num_envs=3)
    env.step(default_targets(env))
    state = env.state()
    features = join_features(anymal, state)
    assert features["observation.state"].shape == (3, 45)
    assert features["observation.privileged"].shape == (3, 8)
    for name in ("base_lin_vel_b", "base_ang_vel_b", "projected_gravity_b", "joint_pos", "joint_vel",
                 "joint_torque", "contacts"):
        assert getattr(state, name).dtype == torch.float32
    assert env.base_pos_w.shape == (3, 3) and env.base_quat_w.shape == (3, 4) and env.base_height.shape == (3,)
    assert env.foot_pos_w.shape == (3, 4, 3) and env.foot_vel_w.shape == (3, 4, 3)
    assert env.contacts_per_substep.shape == (3, 4, 8) and env.bad_contact.dtype == torch.bool
    # The robot's own failure contact is the base alone; a thigh contact is the task's to judge (the paper's: a
    # penalty, VelocityTaskConfig.termination_contact_bodies).
    assert env.robot.bad_contact_adr.tolist() == [env.robot.base_contact_adr]


def test_projected_gravity_and_body_velocity_follow_the_base_rotation():
    env = make_env(num_envs=3)
    np.testing.assert_allclose(env.state(noisy=False).projected_gravity_b, [[0, 0, -1]] * 3, atol=1e-6)
    theta = 0.3
    c, s = math.cos(theta / 2), math.sin(theta / 2)
    quat_w = torch.tensor([[s, 0, 0, c], [0, s, 0, c], [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]])
    env.set_root_state(quat_w=quat_w, lin_vel_w=torch.tensor([[0.0, 0, 0], [0, 0, 0], [1.0, 0, 0]]))
    state = env.state(noisy=False)
    # Roll by theta about x: R^T (0, 0, -1) = (0, -sin theta, -cos theta).
    # Pitch by theta about y: R^T (0, 0, -1) = (sin theta, 0, -cos theta).
    # Yaw by 90 deg: gravity stays (0, 0, -1); a world +x velocity is body -y.
    expected = [[0, -math.sin(theta), -math.cos(theta)], [math.sin(theta), 0, -math.cos(theta)], [0, 0, -1]]
    np.testing.assert_allclose(state.projected_gravity_b, expected, atol=1e-6)
    np.testing.assert_allclose(state.base_lin_vel_b[2], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(env.base_quat_w, quat_w, atol=1e-6)  # (x, y, z, w), as written
    np.testing.assert_allclose(quat_yaw(env.base_quat_w), [0, 0, math.pi / 2], atol=1e-6)


def test_reset_by_index_touches_only_those_envs():
    env = make_env(num_envs=4)
    gen = torch.Generator().manual_seed(1)
    for _ in range(10):
        env.step(random_targets(env, gen))
    before = env.state(noisy=False)
    pos_before = env.base_pos_w.clone()
    env.reset(torch.tensor([1, 3]))
    after = env.state(noisy=False)
    for name in ("joint_pos", "joint_vel", "base_lin_vel_b", "joint_torque", "contacts"):
        torch.testing.assert_close(getattr(after, name)[[0, 2]], getattr(before, name)[[0, 2]], rtol=0, atol=0)
    torch.testing.assert_close(env.base_pos_w[[0, 2]], pos_before[[0, 2]], rtol=0, atol=0)
    np.testing.assert_allclose(env.base_height[[1, 3]], QuadrupedModel().base_height_m)
    offsets = after.joint_pos[[1, 3]] - torch.tensor(QuadrupedModel().default_joint_pos, dtype=torch.float32)
    assert offsets.abs().max() <= env.config.reset_joint_noise_rad + 1e-6 and offsets.abs().max() > 0
    assert after.joint_vel[[1, 3]].eq(0).all() and env.step_count.tolist() == [10, 0, 10, 0]


def test_batched_stepping_equals_stepping_one_env_alone():
    batched, alone = make_env(num_envs=3, reset_joint_noise_rad=0.0), make_env(num_envs=1, reset_joint_noise_rad=0.0)
    gen = torch.Generator().manual_seed(2)
    for _ in range(25):
        targets = random_targets(batched, gen)
        batched.step(targets)
        alone.step(targets[:1])
    a, b = batched.state(noisy=False), alone.state(noisy=False)
    for name in ("base_lin_vel_b", "base_ang_vel_b", "projected_gravity_b", "joint_pos", "joint_vel",
                 "joint_torque", "contacts"):
        torch.testing.assert_close(getattr(a, name)[:1], getattr(b, name), rtol=0, atol=0)
    assert not torch.equal(a.joint_pos[0], a.joint_pos[1])  # the envs did get different actions


# Model fields mj_setConst derives from the body masses (follow the documented mass change).
DERIVED = {"actuator_acc0", "body_invweight0", "body_subtreemass", "dof_M0", "dof_invweight0", "light_poscom0"}


def test_real_differs_from_sim_in_exactly_the_documented_parameters():
    sim_env, real_env = make_env(num_envs=2), make_env(num_envs=2, domain=real_domain())
    sim_m, real_m = sim_env.batch.get_model(1), real_env.batch.get_model(1)
    differ = {name for name in dir(sim_m) if not name.startswith("_")
              and isinstance(getattr(sim_m, name), np.ndarray) and not np.array_equal(getattr(sim_m, name),
                                                                                         getattr(real_m, name))}
    documented = {"geom_friction", "body_mass", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange",
                  "dof_frictionloss", "dof_damping"}
    assert differ - DERIVED == documented
    base, dofs = sim_env.robot.base_body_id, sim_env.robot.dof_adr
    assert real_m.body_mass[base] == pytest.approx(sim_m.body_mass[base] + 5.0)
    np.testing.assert_allclose(real_m.geom_friction[:, 0], 0.6)
    np.testing.assert_allclose(sim_m.geom_friction[:, 0], 1.0)
    np.testing.assert_allclose(real_m.actuator_gainprm[:, 0], 0.9 * 80.0)
    np.testing.assert_allclose(real_m.actuator_biasprm[:, 1:3], [[-0.9 * 80.0, -0.9 * 2.0]] * 12)
    np.testing.assert_allclose(real_m.actuator_forcerange[:, 1], 0.9 * 80.0)
    np.testing.assert_allclose(real_m.dof_frictionloss[dofs], 0.5)
    np.testing.assert_allclose(real_m.dof_damping[dofs] - sim_m.dof_damping[dofs], 0.2)
    assert real_env.domain_params.latency_steps.tolist() == [1, 1]
    assert sim_env.domain_params.latency_steps.tolist() == [0, 0]
    # Sensor noise on velocities and gravity only; sim observes the true state.
    real_env.step(default_targets(real_env))
    noisy, true = real_env.state(), real_env.state(noisy=False)
    for name in ("base_lin_vel_b", "base_ang_vel_b", "projected_gravity_b", "joint_vel"):
        assert not torch.equal(getattr(noisy, name), getattr(true, name))
    for name in ("joint_pos", "joint_torque", "contacts"):
        assert torch.equal(getattr(noisy, name), getattr(true, name))
    sim_env.step(default_targets(sim_env))
    assert torch.equal(sim_env.state().joint_vel, sim_env.state(noisy=False).joint_vel)


def test_latency_delays_the_targets_by_the_configured_steps():
    gen = torch.Generator().manual_seed(3)
    late = make_env(num_envs=2, reset_joint_noise_rad=0.0, domain=DomainConfig(latency_steps=(2, 2)))
    now = make_env(num_envs=2, reset_joint_noise_rad=0.0)
    sent = [random_targets(late, gen) for _ in range(12)]
    default = default_targets(late)
    # The late env's actuators get sent[k - 2] at step k; the prompt env gets the same sequence two steps later.
    for k, targets in enumerate(sent):
        late.step(targets)
        expected = sent[k - 2] if k >= 2 else default
        torch.testing.assert_close(late.joint_pos_targets_applied, expected.float())
        now.step(expected)
    a, b = late.state(noisy=False), now.state(noisy=False)
    torch.testing.assert_close(a.joint_pos, b.joint_pos, rtol=0, atol=0)
    torch.testing.assert_close(a.joint_vel, b.joint_vel, rtol=0, atol=0)


def test_randomized_sim_draws_per_env_parameters_within_ranges():
    domain = sim_domain(randomize=True)
    env = make_env(num_envs=8, domain=domain)
    p = env.domain_params
    assert p.friction.unique().numel() == 8 and p.added_mass_kg.unique().numel() == 8
    assert ((p.friction >= 0.4) & (p.friction <= 1.25)).all()
    assert set(p.latency_steps.tolist()) <= {0, 1, 2}
    for i in (0, 5):
        model = env.batch.get_model(i)
        np.testing.assert_allclose(model.geom_friction[:, 0], p.friction[i].item())
        np.testing.assert_allclose(model.actuator_gainprm[:, 0], 80.0 * p.motor_strength[i].item())
    old = p.friction.clone()
    env.reset(torch.tensor([0]))
    assert env.domain_params.friction[0] != old[0] and torch.equal(env.domain_params.friction[1:], old[1:])


def test_dynamics_only_randomization_keeps_the_physics_ranges_and_drops_noise_and_pushes():
    full, dynamics = sim_domain(randomize="full"), sim_domain(randomize="dynamics")
    assert sim_domain(randomize=True) == full and sim_domain(randomize="none") == sim_domain()
    physics = ("friction", "added_mass_kg", "motor_strength", "latency_steps", "joint_friction_nm",
               "added_joint_damping_nms")
    assert all(getattr(dynamics, k) == getattr(full, k) for k in physics)
    # The real gap lies inside every range.
    real = real_domain()
    for k in physics:
        (lo, hi), (r, _) = getattr(dynamics, k), getattr(real, k)
        assert lo <= r <= hi, k
    assert dynamics.noise_std == {} and dynamics.push_interval_s is None
    assert any(full.noise_std.values()) and full.push_interval_s is not None
    with pytest.raises(DomainError, match="dynamics, full"):
        sim_domain(randomize="heavy")


def _renamed_mjcf(tmp_path):
    """The shipped robot under Menagerie-like names, legs in another order, no actuators, no floor."""
    xml = ASSET_PATH.read_text()
    xml = re.sub(r"<actuator>.*?</actuator>|<keyframe>.*?</keyframe>|<geom name=\"floor\"[^>]*/>", "", xml,
                 flags=re.DOTALL)
    legs = {leg: re.search(rf'      <body name="{leg}_HIP".*?\n      </body>\n', xml, re.DOTALL).group(0)
            for leg in ("LF", "RF", "LH", "RH")}
    for leg in legs.values():
        xml = xml.replace(leg, "")
    xml = xml.replace('<site name="imu"', "".join(legs[k] for k in ("RF", "LF", "RH", "LH")) + '<site name="imu"')
    names = {"LF": "FL", "RF": "FR", "LH": "RL", "RH": "RR"}
    parts = {"HAA": "hip_joint", "HFE": "thigh_joint", "KFE": "calf_joint", "HIP": "hip", "THIGH": "thigh",
             "SHANK": "calf", "FOOT": "foot"}
    for leg, new in names.items():
        for part, suffix in parts.items():
            xml = xml.replace(f'"{leg}_{part}"', f'"{new}_{suffix}"')
    xml = xml.replace('name="base"', 'name="trunk"')
    path = tmp_path / "renamed.xml"
    path.write_text(xml)
    joint_map = {f"{leg}_{j}": f"{new}_{parts[j]}" for leg, new in names.items() for j in ("HAA", "HFE", "KFE")}
    geom_map = {f"{leg}_{g}": f"{new}_{parts[g]}" for leg, new in names.items() for g in ("THIGH", "FOOT")}
    return path, joint_map, geom_map


def test_user_mjcf_with_a_name_map_behaves_like_the_shipped_robot(tmp_path):
    path, joint_map, geom_map = _renamed_mjcf(tmp_path)
    robot = QuadrupedModel(mjcf_path=path, joint_names=joint_map, geom_names=geom_map, base_body="trunk",
                           actuators="replace", add_floor=True)
    user = QuadrupedEnv(QuadrupedEnvConfig(num_envs=1, robot=robot, reset_joint_noise_rad=0.0))
    ours = make_env(num_envs=1, reset_joint_noise_rad=0.0)
    assert user.robot.model.joint(int(user.robot.model.dof_jntid[user.robot.dof_adr[0]])).name == "FL_hip_joint"
    assert user.robot.qpos_adr[0] != ours.robot.qpos_adr[0]  # legs in another order in the file
    gen = torch.Generator().manual_seed(4)
    for _ in range(50):
        targets = random_targets(ours, gen, scale=0.1)
        ours.step(targets)
        user.step(targets)
    a, b = user.state(noisy=False), ours.state(noisy=False)
    torch.testing.assert_close(a.joint_pos, b.joint_pos, atol=2e-3, rtol=0)
    torch.testing.assert_close(a.contacts, b.contacts)
    torch.testing.assert_close(user.base_pos_w, ours.base_pos_w, atol=2e-3, rtol=0)


def test_a_missing_mapped_name_is_a_clear_error(tmp_path):
    path, joint_map, geom_map = _renamed_mjcf(tmp_path)
    with pytest.raises(RobotError, match="joint_names"):
        QuadrupedModel(mjcf_path=path, geom_names=geom_map, base_body="trunk", actuators="replace").compile()
    with pytest.raises(RobotError, match="actuators='replace'"):
        QuadrupedModel(mjcf_path=path, joint_names=joint_map, geom_names=geom_map, base_body="trunk").compile()
    with pytest.raises(RobotError, match="no such MJCF"):
        QuadrupedModel(mjcf_path=tmp_path / "absent.xml").compile()


def test_state_fields_are_the_robot_state_container():
    env = make_env(num_envs=1)
    assert isinstance(env.state(), RobotState)


def test_pushes_kick_the_base_at_the_interval():
    pushed = make_env(num_envs=2, reset_joint_noise_rad=0.0,
                      domain=DomainConfig(push_interval_s=0.1, push_vel_mps=1.0))  # every 5 control steps
    calm = make_env(num_envs=2, reset_joint_noise_rad=0.0)
    for k in range(6):
        same = torch.equal(pushed.base_lin_vel_w, calm.base_lin_vel_w)
        assert same == (k <= 5)
        pushed.step(default_targets(pushed))
        calm.step(default_targets(calm))
    # The 6th step starts with 5 steps done: kicked by up to 1 m/s in x and y.
    kick = pushed.base_lin_vel_w[:, :2] - calm.base_lin_vel_w[:, :2]
    assert kick.abs().max() > 0.05 and kick.abs().max() < 1.0
