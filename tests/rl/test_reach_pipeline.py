"""Reach-Franka through the user's pipeline: PPO behaviour policy -> eval on sim and real -> collect -> ingest."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from cli import data as data_cli
from cli import eval as eval_cli
from cli import train as train_cli
from rwmu_data.ingest import IngestConfig, read_log
from rwmu_data.mcap_io import McapLog
from rwmu_data.profile import load_profile
from rwmu_rl.behaviour.evaluate import ReachScore, evaluate_policy
from rwmu_rl.behaviour.policy import build_actor
from rwmu_rl.behaviour.ppo import (
    BehaviourConfig,
    PolicyError,
    PPOConfig,
    load_policy,
    save_policy,
    train_behaviour,
)
from rwmu_rl.collect.collect import CollectConfig, CollectError, collect
from rwmu_rl.envs.arm_domains import arm_real_domain, make_arm_domain
from rwmu_rl.envs.domains import DomainConfig, DomainError
from rwmu_rl.envs.reach_env import ReachEnv, ReachEnvConfig, reach_world_config
from rwmu_rl.tasks.reach import ReachState, ReachTaskConfig, compute_rewards

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("franka_run")
    train_behaviour(BehaviourConfig(task="reach-franka", num_envs=8, iterations=2, save_interval=1), out)
    return out


@pytest.fixture(scope="module")
def policy(run) -> Path:
    return run / "policy_00002.pt"


@pytest.fixture(scope="module")
def anymal_policy(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("anymal") / "policy.pt"
    ppo = PPOConfig()
    save_policy(path, build_actor(48, 12, ppo), {"task": "anymal-velocity", "obs_dim": 48, "num_actions": 12,
                                            "action_scale": 0.5, "default_pose": [0.0] * 12, "ppo": vars(ppo)})
    return path


@pytest.fixture(scope="module")
def sim_run(policy, tmp_path_factory):
    cfg = CollectConfig(task="reach-franka", tier="random", domain="sim", transitions=2 * 120, policies=[str(policy)],
                        num_envs=2, deterministic=True, trace=True)
    return collect(cfg, tmp_path_factory.mktemp("sim_logs"))


def test_ppo_writes_loadable_checkpoints_and_resumes(run, policy):
    assert sorted(p.name for p in run.glob("policy_*.pt")) == ["policy_00000.pt", "policy_00001.pt", "policy_00002.pt"]
    p = load_policy(policy)
    assert p.meta["task"] == "reach-franka" and p.meta["profile"] == "franka_reach" and p.meta["iteration"] == 2
    assert (p.meta["obs_dim"], p.meta["num_actions"], p.meta["action_scale"]) == (35, 7, 0.5)
    assert p.meta["default_pose"] == pytest.approx([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    assert p.meta["ppo"]["hidden_dims"] == [64, 64] and p(torch.zeros(3, 35)).shape == (3, 7)
    assert p.meta["behaviour"]["weight_curriculum"] == [["action_rate", -5e-3, 188], ["joint_vel", -1e-3, 188]]
    curve = [json.loads(x) for x in (run / "curve.jsonl").read_text().splitlines()]
    assert [c["iteration"] for c in curve] == [1, 2] and curve[1]["env_steps"] == 2 * 24 * 8
    train_behaviour(BehaviourConfig(task="reach-franka", num_envs=8, iterations=3, save_interval=1), run, resume=True)
    assert len((run / "curve.jsonl").read_text().splitlines()) == 3 and (run / "policy_00003.pt").is_file()


def test_weight_curriculum_steps_and_checks_its_terms(tmp_path, caplog):
    caplog.set_level("INFO", logger="rwmu_rl.behaviour.ppo")
    config = BehaviourConfig(task="reach-franka", num_envs=2, iterations=1, weight_curriculum=(("joint_vel", -1e-3, 0),))
    train_behaviour(config, tmp_path / "a")
    assert "iteration 0: reward weight joint_vel -> -0.001" in caplog.text
    with pytest.raises(PolicyError, match="`weight_curriculum` names 'joint_speed'; the task's terms are"):
        train_behaviour(BehaviourConfig(task="reach-franka", num_envs=2, iterations=1,
                                        weight_curriculum=(("joint_speed", -1e-3, 0),)), tmp_path / "b")


def test_eval_on_sim_and_real_is_finite_and_differs(policy):
    sim = evaluate_policy(policy, "sim", episodes=4, steps=60)
    real = evaluate_policy(policy, "real", episodes=4, steps=60)
    assert isinstance(sim, ReachScore) and (sim.domain, real.domain) == ("sim", "real")
    for s in (sim, real):
        values = (s.normalized_return_mean, s.normalized_return_std, s.final_position_error_m,
                  s.final_orientation_error_rad, s.mean_position_error_m)
        assert all(math.isfinite(v) for v in values) and s.normalized_return_mean < 1.0
        assert 0.0 < s.final_position_error_m < 1.0 and s.mean_length_s == pytest.approx(60 * 0.02)
    # Same seeds, same targets: only the dynamics gap and sensor noise separate them.
    assert sim.normalized_return_mean != real.normalized_return_mean
    assert sim.final_position_error_m != real.final_position_error_m


def test_normalized_return_of_perfect_tracking_is_one():
    # best = w_tracking * dt * steps = 0.1 * 0.02 * 600 = 1.2: on target, at rest, zero actions, each step earns
    # 0.1 * exp(0) * 0.02 = 0.002, and 600 of them are 1.2.
    task = ReachTaskConfig()
    pose = torch.tensor([[0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]])
    state = ReachState(joint_pos=torch.zeros(1, 7), joint_vel=torch.zeros(1, 7), ee_pos_w=pose[:, :3],
                       ee_quat_w=pose[:, 3:])
    reward, _ = compute_rewards(task, state, pose, torch.zeros(1, 7), torch.zeros(1, 7))
    assert float(reward) * task.episode_length_steps == pytest.approx(0.1 * 0.02 * 600)


def test_real_domain_has_its_gap_and_sim_is_nominal():
    sim = ReachEnv(reach_world_config("sim", num_envs=2, reset_joint_noise_rad=0.0))
    real = ReachEnv(reach_world_config("real", num_envs=2, reset_joint_noise_rad=0.0))
    offset = torch.full((2, 7), 0.2)
    for env in (sim, real):
        env.step(offset)
    # One step of latency: the real arm's actuators still track the ready pose after the first step.
    assert np.allclose(real._ctrl[:, real._acts], real.default_pose.double().numpy())
    assert np.allclose(sim._ctrl[:, sim._acts], sim.joint_targets(offset).double().numpy())
    for _ in range(100):  # 2 s holding the same targets
        for env in (sim, real):
            env.step(offset)
    target = sim.joint_targets(offset)
    sag_sim = (sim.state().joint_pos - target).abs().max()
    sag_real = (real.state().joint_pos - target).abs().max()
    assert sag_sim < 1e-4 and 1e-3 < sag_real < 0.02  # the undeclared 1.5 kg payload and joint friction
    assert torch.equal(sim.observed_state().join(), sim.state().join())
    noisy = real.observed_state()
    assert not torch.equal(noisy.join(), real.state().join())
    assert torch.allclose(noisy.ee_quat_w.norm(dim=-1), torch.ones(2)) and torch.all(noisy.ee_quat_w[:, 0] >= 0)
    assert float(real.domain_params.added_mass_kg[0]) == 1.5 and int(real.domain_params.latency_steps[1]) == 1


def test_ingested_states_are_the_simulators_states_at_50_hz(sim_run):
    profile = load_profile("franka_reach")
    for i, path in enumerate(sim_run.files):
        episodes, report = read_log(path, profile, IngestConfig(min_frames=40))
        assert report.dropped_frames == {} and len(episodes) == 1 and len(episodes[0]) == 120
        trace = {t["t_ns"]: t["state"] for t in sim_run.trace[i]}
        for ep in episodes:
            # Frames sit 2 ms (anchor lead) before the action, published 3 ms after its tick: t_frame = t_tick + 1 ms.
            t = ep.meta["t0_ns"] - 1_000_000 + 20_000_000 * np.arange(len(ep))
            expected = np.stack([trace[int(x)] for x in t]).astype(np.float32)
            np.testing.assert_array_equal(ep.data["observation.state"], expected)


def test_rewards_from_the_ingested_episode_equal_the_simulators(sim_run):
    task = ReachTaskConfig()
    episodes, _ = read_log(sim_run.files[0], load_profile("franka_reach"), IngestConfig(min_frames=40))
    ep, trace = episodes[0], {t["t_ns"]: t for t in sim_run.trace[0]}
    feats = {k: torch.from_numpy(v) for k, v in ep.data.items()}
    state = ReachState.split(feats["observation.state"])
    default = torch.tensor([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    raw = (feats["action"] - default) / 0.5  # the policy's action; the log holds the joint targets
    prev = torch.cat([torch.zeros(1, 7), raw[:-1]])
    nxt = ReachState(**{k: v[1:] for k, v in vars(state).items()})
    ours, _ = compute_rewards(task, nxt, feats["observation.command"][:-1], raw[:-1], prev[:-1])
    sim = [trace[ep.meta["t0_ns"] - 1_000_000 + 20_000_000 * k]["reward"] for k in range(len(ep) - 1)]
    np.testing.assert_allclose(ours.numpy(), sim, rtol=1e-4, atol=1e-7)


def test_offline_transitions_of_the_arm_are_the_simulators_rewards_and_observations(sim_run):
    from rwmu_data.dataset import Frames
    from rwmu_rl.offline import dataset_transitions

    episodes, _ = read_log(sim_run.files[0], load_profile("franka_reach"), IngestConfig(min_frames=40))
    ep, trace = episodes[0], {t["t_ns"]: t for t in sim_run.trace[0]}
    n = len(ep)
    frames = Frames(columns=dict(ep.data) | {"episode_index": np.zeros(n, dtype=np.int64)}, episodes=[{}])
    tr = dataset_transitions(frames, load_profile("franka_reach"), ReachTaskConfig(), action_scale=0.5)
    sim = [trace[ep.meta["t0_ns"] - 1_000_000 + 20_000_000 * k]["reward"] for k in range(n - 1)]
    np.testing.assert_allclose(tr["reward"].numpy(), sim, rtol=1e-4, atol=1e-7)
    state, command = ep.data["observation.state"], ep.data["observation.command"]
    raw = (ep.data["action"] - np.asarray(ReachTaskConfig().default_joint_pos, dtype=np.float32)) / 0.5
    # obs = (state, target, last action) as ReachEnv observes; the first one's last action is zero (a reset)
    np.testing.assert_allclose(tr["obs"][0].numpy(), np.concatenate([state[0], command[0], np.zeros(7)]), atol=1e-6)
    np.testing.assert_allclose(tr["next_obs"][3].numpy(), np.concatenate([state[4], command[4], raw[3]]), atol=1e-6)
    np.testing.assert_allclose(tr["action"].numpy(), raw[:-1], atol=1e-6)
    assert not tr["terminated"].any() and tr["truncated"].sum() == 1 and bool(tr["truncated"][-1])


def test_real_logs_have_robot_habits_and_ingest(policy, tmp_path):
    rep = collect(CollectConfig(task="reach-franka", tier="expert", domain="real", transitions=2 * 60,
                                policies=[str(policy)], num_envs=2), tmp_path)
    counts: dict[str, int] = {}
    for ch, _ in McapLog(rep.files[0]).messages():
        counts[ch.topic] = counts.get(ch.topic, 0) + 1
    # 60 control steps of 20 ms = 1.2 s: joint states at 500 Hz (600 + the reset sample, 1% dropped), the
    # end-effector pose at 100 Hz (120 + 1), target and action once per step, start and end markers.
    assert 580 <= counts["/joint_states"] <= 601 and 112 <= counts["/ee_pose"] <= 121
    assert counts["/policy/action"] == 60 and counts["/target_pose"] == 60 and counts["/episode"] == 2
    log_times = [m.log_time for _, m in McapLog(rep.files[0]).messages()]
    assert log_times == sorted(log_times)  # the recorder's clock is monotonic; header stamps jitter
    episodes, report = read_log(rep.files[0], load_profile("franka_reach"), IngestConfig(min_frames=40))
    assert len(episodes) == 1 and len(episodes[0]) >= 55
    assert report.timeline["joint_states"] == "header" and report.timeline["action"] == "log"


def test_cli_train_eval_collect_ingest(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    run = tmp_path / "run"
    assert train_cli.main(["behaviour", "--task", "reach-franka", "--out", str(run), "--num-envs", "4",
                           "--iterations", "1", "--save-interval", "1"]) == 0
    ckpt = run / "policy_00001.pt"
    assert eval_cli.main(["policy", "--policy", str(ckpt), "--episodes", "2", "--domain", "real"]) == 0
    out = capsys.readouterr().out
    assert "real: normalized return" in out and "final position error" in out
    assert json.loads((run / "policy_00001.real.score.json").read_text())["task"] == "reach-franka"
    code = data_cli.main(["collect", "--task", "reach-franka", "--tier", "expert", "--domain", "sim",
                          "--transitions", "100", "--out", str(tmp_path / "logs"), "--policy", str(ckpt),
                          "--num-envs", "2", "--ingest", "tiny-franka"])
    out = capsys.readouterr().out
    assert code == 0 and "recorded 100 transitions" in out and "created tiny-franka@v1" in out
    from cli import export as export_cli

    assert export_cli.main(["--policy", str(ckpt), "--format", "torchscript", "--out", str(tmp_path / "p.ts")]) == 0
    layout = json.loads((tmp_path / "p.ts.json").read_text())
    assert layout["obs_dim"] == 35 and layout["observation"]["command"] == [21, 28] and layout["num_actions"] == 7
    obs = torch.randn(3, 35)
    assert torch.allclose(torch.jit.load(str(tmp_path / "p.ts"))(obs), load_policy(ckpt)(obs), atol=1e-6)


def test_tiers_of_an_arm_run_never_replace_the_quadrupeds(run, tmp_path, capsys, monkeypatch):
    import shutil

    from rwmu_rl.behaviour.tiers import shipped_dir

    shipped = tmp_path / "shipped"  # a copy: the real default --out must never be written by a test
    shipped.mkdir()
    for name in ("tiers.json", "policy_00000.pt"):
        shutil.copy2(shipped_dir() / name, shipped / name)
    assert train_cli.main(["tiers", "--run", str(run), "--out", str(shipped), "--episodes", "2", "--eval-steps", "5"]) == 2
    assert "holds the tiers of task 'anymal-velocity', this run is 'reach-franka'" in capsys.readouterr().err
    ours = tmp_path / "ours"
    assert train_cli.main(["tiers", "--run", str(run), "--out", str(ours), "--episodes", "2", "--eval-steps", "5"]) == 0
    index = json.loads((ours / "tiers.json").read_text())
    assert index["task"] == "reach-franka" and index["tiers"]["random"] == ["policy_00000.pt"]
    # By default the tiers go under runs/tiers/RUN_NAME, never into the package; collect takes them from there.
    monkeypatch.chdir(tmp_path)
    assert train_cli.main(["tiers", "--run", str(run), "--episodes", "2", "--eval-steps", "5"]) == 0
    folder = tmp_path / "runs" / "tiers" / run.name
    assert f"--tiers-from runs/tiers/{run.name}" in capsys.readouterr().out
    assert json.loads((folder / "tiers.json").read_text()) == {**index, "command": index["command"].replace(
        f"--out {ours}", f"--out runs/tiers/{run.name}")}
    assert data_cli.main(["collect", "--task", "reach-franka", "--tier", "random", "--domain", "sim",
                          "--transitions", "10", "--min-frames", "5", "--num-envs", "1", "--tiers-from",
                          str(folder), "--out", str(tmp_path / "logs")]) == 0
    assert "recorded 10 transitions" in capsys.readouterr().out


def test_bad_configs_give_clear_errors(policy, anymal_policy, tmp_path, capsys):
    # The policy's task picks the robot; asking for another one is refused, by the library and the CLI.
    with pytest.raises(PolicyError, match="trained for task 'reach-franka', not 'anymal-velocity'"):
        evaluate_policy(policy, "sim", episodes=1, steps=1, task="anymal-velocity")
    assert eval_cli.main(["policy", "--task", "anymal-velocity", "--policy", str(policy), "--episodes", "1"]) == 2
    assert "pass --task reach-franka or leave --task out" in capsys.readouterr().err
    with pytest.raises(CollectError, match="trained for task 'anymal-velocity', not 'reach-franka'"):
        collect(CollectConfig(task="reach-franka", tier="random", domain="sim", transitions=2,
                              policies=[str(anymal_policy)], num_envs=1), tmp_path)
    # Without --policy the task's shipped tiers drive the arm.
    assert data_cli.main(["collect", "--task", "reach-franka", "--tier", "expert", "--domain", "sim",
                          "--transitions", "10", "--min-frames", "5", "--num-envs", "1",
                          "--out", str(tmp_path / "logs")]) == 0
    assert "recorded 10 transitions" in capsys.readouterr().out
    with pytest.raises(CollectError, match="`task` must be one of"):
        CollectConfig(task="reach-panda", tier="random", domain="sim", transitions=1, policies=[str(policy)])
    with pytest.raises(PolicyError, match="`task` must be one of"):
        BehaviourConfig(task="reach-panda")
    with pytest.raises(PolicyError, match="`num_envs` must be an integer >= 1, got 0"):
        BehaviourConfig(task="reach-franka", num_envs=0)
    with pytest.raises(DomainError, match="`added_mass_kg` must be"):
        DomainConfig(added_mass_kg=(2.0, 1.0))
    with pytest.raises(DomainError, match="`latency_steps` must be integers"):
        DomainConfig(latency_steps=(0.5, 1))
    with pytest.raises(DomainError, match=r"names \['base_lin_vel_b'\], not fields of the arm's state"):
        ReachEnv(ReachEnvConfig(num_envs=1, domain=DomainConfig(noise_std={"base_lin_vel_b": 0.1, "joint_pos": 0.1})))
    with pytest.raises(DomainError, match="`real` domain is fixed"):
        make_arm_domain("real", randomize=True)
    with pytest.raises(DomainError, match="domain must be one of"):
        make_arm_domain("lab")
    assert arm_real_domain().name == "real"
