"""The humanoid walking controller (rwmu_rl.behaviour.walker): its leg IK against MuJoCo's own kinematics, its
clock and action convention, its checkpoint, and a short walk on sim."""

import math

import mujoco
import numpy as np
import pytest
import torch

from rwmu_rl.behaviour.walker import CLOCK_JOINTS, REFERENCE_JOINTS, WalkerConfig, build_walker, save_walker
from rwmu_rl.behaviour.walker_kinematics import LegKinematics, leg_chain_from_model
from rwmu_rl.errors import PolicyError
from rwmu_rl.robots.humanoid import HumanoidModel
from rwmu_rl.tasks.registry import TASKS


@pytest.fixture(scope="module")
def robot():
    return HumanoidModel().compile()


@pytest.fixture(scope="module")
def walker():
    return build_walker()


def _mujoco_feet(robot, legs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ankle-roll frames (pelvis frame) MuJoCo computes for leg angles (12,)."""
    model, data = robot.model, mujoco.MjData(robot.model)
    qpos = robot.default_qpos.copy()
    qpos[robot.qpos_adr[:12]] = legs
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    pelvis_pos, pelvis_rot = data.xpos[robot.base_body_id], data.xmat[robot.base_body_id].reshape(3, 3)
    pos = np.stack([pelvis_rot.T @ (data.xpos[b] - pelvis_pos) for b in robot.foot_body_ids])
    rot = np.stack([pelvis_rot.T @ data.xmat[b].reshape(3, 3) for b in robot.foot_body_ids])
    return pos, rot


def _kinematics(robot) -> LegKinematics:
    offsets, axes = leg_chain_from_model(robot.model)
    ranges = torch.tensor(robot.model.actuator_ctrlrange[robot.actuator_ids[:12]], dtype=torch.float32)
    return LegKinematics(offsets, axes, ranges[:, 0].reshape(2, 6), ranges[:, 1].reshape(2, 6))


def test_forward_kinematics_matches_mujoco(robot):
    kin = _kinematics(robot)
    legs = np.array(robot.config.default_joint_pos[:12]) + np.random.default_rng(0).uniform(-0.2, 0.2, 12)
    pos, rot = kin.forward_kinematics(torch.tensor(legs, dtype=torch.float32).reshape(1, 2, 6))
    want_pos, want_rot = _mujoco_feet(robot, legs)
    np.testing.assert_allclose(pos[0].numpy(), want_pos, atol=1e-5)
    np.testing.assert_allclose(rot[0].numpy(), want_rot, atol=1e-5)


def test_ik_reproduces_a_reachable_foot_pose(robot):
    """Targets are MuJoCo's feet at random leg angles; the IK from the standing pose must put the feet back there."""
    kin = _kinematics(robot)
    rng = np.random.default_rng(1)
    home = np.array(robot.config.default_joint_pos[:12])
    # Leg angles a walking step uses: hip pitch/roll/yaw and ankles within ~0.25 rad, knee bent further or less.
    targets = [home + rng.uniform(-0.25, 0.25, 12) for _ in range(4)]
    want = [_mujoco_feet(robot, t) for t in targets]
    pos_t = torch.tensor(np.stack([w[0] for w in want]), dtype=torch.float32)
    rot_t = torch.tensor(np.stack([w[1] for w in want]), dtype=torch.float32)
    q0 = torch.tensor(home, dtype=torch.float32).reshape(1, 2, 6).expand(4, 2, 6)
    q = kin.inverse(pos_t, rot_t, q0, iterations=10)
    for b in range(4):
        got_pos, got_rot = _mujoco_feet(robot, q[b].reshape(12).double().numpy())
        np.testing.assert_allclose(got_pos, want[b][0], atol=5e-4)  # 0.5 mm
        np.testing.assert_allclose(got_rot, want[b][1], atol=2e-3)


def _obs(num_envs: int, command=(0.5, 0.0, 0.0)) -> torch.Tensor:
    obs = torch.zeros(num_envs, TASKS["g1-velocity"].obs_dim)
    obs[:, 8] = -1.0  # gravity straight down in the body frame: level
    obs[:, 9:12] = torch.tensor(command)
    return obs


def test_policy_shape_range_and_upper_body(walker, robot):
    obs = _obs(5)
    action = walker(obs)
    assert action.shape == (5, 29) and torch.isfinite(action).all()
    targets = walker.default_pose + walker.action_scale * action
    lo, hi = (torch.tensor(robot.model.actuator_ctrlrange[robot.actuator_ids][:, i], dtype=torch.float32)
              for i in (0, 1))
    assert ((targets >= lo - 1e-5) & (targets <= hi + 1e-5)).all()
    # Waist and arms hold the default pose, except the joints carrying the clock and the reference.
    carriers = [robot.joint_names.index(j) for j in CLOCK_JOINTS + REFERENCE_JOINTS]
    rest = [i for i in range(12, 29) if i not in carriers]
    assert torch.equal(action[:, rest], torch.zeros(5, len(rest)))
    # Standing from a reset (last action 0) at zero command: the legs stay near the standing pose.
    still = walker(_obs(1, command=(0.0, 0.0, 0.0)))
    assert still[:, :12].abs().max() * walker.action_scale < 0.3


def test_clock_lives_in_the_observation(walker):
    """A reset (last action zeroed) starts at phase 0; feeding the action back advances it one step, for any
    subset of envs in any order."""
    n = walker.config.cycle_steps
    obs = _obs(3)
    assert torch.equal(walker.phase(obs), torch.zeros(3, dtype=torch.long))
    last = slice(12 + 2 * 29, 12 + 3 * 29)
    for step in range(1, n + 2):
        obs[:, last] = walker(obs)
        assert torch.equal(walker.phase(obs), torch.full((3,), step % n))
    # Env order and subsets do not matter: the state is each row's own.
    assert torch.equal(walker.phase(obs[[2, 0]]), walker.phase(obs)[[2, 0]])
    # Noise below half a lattice step does not move the clock.
    noisy = obs.clone()
    noisy[:, last] += 0.5 * math.sin(math.pi / n) * walker.config.clock_amplitude * torch.tensor([1.0, -1.0, 0.5])[:, None]
    assert torch.equal(walker.phase(noisy), walker.phase(obs))


def test_reference_ramps_toward_the_command(walker):
    obs = _obs(1, command=(1.0, -1.0, 1.0))
    last = slice(12 + 2 * 29, 12 + 3 * 29)
    ids = list(walker.reference_ids)
    obs[:, last] = walker(obs)
    # One 0.02 s step at 0.5 m/s^2 and 2 rad/s^2 from 0, toward the command clipped to max_speed.
    torch.testing.assert_close(obs[0, last][ids], torch.tensor([0.01, -0.01, 0.04]))


def test_checkpoint_round_trip(tmp_path, walker):
    from rwmu_rl.policy_io import load_policy, read_policy_file
    from rwmu_rl.tasks.registry import resolve_task

    path = tmp_path / "walker.pt"
    save_walker(path, walker)
    _, meta = read_policy_file(path)
    loaded = load_policy(path)
    assert meta["algorithm"] == "walker" and resolve_task(loaded.meta, None, path) == "g1-velocity"
    obs = _obs(4)
    assert torch.equal(loaded(obs), walker(obs))
    # rwmu-data collect calls policy.actor(td, stochastic_output=...)
    from tensordict import TensorDict

    td = TensorDict({"policy": obs}, batch_size=[4])
    assert torch.equal(loaded.actor(td, stochastic_output=True), walker(obs))


def test_config_is_checked():
    with pytest.raises(PolicyError, match="cycle_steps"):
        WalkerConfig(cycle_steps=7)
    with pytest.raises(PolicyError, match="gait"):
        WalkerConfig(gait="run")


def test_walks_forward_on_sim_without_falling(walker):
    """Four robots, 3 s at 0.5 m/s forward: the pelvis moves forward and nobody falls."""
    from rwmu_rl.envs.velocity_env import VelocityEnv, g1_world_config
    from rwmu_rl.tasks.velocity.config import CommandConfig

    world = g1_world_config("sim", num_envs=4, seed=0)
    world.env.nthread = 1
    world.task.commands = CommandConfig(lin_vel_x_range=(0.5, 0.5), lin_vel_y_range=(0.0, 0.0),
                                        ang_vel_z_range=(0.0, 0.0), standing_share=0.0)
    env = VelocityEnv(world)
    start = env.robot.base_pos_w.clone()
    obs = env.get_observations()["policy"]
    fell = torch.zeros(4, dtype=torch.bool)
    for _ in range(150):
        obs, _, dones, _ = env.step(walker(obs))
        obs = obs["policy"]
        fell |= dones
    travelled = env.robot.base_pos_w - start
    assert not fell.any()
    # The reference ramps to 0.5 m/s in 1 s; 3 s reach well over a metre at full tracking, 0.6 m is the bar.
    assert (travelled[:, 0] > 0.6).all() and (travelled[:, 1].abs() < 0.3).all(), travelled


def test_walker_tiers_cli(tmp_path, capsys):
    """`rwmu-train walker-tiers` at a tiny budget writes the three checkpoints and an index tier_policies reads."""
    import json

    from cli import train as train_cli
    from rwmu_rl.behaviour.tiers import tier_policies
    from rwmu_rl.policy_io import load_policy

    out = tmp_path / "g1-velocity"
    assert train_cli.main(["walker-tiers", "--out", str(out), "--episodes", "2", "--eval-steps", "5"]) == 0
    index = json.loads((out / "tiers.json").read_text())
    assert index["task"] == "g1-velocity" and set(index["tiers"]) == {"random", "medium", "expert", "mixed"}
    assert set(index["real_score"]) == set(index["sim_score"]) == set(index["tiers"]["mixed"])
    medium = load_policy(tier_policies("medium", out)[0])
    assert medium.meta["tier"] == "medium" and medium.config.command_scale == 0.5
    assert "wrote" in capsys.readouterr().out
