"""The arm in imagination: the reach task scored on a world model's predictions, with ReachEnv's own rules."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Episode, read_frames
from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv, ImaginationError
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.tasks.reach.commands import sample_target_poses
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.reach.rewards import ReachState, compute_rewards

pytestmark = pytest.mark.usefixtures("one_torch_thread")
M = 6


def arm_episode(n: int, rng: np.random.Generator, first: int) -> Episode:
    q0 = np.asarray(ArmModel().default_joint_pos, dtype=np.float32)
    state = np.zeros((n, 21), dtype=np.float32)
    state[:, :7] = q0 + 0.05 * rng.normal(size=(n, 7))
    state[:, 7:14] = 0.2 * rng.normal(size=(n, 7))
    state[:, 14:17] = (0.5, 0.0, 0.3) + 0.02 * rng.normal(size=(n, 3))
    state[:, 17:21] = (1.0, 0.0, 0.0, 0.0)  # tool down
    data = {"observation.state": state, "observation.command": rng.normal(size=(n, 7)).astype(np.float32),
            "action": (q0 + 0.1 * rng.normal(size=(n, 7))).astype(np.float32), DONE_KEY: np.zeros(n, dtype=bool)}
    return Episode(data=data, meta={"domain": "real", "source": {"file": f"arm{first}.mcap", "sha256": "0" * 64}})


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    root = tmp_path_factory.mktemp("arm")
    catalog = Catalog(root / "catalog")
    rng = np.random.default_rng(0)
    ref = catalog.create("arm", load_profile("franka_reach"), [arm_episode(30, rng, i) for i in range(3)],
                         {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    torch.manual_seed(0)
    config = WorldModelConfig(state_dim=21, action_dim=7, privileged_dim=0, ensemble_size=3, gru_hidden=16,
                              gru_layers=1, head_hidden=(16,))
    model = WorldModel(config)
    model.set_normalization(normalization_stats(read_frames(catalog.path(ref)).columns))
    with torch.no_grad():  # the termination head of a model trained on arm logs, which hold no failure: never fires
        model.aux[-1].weight.zero_()
        model.aux[-1].bias.fill_(-20.0)
    ckpt = root / "wm.pt"
    save_checkpoint(ckpt, {"model_config": config.to_dict(), "model": model.state_dict(), "lineage": {}})
    return ImaginationConfig(world_model=str(ckpt), dataset=str(ref), catalog=str(catalog.root), num_envs=8,
                             history=M, seed=2, penalty_lambda=0.0)


def test_the_arm_imagines_the_reach_task_from_the_registry(arm):
    env = ImaginationEnv(arm)
    assert isinstance(env.task, ReachTaskConfig) and env.cfg.action_scale == 0.5  # the registry's, from the profile
    assert (env.num_obs, env.num_actions, env.max_episode_length) == (35, 7, 600)
    torch.testing.assert_close(env.default_pose, torch.tensor(ArmModel().default_joint_pos, dtype=torch.float32))
    # The first targets are the task's draws from the env's generator, as ReachEnv draws them.
    expected = sample_target_poses(env.task.targets, 8, generator=torch.Generator().manual_seed(2))
    torch.testing.assert_close(env.command, expected)
    obs = env.get_observations()["policy"]
    torch.testing.assert_close(obs, torch.cat([env.state, env.command, env.action], dim=-1))  # obs noise is off
    with pytest.raises(ImaginationError, match="legged robot"):  # the arm has no base to turn
        ImaginationEnv(replace(arm, gravity="integrated"))


def test_reach_rewards_are_the_task_terms_of_the_predicted_state_and_nothing_fails(arm):
    env = ImaginationEnv(arm)
    command, prev_action = env.command.clone(), env.action.clone()
    action = 0.2 * torch.ones(8, 7)
    _, reward, dones, extras = env.step(action)
    state = env.state
    # The predicted quaternion is put back on the unit sphere, in the tool-down hemisphere.
    torch.testing.assert_close(state[:, 17:21].norm(dim=1), torch.ones(8))
    assert (state[:, 17] >= 0).all()
    expected, terms = compute_rewards(env.task, ReachState.split(state), command, action, prev_action)
    torch.testing.assert_close(reward, expected)
    assert extras["log"]["reward/position_error"] == pytest.approx(terms["position_error"].mean().item())
    assert not env.last_terminated.any() and not dones.any()
    assert not any(k.startswith("termination/bad") for k in extras["log"])


def test_reach_targets_are_held_then_redrawn_and_the_arm_sensor_noise_applies(arm):
    from dataclasses import replace

    env = ImaginationEnv(replace(arm, max_episode_length=1000))
    first = env.command.clone()
    hold = env.task.resample_interval_steps
    for _ in range(hold - 1):
        env.step(torch.zeros(8, 7))
    torch.testing.assert_close(env.command, first)
    env.step(torch.zeros(8, 7))
    assert not torch.allclose(env.command, first)
    noisy = ImaginationEnv(replace(arm, obs_noise=1.0))
    diff = noisy.get_observations()["policy"] - torch.cat([noisy.state, noisy.command, noisy.action], dim=-1)
    assert (diff[:, :21].abs() > 0).all() and (diff[:, 21:] == 0).all()  # the state is sensed, target and action not
    assert diff[:, 7:14].std() == pytest.approx(0.02, rel=0.5)  # the real arm's joint-velocity noise, 0.02 rad/s



def test_viz_imagine_draws_the_imagined_arm_and_its_target(arm, tmp_path):
    from cli import viz
    from tests.test_viz import blueprint_views, read_recording, scalars

    out, steps = tmp_path / "arm.rrd", 5
    policy = "rwmu_rl/behaviour/checkpoints/reach-franka/policy_00800.pt"
    assert viz.main(["imagine", "--policy", policy, "--world-model", arm.world_model, "--dataset", arm.dataset,
                     "--catalog", arm.catalog, "--episodes", "2", "--steps", str(steps), "--history", str(M),
                     "--save", str(out)]) == 0
    rec = read_recording(out)
    for e in range(2):
        root = f"/episode_{e}"
        _, command = scalars(rec, f"{root}/command")
        assert command.shape == (steps, 7)
        # The target point stands where the command puts it, in the arm's world frame (its base is the origin).
        target = np.asarray(rec[f"{root}/robot/target"]["Transform3D:translation"])[:, 0]
        np.testing.assert_allclose(target, command[:, :3], atol=1e-6)
        assert "Points3D:positions" in rec[f"{root}/robot/target"]
        # The arm itself: its hand posed by MuJoCo from the imagined joint angles, its base fixed at the origin.
        _, joint_pos = scalars(rec, f"{root}/state/joint_pos.panda_joint")
        robot = ArmModel().compile()
        d = mujoco.MjData(robot.model)
        d.qpos[:] = robot.default_qpos
        d.qpos[robot.qpos_adr] = joint_pos[-1]
        mujoco.mj_kinematics(robot.model, d)
        hand = np.asarray(rec[f"{root}/robot/hand"]["Transform3D:translation"])[-1, 0]
        np.testing.assert_allclose(hand, d.geom_xpos[robot.model.geom("hand").id], atol=1e-5)
    assert ("3D", "/") in blueprint_views(out)


def test_the_gate_imagines_the_arms_own_episode_length(arm):
    from rwmu_rl.imagination.evaluate import evaluate_in_imagination

    policy = "rwmu_rl/behaviour/checkpoints/reach-franka/policy_00800.pt"
    (score,) = evaluate_in_imagination([policy], arm, episodes=4)
    assert score.steps == 600 and score.mean_length_s == pytest.approx(12.0)  # 12 s as on MuJoCo, not 1000 steps
    assert score.failure_rate == 0.0
