"""The imagination environment (MOPO-PPO's VecEnv on a world model), PPO in it, and ``rwmu-train policy``."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from cli import train as train_cli
from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Episode, read_frames
from rwmu_data.errors import ConfigError
from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model, save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.evaluate import spearman
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.imagination import (
    ImaginationConfig,
    ImaginationEnv,
    ImaginationError,
    imagination_ppo,
    train_in_imagination,
)
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.rewards import compute_rewards

M = 6  # history frames in these tests (the paper's 32 needs longer episodes than a test wants)
EPISODE_FRAMES = 40
FAILED_EPISODE = 2  # its last frame has next.done: no history may hold it


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def healthy_episode(profile, n: int, rng: np.random.Generator, *, first_row: int, failed: bool) -> Episode:
    """A plausible standing-and-shuffling ANYmal log: upright gravity, no thigh contact, targets near q_0."""
    q0 = np.asarray(VelocityTaskConfig.anymal_d().default_joint_pos, dtype=np.float32)
    state = np.zeros((n, 45), dtype=np.float32)
    state[:, 0:6] = 0.2 * rng.normal(size=(n, 6))
    state[:, 6:9] = (0.0, 0.0, -1.0)
    state[:, 9:21] = q0 + 0.05 * rng.normal(size=(n, 12))
    state[:, 21:33] = 0.5 * rng.normal(size=(n, 12))
    state[:, 33:45] = 10.0 * rng.normal(size=(n, 12))
    state[:, 0] = np.arange(first_row, first_row + n) * 1e-3  # every frame identifiable, still small
    privileged = np.zeros((n, 8), dtype=np.float32)
    privileged[:, 4:] = rng.random((n, 4)) < 0.7  # feet in contact most of the time
    done = np.zeros(n, dtype=bool)
    done[-1] = failed
    data = {"observation.state": state, "observation.privileged": privileged,
            "observation.command": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
            "action": (q0 + 0.1 * rng.normal(size=(n, 12))).astype(np.float32), DONE_KEY: done}
    return Episode(data=data, meta={"domain": "sim", "source": {"file": f"ep{first_row}.mcap", "sha256": "0" * 64}})


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 4-episode anymal_d catalog dataset and an untrained, normalized RWM-U (B = 3) checkpoint of it."""
    root = tmp_path_factory.mktemp("imagination")
    catalog = Catalog(root / "catalog")
    profile = load_profile("anymal_d")
    rng = np.random.default_rng(0)
    eps = [healthy_episode(profile, EPISODE_FRAMES, rng, first_row=i * EPISODE_FRAMES, failed=i == FAILED_EPISODE)
           for i in range(4)]
    ref = catalog.create("tiny", profile, eps, {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    frames = read_frames(catalog.path(ref))
    torch.manual_seed(0)
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=32,
                              gru_layers=2, head_hidden=(32,))
    model = WorldModel(config)
    model.set_normalization(normalization_stats(frames.columns))
    ckpt = root / "wm.pt"
    save_checkpoint(ckpt, {"model_config": config.to_dict(), "model": model.state_dict(),
                           "lineage": {"dataset": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]}})
    return {"catalog": catalog, "ref": str(ref), "ckpt": ckpt, "frames": frames}


def make_config(world, **overrides) -> ImaginationConfig:
    values = {"world_model": str(world["ckpt"]), "dataset": world["ref"], "catalog": str(world["catalog"].root),
              "num_envs": 16, "history": M, "seed": 3}
    return ImaginationConfig(**{**values, **overrides})


def make_env(world, *, model: WorldModel | None = None, **overrides) -> ImaginationEnv:
    return ImaginationEnv(make_config(world, **overrides), model=model)


def quiet_model(world, *, termination_logit: float) -> WorldModel:
    """The checkpoint's model made to predict 'nothing changes': zero residual for every head (so the next
    state is the current one and u = 0), no contact, and a fixed termination logit."""
    model, _ = load_world_model(world["ckpt"])
    with torch.no_grad():
        model.head_out.weight.zero_()
        model.head_out.bias.zero_()
        last = model.aux[-1]
        last.weight.zero_()
        last.bias.fill_(-20.0)  # contact logits: probability ~2e-9
        last.bias[-1] = termination_logit
    return model


def test_env_has_vecenv_interface_and_shapes(world):
    env = make_env(world)
    assert (env.num_envs, env.num_actions, env.num_obs) == (16, 12, 48)
    assert env.max_episode_length == 1000 and env.episode_length_buf.shape == (16,)
    assert env.device == torch.device("cpu") and env.cfg.penalty_lambda == 1.0
    obs = env.get_observations()
    assert obs["policy"].shape == (16, 48) and obs.batch_size == torch.Size([16])
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        obs, reward, dones, extras = env.step(0.3 * torch.randn(16, 12, generator=gen))
        assert obs["policy"].shape == (16, 48) and torch.isfinite(obs["policy"]).all()
        assert reward.shape == (16,) and reward.dtype == torch.float32 and torch.isfinite(reward).all()
        assert dones.shape == (16,) and dones.dtype == torch.bool
        assert extras["time_outs"].shape == (16,) and extras["time_outs"].dtype == torch.bool
    log = extras["log"]
    for key in ("reward/track_lin_vel_xy", "reward/feet_air_time", "reward/uncertainty_penalty",
                "uncertainty/epistemic", "termination/predicted", "termination/bad_orientation"):
        assert key in log and log[key].dim() == 0, key
    assert log["uncertainty/epistemic"] > 0  # three untrained heads disagree
    assert env.dataset_ref == world["ref"] and env.model_lineage["dataset"] == world["ref"]


@pytest.mark.parametrize("pool", [0, 8], ids=["fresh", "pool"])
def test_reset_reencodes_a_full_m_frame_history_without_failures(world, monkeypatch, pool):
    frames = world["frames"].columns
    state = torch.from_numpy(frames["observation.state"])
    action = torch.from_numpy(frames["action"])
    calls = []
    original = WorldModel.warmup

    def spy(self, states, actions, hidden=None, domain=None):
        calls.append(states.shape[1])
        return original(self, states, actions, hidden, domain)

    monkeypatch.setattr(WorldModel, "warmup", spy)
    # A certain predicted failure: every env resets after every step, from a new history.
    env = make_env(world, model=quiet_model(world, termination_logit=20.0), history_pool=pool)
    assert calls == [M - 1]  # the first M - 1 (state, action) pairs; the M-th state is stepped next
    if pool:
        assert len(env.history_start.unique()) <= pool

    def check_history():
        start = env.history_start
        rows = start[:, None] + torch.arange(M)
        # Inside one episode, and no failure frame anywhere in the history.
        assert (torch.from_numpy(frames["episode_index"])[rows] == torch.from_numpy(frames["episode_index"])[
            start][:, None]).all()
        assert not torch.from_numpy(frames[DONE_KEY])[rows].any()
        expected = original(env.model, state[rows[:, :-1]], action[rows[:, :-1]])
        tol = 1e-6 if pool else 0.0  # a pool is encoded in another batch shape: rounding may differ
        torch.testing.assert_close(env.hidden, expected, rtol=tol, atol=tol)
        torch.testing.assert_close(env.state, state[rows[:, -1]], rtol=0, atol=0)
        # The observation's last action is the target that led into the last frame, in policy units.
        q0 = torch.tensor(env.task.default_joint_pos)
        torch.testing.assert_close(env.action, (action[rows[:, -2]] - q0) / 0.5)

    check_history()
    first = env.history_start.clone()
    _, _, dones, extras = env.step(torch.zeros(16, 12))
    assert dones.all() and not extras["time_outs"].any()
    assert calls == ([M - 1] if pool else [M - 1, M - 1])  # a pool is encoded once, at start
    check_history()
    assert not torch.equal(first, env.history_start)  # fresh draws
    # The failed episode's last window (ending on its next.done frame) is never a start.
    failed_last_start = (FAILED_EPISODE + 1) * EPISODE_FRAMES - M
    assert failed_last_start not in env.histories.starts.tolist()
    assert failed_last_start - 1 in env.histories.starts.tolist()


def test_episode_start_histories_are_each_episodes_first_m_frames(world):
    """``starts='episode_start'``: every reset's history is an episode's first M frames, failed episodes' too
    (their failure lies past the history), so an imagined episode begins M steps after the robot's reset."""
    env = make_env(world, model=quiet_model(world, termination_logit=20.0), starts="episode_start")
    assert env.histories.starts.tolist() == [i * EPISODE_FRAMES for i in range(4)]
    for _ in range(3):  # a certain failure: every step resets every env from a fresh draw
        assert set(env.history_start.tolist()) <= {0, 40, 80, 120}
        env.step(torch.zeros(16, 12))
    with pytest.raises(ImaginationError, match="starts"):
        make_config(world, starts="reset")
    with pytest.raises(ImaginationError, match="episode_start"):
        make_config(world, starts="episode_start", penalty_reference="data")


def test_first_step_equals_a_teacher_forced_pass_over_the_m_frames(world):
    env = make_env(world, head_mode="ensemble_mean")
    rows = env.history_start[:, None] + torch.arange(M)
    s = torch.from_numpy(world["frames"].columns["observation.state"])[rows]
    a = torch.from_numpy(world["frames"].columns["action"])[rows].clone()
    policy_action = 0.2 * torch.ones(16, 12)
    a[:, -1] = env.joint_targets(policy_action)
    expected = env.model.rollout(s, a, a[:, :0])["state"][:, 0]
    env.step(policy_action)
    torch.testing.assert_close(env.last_prediction["state"], expected, rtol=1e-5, atol=1e-5)


def test_penalty_is_lambda_times_epistemic_times_dt(world):
    actions = 0.3 * torch.randn(20, 16, 12, generator=torch.Generator().manual_seed(1))
    runs = {}
    for lam in (0.0, 1.0, 2.5):
        env = make_env(world, penalty_lambda=lam)
        rewards, us = [], []
        for t in range(20):
            _, r, _, _ = env.step(actions[t])
            rewards.append(r)
            us.append(env.last_prediction["epistemic"])
        runs[lam] = (torch.stack(rewards), torch.stack(us))
    r0, u0 = runs[0.0]
    assert (u0 > 0).all()
    for lam in (1.0, 2.5):
        r, u = runs[lam]
        torch.testing.assert_close(u, u0, rtol=0, atol=0)  # same seed: the same imagined trajectories
        # r~ = r - lambda * u * dt, dt = 0.02 (the task scales every reward term by dt)
        torch.testing.assert_close(r0 - r, lam * 0.02 * u0, rtol=1e-5, atol=1e-7)
    # Without dt scaling in the task the penalty is lambda * u.
    task = VelocityTaskConfig.anymal_d(scale_rewards_by_dt=False)
    env0, env1 = make_env(world, penalty_lambda=0.0, task=task), make_env(world, penalty_lambda=1.0, task=task)
    _, r0, _, _ = env0.step(actions[0])
    _, r1, _, _ = env1.step(actions[0])
    torch.testing.assert_close(r0 - r1, env0.last_prediction["epistemic"], rtol=1e-5, atol=1e-7)
    assert env1.cfg.penalty_scale == 1.0 and make_config(world).penalty_scale == pytest.approx(0.02)


def test_rewards_are_the_task_terms_of_the_predicted_state(world):
    env = make_env(world, penalty_lambda=0.0)
    prev_state = env.robot_state(env.state.clone(), None)
    command, prev_action, timers = env.command.clone(), env.action.clone(), env.scorer.tracking.timers
    action = 0.1 * torch.ones(16, 12)
    _, reward, _, extras = env.step(action)
    pred = env.last_prediction
    state = env.robot_state(pred["state"], pred["privileged"])
    expected, terms, _ = compute_rewards(env.task, state, prev_state, command, action, prev_action, timers)
    torch.testing.assert_close(reward, expected)
    assert extras["log"]["reward/track_lin_vel_xy"] == pytest.approx(terms["track_lin_vel_xy"].mean().item())


def test_head_modes(world):
    env = make_env(world)
    heads = env.head.clone()
    assert heads.min() >= 0 and heads.max() < 3 and len(heads.unique()) > 1
    for _ in range(3):
        env.step(torch.zeros(16, 12))
        pred = env.last_prediction
        kept = ~(env.last_terminated | env.last_truncated)
        torch.testing.assert_close(pred["state"], pred["head_states"][heads, torch.arange(16)])
        assert torch.equal(env.head[kept], heads[kept])  # a head is kept until its env resets
        heads = env.head.clone()
    env = make_env(world, head_mode="ensemble_mean")
    env.step(torch.zeros(16, 12))
    torch.testing.assert_close(env.last_prediction["state"], env.last_prediction["head_states"].mean(dim=0))


def calm_model(world) -> WorldModel:
    """The checkpoint's heads with residuals scaled to 5%: they differ per head, but the robot stays up (no contact,
    no predicted failure) and the heads part slowly."""
    model = quiet_model(world, termination_logit=-20.0)
    fresh, _ = load_world_model(world["ckpt"])
    with torch.no_grad():
        model.head_out.weight.copy_(0.05 * fresh.head_out.weight)
        model.head_out.bias.copy_(0.05 * fresh.head_out.bias)
    return model


@pytest.mark.parametrize("head_mode", ["random_per_env", "head_trajectories"])
def test_sample_feedback_draws_the_next_state_from_the_followed_heads_gaussian(world, head_mode):
    env = make_env(world, model=calm_model(world), head_mode=head_mode, feedback="sample", num_envs=256)
    env.step(torch.zeros(256, 12))
    assert not (env.last_terminated | env.last_truncated).any()
    pred = env.last_prediction
    cols = [c for c in range(45) if c not in env.scorer.gravity_cols]  # gravity is put back on the unit sphere after
    z = ((env.state - pred["state"]) / pred["aleatoric_std"])[:, cols]
    assert abs(float(z.mean())) < 0.05 and abs(float(z.std()) - 1.0) < 0.05
    mean = make_env(world, model=calm_model(world), head_mode=head_mode, num_envs=256)
    mean.step(torch.zeros(256, 12))
    torch.testing.assert_close(mean.state[:, cols], mean.last_prediction["state"][:, cols])
    with pytest.raises(ImaginationError, match="`feedback`"):
        make_config(world, feedback="median")


def test_head_trajectories_run_each_head_on_its_own_feedback(world):
    # Each head's trajectory is the one an env following only that head imagines (random_per_env with every env on
    # head h), the env shows its drawn head's, and u starts as the one-step spread and then measures the B parted
    # trajectories.
    steps = 3
    model = calm_model(world)
    traj = make_env(world, model=model, head_mode="head_trajectories")
    shared = make_env(world, model=model)
    assert torch.equal(traj.head, shared.head) and torch.equal(traj.state, shared.state)
    singles = []
    for h in range(3):
        env = make_env(world, model=model)
        env.head.fill_(h)
        singles.append(env)
    alive = torch.ones(16, dtype=torch.bool)
    for t in range(steps):
        for env in (traj, shared, *singles):
            env.step(torch.full((16, 12), 0.3))
            alive &= ~(env.last_terminated | env.last_truncated)
        if t == 0:
            torch.testing.assert_close(traj.last_prediction["epistemic"], shared.last_prediction["epistemic"])
    assert alive.sum() >= 4
    for h, env in enumerate(singles):
        torch.testing.assert_close(traj.head_state[h, alive], env.state[alive], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(traj.state[alive], shared.state[alive], rtol=1e-4, atol=1e-5)
    parted = traj.model.normalize_state(torch.stack([env.last_prediction["state"] for env in singles]))
    expected = traj.model.epistemic(parted)
    torch.testing.assert_close(traj.last_prediction["epistemic"][alive], expected[alive], rtol=1e-4, atol=1e-6)
    assert not torch.allclose(traj.last_prediction["epistemic"][alive], shared.last_prediction["epistemic"][alive])


@pytest.mark.parametrize("rule", ["followed_head", "any_head"])
def test_any_head_fall_rule_ends_the_env_when_a_head_it_does_not_follow_falls(world, rule):
    # The quiet model keeps every head's trajectory where it is: tilt one head that envs 0-4 do not follow.
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0), head_mode="head_trajectories",
                   fall_rule=rule, max_episode_length=5, exits="head_and_rules")
    other = (env.head[:5] + 1) % env.ensemble_size
    env.head_state[other, torch.arange(5), 6:9] = torch.tensor([1.0, 0.0, 0.0])  # that head lies on its side
    _, _, dones, extras = env.step(torch.zeros(16, 12))
    expected = torch.arange(16) < 5 if rule == "any_head" else torch.zeros(16, dtype=torch.bool)
    assert torch.equal(env.last_terminated, expected) and torch.equal(dones, expected)
    assert not extras["time_outs"].any()
    assert extras["log"]["termination/predicted"] == pytest.approx(float(expected.float().mean()))
    assert extras["log"]["termination/bad_orientation"] == 0.0  # the followed heads stand
    if rule == "any_head":
        assert torch.equal(env.episode_length_buf, torch.where(expected, 0, 1))  # reset with all its heads
        upright = env.head_state[:, :5, 8]
        assert (upright < -0.99).all()


def test_task_failures_hold_on_any_batch_of_states_without_touching_the_task(world):
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0),
                   task=VelocityTaskConfig.anymal_d().with_failure_rule("thigh"))
    states = env.state[:3].expand(2, 3, -1).clone()  # (B, n, S): standing robots
    states[0, 1, 6:9] = torch.tensor([1.0, 0.0, 0.0])  # lying on its side
    contacts = torch.zeros(2, 3, env.model.config.privileged_dim)
    contacts[1, 2, env.task.termination_contact_ids[0]] = 0.9  # a thigh on the ground
    contacts[1, 0, env.task.foot_ids[0]] = 1.0  # a foot on the ground: fine
    command, timers = env.command.clone(), env.scorer.tracking.timers
    failed = env.scorer.failures(states, contacts)
    assert torch.equal(failed, torch.tensor([[False, True, False], [False, False, True]]))
    assert torch.equal(env.command, command) and env.scorer.tracking.timers is timers


def test_any_head_fall_rule_needs_head_trajectories(world):
    with pytest.raises(ImaginationError, match="`fall_rule` 'any_head' needs `head_mode` 'head_trajectories'"):
        make_config(world, fall_rule="any_head")
    with pytest.raises(ImaginationError, match="`fall_rule` must be one of"):
        make_config(world, head_mode="head_trajectories", fall_rule="all_heads")


def test_time_outs_and_terminations_are_apart(world):
    # Never failing: every env times out exactly at the horizon, and is bootstrapped (time_outs).
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0), max_episode_length=4)
    for t in range(1, 5):
        _, _, dones, extras = env.step(torch.zeros(16, 12))
        assert torch.equal(dones, extras["time_outs"]) and bool(dones.all()) == (t == 4), t
        assert extras["log"]["uncertainty/epistemic"] == pytest.approx(0.0, abs=1e-12)  # identical heads
    assert (env.episode_length_buf == 0).all()  # reset inside step
    # Certain failure at the horizon step: terminated, never a time-out.
    env = make_env(world, model=quiet_model(world, termination_logit=20.0), max_episode_length=1)
    _, _, dones, extras = env.step(torch.zeros(16, 12))
    assert dones.all() and not extras["time_outs"].any() and extras["log"]["termination/predicted"] == 1.0
    # A task termination on the predicted state: the quiet model keeps a tilted base tilted. By default (the
    # authors' exits) only the termination head ends an episode, so the tilted envs time out with the rest.
    for exits, ended in (("head_and_rules", torch.arange(16) < 5), ("termination_head", torch.zeros(16, dtype=bool))):
        env = make_env(world, model=quiet_model(world, termination_logit=-20.0), max_episode_length=1, exits=exits)
        env.state[:5, 6:9] = torch.tensor([1.0, 0.0, 0.0])  # gravity along x: lying on its side
        _, _, dones, extras = env.step(torch.zeros(16, 12))
        assert dones.all() and torch.equal(extras["time_outs"], ~ended), exits
        assert torch.equal(env.last_terminated, ended), exits
        assert extras["log"]["termination/bad_orientation"] == pytest.approx(5 / 16)  # logged either way


def test_config_errors_name_the_field(world):
    with pytest.raises(ImaginationError, match="`history` must be an integer >= 2.*never a single frame"):
        make_config(world, history=1)
    with pytest.raises(ImaginationError, match="`penalty_lambda`"):
        make_config(world, penalty_lambda=-1.0)
    with pytest.raises(ImaginationError, match="`head_mode`"):
        make_config(world, head_mode="best")
    with pytest.raises(ImaginationError, match="no history of 50 frames"):
        make_env(world, history=50)


def test_ppo_in_imagination_writes_loadable_policies_and_resumes(world, tmp_path):
    config = make_config(world, num_envs=8, max_episode_length=6)
    ppo = imagination_ppo(num_steps_per_env=5)
    out = tmp_path / "run"
    curve = train_in_imagination(config, ppo, 3, out, save_interval=2)
    assert [r["iteration"] for r in curve] == [1, 2, 3]
    lines = [json.loads(x) for x in (out / "curve.jsonl").read_text().splitlines()]
    assert lines == curve
    for rec in curve:
        assert rec["penalty"] == pytest.approx(0.02 * rec["epistemic"], rel=1e-6) and rec["epistemic"] > 0
        assert rec["env_steps"] == rec["iteration"] * 5 * 8
    assert any(r["imagined_return"] is not None and math.isfinite(r["imagined_return"]) for r in curve)
    assert sorted(p.name for p in out.glob("policy*.pt")) == ["policy.pt", "policy_00000.pt", "policy_00002.pt",
                                                              "policy_00003.pt"]
    policy = load_policy(out / "policy.pt")
    meta = policy.meta
    assert meta["iteration"] == 3 and meta["obs_dim"] == 48 and meta["algorithm"] == "MOPO-PPO"
    assert meta["lineage"]["dataset"] == world["ref"] and meta["lineage"]["world_model"] == str(world["ckpt"])
    assert meta["lineage"]["world_model_dataset"] == world["ref"] and meta["ppo"]["num_steps_per_env"] == 5
    assert meta["imagination"]["penalty_lambda"] == 1.0
    with torch.inference_mode():
        assert policy(torch.zeros(2, 48)).shape == (2, 12)
    assert json.loads((out / "config.json").read_text())["lineage"]["dataset"] == world["ref"]
    # Each policy is written once (no rsl_rl tb/model_N.pt copies); TensorBoard holds the run's hyperparameters.
    assert not list((out / "tb").glob("*.pt")) and (out / "runner_last.pt").is_file()
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    plugins = {v.metadata.plugin_data.plugin_name for f in (out / "tb").rglob("events.out.tfevents.*")
               for e in EventFileLoader(str(f)).Load() for v in e.summary.value}
    assert "hparams" in plugins
    score = evaluate_policy(out / "policy.pt", "sim", episodes=2, steps=5)  # what `rwmu-eval policy` runs
    assert math.isfinite(score.normalized_return_mean)
    with pytest.raises(ImaginationError, match="already holds a run"):
        train_in_imagination(config, ppo, 4, out)
    curve = train_in_imagination(config, ppo, 4, out, resume=True)
    assert [r["iteration"] for r in curve] == [1, 2, 3, 4] and load_policy(out / "policy.pt").meta["iteration"] == 4


def test_train_policy_cli_on_a_tiny_budget(world, tmp_path, capsys):
    out = tmp_path / "cli-run"
    args = ["policy", "--world-model", str(world["ckpt"]), "--dataset", "tiny", "--num-envs", "4",
            "--iterations", "2", "--steps-per-env", "4", "--history", str(M), "--horizon", "5",
            "--history-pool", "16", "--catalog", str(world["catalog"].root), "--out", str(out)]
    assert train_cli.main([*args, "--algo", "mbpo-ppo"]) == 0
    printed = capsys.readouterr().out
    assert "training MBPO-PPO in imagination (cpu preset, recipe paper)" in printed and "std-sum uncertainty" in printed and "B = 3" in printed and "from tiny@v1" in printed
    assert "done: 2 iterations" in printed and "rwmu-eval policy --policy" in printed
    meta = load_policy(out / "policy.pt").meta
    assert meta["algorithm"] == "MBPO-PPO" and meta["imagination"]["penalty_lambda"] == 0.0
    assert meta["lineage"]["dataset"] == "tiny@v1" and meta["imagination"]["history_pool"] == 16
    # The task-penalty curriculum is a flag; SAC refuses it.
    ramped = [*args[:-1], str(tmp_path / "ramped"), "--task-penalty-start", "0.1", "--task-penalty-ramp", "4"]
    assert train_cli.main(ramped) == 0
    assert "task penalties x0.1 at iteration 0, ramped to 1 over 4 iterations" in capsys.readouterr().out
    assert load_policy(tmp_path / "ramped" / "policy.pt").meta["task_penalty"] == {"start": 0.1, "ramp_iterations": 4}
    assert train_cli.main([*ramped[:-5], str(tmp_path / "sac"), *ramped[-4:], "--algo", "mbpo"]) == 2
    assert "a PPO curriculum" in capsys.readouterr().err
    # Bad input: one line, exit 2, no traceback.
    assert train_cli.main(["policy", "--world-model", str(tmp_path / "none.pt"), "--dataset", "tiny",
                           "--catalog", str(world["catalog"].root)]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint at" in err and "Traceback" not in err
    assert train_cli.main([*args, "--history", "1"]) == 2
    assert "`history` (imagination.starts.history, --history) must be a whole number >= 2" in capsys.readouterr().err
    assert train_cli.main([*args, "--algo", "mbpo-ppo", "--lambda", "1"]) == 2
    assert "has no uncertainty penalty" in capsys.readouterr().err
    assert train_cli.main([a for a in args if a not in ("--world-model", str(world["ckpt"]))]) == 2
    assert "give --world-model CKPT" in capsys.readouterr().err
    assert train_cli.main([*args, "--uncertainty", "std"]) == 2
    assert "STAT-REDUCE" in capsys.readouterr().err


def test_mopo_refuses_a_single_head_world_model(world, tmp_path, capsys):
    model, _ = load_world_model(world["ckpt"])
    config = WorldModelConfig(**{**model.config.to_dict(), "ensemble_size": 1})
    single = WorldModel(config)
    single.set_normalization(normalization_stats(world["frames"].columns))
    path = tmp_path / "rwm.pt"
    save_checkpoint(path, {"model_config": config.to_dict(), "model": single.state_dict(), "lineage": {}})
    args = ["policy", "--world-model", str(path), "--dataset", "tiny", "--num-envs", "4", "--iterations", "1",
            "--steps-per-env", "2", "--history", str(M), "--catalog", str(world["catalog"].root),
            "--out", str(tmp_path / "run")]
    assert train_cli.main(args) == 2
    assert "is an RWM (B = 1)" in capsys.readouterr().err


def test_sac_in_imagination_from_the_cli_scores_on_mujoco(world, tmp_path, capsys):
    from rwmu_rl.behaviour.evaluate import evaluate_policy

    out = tmp_path / "sac-run"
    args = ["policy", "--algo", "mopo", "--world-model", str(world["ckpt"]), "--dataset", "tiny",
            "--num-envs", "4", "--iterations", "2", "--steps-per-env", "8", "--history", str(M),
            "--rollout-length", "3", "--catalog", str(world["catalog"].root), "--out", str(out)]
    assert train_cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "training MOPO (SAC)" in printed and "4 branches of 3 steps" in printed
    assert "5% of each batch from 156 real ones" in printed  # 4 episodes x 39 frame pairs
    policy = load_policy(out / "policy.pt")
    assert policy.meta["algorithm"] == "sac" and policy(torch.zeros(3, 48)).shape == (3, 12)
    assert policy.meta["baseline"] == "MOPO" and policy.meta["rollout_length"] == 3
    assert policy.meta["sac"]["real_ratio"] == 0.05 and policy.meta["lineage"]["dataset"] == "tiny@v1"
    assert evaluate_policy(out / "policy.pt", "sim", episodes=2, steps=5).episodes == 2


def test_observation_noise_has_the_real_domains_std_and_spares_command_and_action(world):
    from rwmu_rl.envs.domains import real_domain

    clean = make_env(world, num_envs=4096)
    noisy = make_env(world, num_envs=4096, obs_noise=2.0)
    diff = noisy.get_observations()["policy"] - clean.get_observations()["policy"]  # same seed: same starts
    real = real_domain()
    std = diff.std(dim=0)
    torch.testing.assert_close(std[0:3], torch.full((3,), 2 * real.noise_std["base_lin_vel_b"]), rtol=0.06, atol=0)
    torch.testing.assert_close(std[6:9], torch.full((3,), 2 * real.noise_std["projected_gravity_b"]), rtol=0.06, atol=0)
    torch.testing.assert_close(std[24:36], torch.full((12,), 2 * real.noise_std["joint_vel"]), rtol=0.06, atol=0)
    assert diff[:, 9:12].eq(0).all() and diff[:, 36:48].eq(0).all()  # command and last action exact
    with pytest.raises(ImaginationError, match="`obs_noise` must be"):
        make_config(world, obs_noise=-1.0)


def test_uncertainty_definition_is_a_setting(world):
    paper = make_env(world)
    authors = make_env(world, model=load_world_model(world["ckpt"])[0], uncertainty="std-sum")
    assert paper.uncertainty == "var-mean" and authors.uncertainty == "std-sum"
    actions = torch.zeros(16, 12)
    paper.step(actions)
    authors.step(actions)
    heads = paper.model.normalize_state(paper.last_prediction["head_states"])  # (B, n, S) normalized
    var = heads.var(dim=0, unbiased=False)
    # (normalize(denormalize(x)) costs a few float32 ulps: rtol 1e-3)
    torch.testing.assert_close(paper.last_prediction["epistemic"], var.mean(dim=-1), rtol=1e-3, atol=1e-7)
    torch.testing.assert_close(authors.last_prediction["epistemic"], var.sqrt().sum(dim=-1), rtol=1e-3, atol=1e-7)
    with pytest.raises(ImaginationError, match="STAT-REDUCE"):
        make_config(world, uncertainty="std")


def test_lambda_sweep_writes_report_and_figure_and_resumes(world, tmp_path):
    from rwmu_rl.policy_training import PolicyTrainConfig
    from rwmu_rl.sweep import sweep

    base = PolicyTrainConfig.from_settings(dataset=world["ref"], world_model=world["ckpt"],
                                           catalog=world["catalog"].root, num_envs=8, horizon=6, steps_per_env=4,
                                           iterations=2, history=M)
    grid = {"penalty_lambda": [0.0, 2.0]}
    report = sweep(grid, lambda point: base.with_settings(**point), tmp_path, domain="sim", episodes=2, eval_steps=5)
    assert [r["lambda"] for r in report["runs"]] == [0.0, 2.0] and report["uncertainty"] == "std-sum"  # the policy default
    assert [r["name"] for r in report["runs"]] == ["lambda0", "lambda2"] and report["grid"] == grid
    for run in report["runs"]:
        assert [c["iteration"] for c in run["curve"]] == [1, 2]
        assert math.isfinite(run["score"]["normalized_return_mean"]) and run["score"]["episodes"] == 2
        assert json.loads((Path(run["run"]) / "run.json").read_text())["penalty"]["lambda"] == run["lambda"]
    assert all(c["penalty"] == 0 for c in report["runs"][0]["curve"])
    assert all(c["penalty"] > 0 for c in report["runs"][1]["curve"])
    assert json.loads((tmp_path / "sweep.json").read_text())["runs"][1]["lambda"] == 2.0
    assert (tmp_path / "sweep.png").stat().st_size > 10_000
    more = base.with_settings(iterations=3)
    again = sweep(grid, lambda point: more.with_settings(**point), tmp_path, domain="sim", episodes=2, eval_steps=5)
    assert [c["iteration"] for c in again["runs"][0]["curve"]] == [1, 2, 3]  # resumed, not restarted


def test_a_sweep_crosses_any_settings_and_refuses_bad_grids(world, tmp_path, capsys):
    from rwmu_rl.sweep import grid_points, point_name

    out = tmp_path / "grid"
    assert train_cli.main(["sweep", "--lambda", "0,1", "--sweep", "obs_noise=0.5,1", "--world-model",
                           str(world["ckpt"]), "--dataset", "tiny", "--num-envs", "4", "--iterations", "1",
                           "--steps-per-env", "3", "--history", str(M), "--horizon", "5", "--domain", "sim",
                           "--episodes", "2", "--eval-steps", "4", "--catalog", str(world["catalog"].root),
                           "--out", str(out)]) == 0
    report = json.loads((out / "sweep.json").read_text())
    assert [r["name"] for r in report["runs"]] == ["lambda0-obs_noise0.5", "lambda0-obs_noise1",
                                                    "lambda1-obs_noise0.5", "lambda1-obs_noise1"]
    for run in report["runs"]:
        settings = json.loads((Path(run["run"]) / "run.json").read_text())
        assert {"penalty_lambda": settings["penalty"]["lambda"],
                "obs_noise": settings["imagination"]["noise"]["obs"]} == run["setting"]
    assert report["grid"] == {"penalty_lambda": [0.0, 1.0], "obs_noise": [0.5, 1]}
    assert report["dataset"] == "tiny@v1"  # given as "tiny": one resolved version for every point
    assert point_name({"push_interval": (48, 96)}) == "push_interval48_96"
    assert grid_points({"a": [1, 2], "b": ["x"]}) == [{"a": 1, "b": "x"}, {"a": 2, "b": "x"}]
    capsys.readouterr()
    common = ["--world-model", str(world["ckpt"]), "--dataset", "tiny", "--catalog", str(world["catalog"].root),
              "--out", str(tmp_path / "bad")]
    for argv, message in ((["--sweep", "obs_noise=1,1"], "distinct values"),
                          (["--sweep", "obs_noise=1,1.0"], "share the run folder"),
                          (["--sweep", "algo=bc,iql"], "does not vary"),
                          (["--sweep", "obs_nois=1,2"], "did you mean 'obs_noise'"),
                          (["--lambda", "0,1", "--sweep", "penalty_lambda=2,3"], "given twice"),
                          ([], "give the values to sweep")):
        assert train_cli.main(["sweep", *argv, *common]) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert not (tmp_path / "bad").exists()  # nothing trained, nothing written


def test_sweep_cli(world, tmp_path, capsys):
    from rwmu_rl.behaviour.tiers import tier_policies

    expert = tier_policies("expert")[0]
    out = tmp_path / "sweep"
    assert train_cli.main(["sweep", "--lambda", "0,1", "--world-model", str(world["ckpt"]), "--dataset", "tiny",
                           "--num-envs", "4", "--iterations", "1", "--steps-per-env", "3", "--history", str(M),
                           "--horizon", "5", "--domain", "sim", "--episodes", "2", "--eval-steps", "4",
                           "--uncertainty", "std-sum", "--catalog", str(world["catalog"].root),
                           "--init-policy", expert, "--behaviour-policy", expert, "--behaviour-weight", "0.5",
                           "--behaviour-form", "kernel", "--behaviour-clone-epochs", "1", "--task-penalty-start", "0.2",
                           "--task-penalty-ramp", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "uncertainty std-sum" in printed and "lambda0 " in printed and "lambda1 " in printed
    report = json.loads((out / "sweep.json").read_text())
    assert report["uncertainty"] == "std-sum" and report["init_policy"] == expert
    assert (report["behaviour_policy"], report["behaviour_weight"], report["behaviour_form"]) == (expert, 0.5, "kernel")
    start = load_policy(out / "lambda1" / "policy_00000.pt")  # every lambda's run starts from the given actor
    obs = torch.randn(3, 48)
    torch.testing.assert_close(start(obs), load_policy(expert)(obs))
    assert (start.meta["imagination"]["behaviour_weight"], start.meta["imagination"]["behaviour_form"]) == (0.5, "kernel")
    assert start.meta["ppo"]["behaviour_clone"] == expert and start.meta["ppo"]["behaviour_clone_epochs"] == 1
    curriculum = {"start": 0.2, "ramp_iterations": 4}  # every lambda's run has the curriculum
    assert report["task_penalty"] == curriculum and start.meta["task_penalty"] == curriculum


def test_every_env_restarts_from_the_dataset_every_restart_every_steps(world):
    # Algorithm 1: fresh dataset starts each iteration; running envs are truncated (bootstrapped), not failed.
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0), restart_every=3)
    env.episode_length_buf[:8] = 2  # envs out of step with each other still restart together
    for t in range(1, 7):
        _, _, dones, extras = env.step(torch.zeros(16, 12))
        assert bool(dones.all()) == (t % 3 == 0) and torch.equal(dones, extras["time_outs"]), t
        assert not env.last_terminated.any()


def test_predicted_gravity_is_put_back_on_the_unit_sphere_and_the_tilt_rule_sees_it(world):
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0), max_episode_length=5,
                   exits="head_and_rules")
    env.state[:4, 6:9] = torch.tensor([0.9, 0.0, -0.9])  # norm 1.27, tilted 45 deg: not a failure
    env.state[4:8, 6:9] = torch.tensor([1.3, 0.0, -0.4])  # norm 1.36, tilted 73 deg: g_z alone says upright
    env.step(torch.zeros(16, 12))
    g = env.state[:, 6:9]
    torch.testing.assert_close(g.norm(dim=1), torch.ones(16))
    assert not env.last_terminated[:4].any() and env.last_terminated[4:8].all() and not env.last_terminated[8:].any()


def test_rotate_gravity_by_hand():
    """A roll rate of 1 rad/s for 0.1 s turns upright gravity to (0, -sin 0.1, -cos 0.1) in the body frame
    (R_x(phi)^T (0, 0, -1)); a yaw rate leaves it alone; the norm is kept."""
    from rwmu_rl.imagination.tasks import rotate_gravity

    g = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.3, -0.2, -0.93]])
    w = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.4, -1.5, 0.7]])
    out = rotate_gravity(g, w, 0.1)
    torch.testing.assert_close(out[0], torch.tensor([0.0, -math.sin(0.1), -math.cos(0.1)]))
    torch.testing.assert_close(out[1], g[1])
    torch.testing.assert_close(out[2].norm(), g[2].norm())
    # Small steps agree with dg/dt = g x omega.
    torch.testing.assert_close(rotate_gravity(g, w, 1e-3), g + 1e-3 * torch.cross(g, w, dim=-1), atol=1e-5, rtol=0)


@pytest.mark.parametrize("gravity", ["predicted", "integrated"])
def test_integrated_gravity_follows_the_predicted_angular_velocity(world, gravity):
    """A model that predicts 'nothing changes' keeps gravity where it is; integrated, the gravity turns by the
    state's angular velocity every step, on the followed trajectory and on every head's."""
    from rwmu_rl.imagination.tasks import rotate_gravity

    for head_mode in ("random_per_env", "head_trajectories"):
        env = make_env(world, model=quiet_model(world, termination_logit=-20.0), gravity=gravity,
                       head_mode=head_mode)
        g, w = env.scorer.gravity_cols, env.scorer.ang_vel_cols
        assert g == [6, 7, 8] and w == [3, 4, 5]
        before = env.state.clone()
        env.step(torch.zeros(16, 12))
        expected = before[:, g] / before[:, g].norm(dim=-1, keepdim=True)
        if gravity == "integrated":
            expected = rotate_gravity(expected, before[:, w], 0.02)
        torch.testing.assert_close(env.state[:, g], expected)
        if head_mode == "head_trajectories":
            torch.testing.assert_close(env.head_state[:, :, g], expected.expand(3, -1, -1))
    with pytest.raises(ImaginationError, match="gravity"):
        make_config(world, gravity="kinematic")


def test_imagined_scores_see_failures_and_use_the_policy_evaluation_normaliser(world):
    from rwmu_rl.behaviour.tiers import tier_policies
    from rwmu_rl.imagination.evaluate import evaluate_in_imagination

    expert = tier_policies("expert")[0]
    config = make_config(world, num_envs=8)
    # A model sure that every next state is a failure: every episode fails on its first step.
    falls = ImaginationEnv(config, model=quiet_model(world, termination_logit=20.0))
    (s,) = evaluate_in_imagination([expert], config, episodes=8, steps=50, env=falls)
    assert s.failure_rate == 1.0 and s.mean_length_s == pytest.approx(0.02)
    # A model that never fails and never moves: full-length episodes; the return is the task's reward along the
    # frozen state, normalised by 1.5 * 0.02 * 50 (perfect tracking for 50 steps).
    still = ImaginationEnv(config, model=quiet_model(world, termination_logit=-20.0))
    (s,) = evaluate_in_imagination([expert], config, episodes=8, steps=50, env=still)
    assert s.failure_rate == 0.0 and s.mean_length_s == pytest.approx(1.0) and s.epistemic == pytest.approx(0.0)
    assert -1.0 < s.normalized_return < 1.0
    # Every episode runs all 50 steps: the task reward per step is the normalised return times r_max (0.03); the
    # heads agree, so there is no penalty to break even with.
    assert s.reward_per_step == pytest.approx(s.normalized_return * 1.5 * 0.02, rel=1e-5)
    assert s.penalty_per_step == pytest.approx(0.0, abs=1e-12) and s.break_even_lambda > 1e6


def test_the_break_even_lambda_is_where_a_step_nets_nothing():
    from rwmu_rl.imagination.evaluate import ImaginedScore, to_dict

    def score(reward, penalty):
        return ImaginedScore(policy="p", normalized_return=0.4, normalized_return_std=0.1, failure_rate=0.0,
                             epistemic=penalty / 0.02, mean_length_s=5.0, episodes=8, steps=256,
                             reward_per_step=reward, penalty_per_step=penalty)

    # 0.0129 of reward against 0.0369 of penalty at lambda 1 (the expert in experiment 009): 0.0129 / 0.0369.
    assert score(0.0129, 0.0369).break_even_lambda == pytest.approx(0.34959, abs=1e-5)
    assert score(-0.003, 0.04).break_even_lambda == 0.0  # a step that loses before any penalty: never worth living
    assert to_dict([score(0.01, 0.0)])["policies"][0]["break_even_lambda"] is None  # JSON has no infinity


def test_eval_imagination_cli_writes_the_policies_json(world, tmp_path, capsys):
    from cli import eval as eval_cli
    from rwmu_rl.behaviour.tiers import tier_policies

    out = tmp_path / "gate.json"
    pols = [tier_policies("random")[0], tier_policies("expert")[0], "random:1.0"]
    rc = eval_cli.main(["imagination", "--world-model", str(world["ckpt"]), "--dataset", world["ref"],
                        "--catalog", str(world["catalog"].root), "--policy", *pols, "--episodes", "4",
                        "--steps", "10", "--history", str(M), "--json", str(out)])
    assert rc in (0, None)
    report = json.loads(out.read_text())
    assert [p["policy"] for p in report["policies"]] == pols
    assert set(report["policies"][0]) >= {"policy", "normalized_return", "failure_rate", "epistemic"}
    assert "imagined" in capsys.readouterr().out
    # --true-from takes the true column from an earlier report (here: made up) and ranks against it, no MuJoCo.
    truth = {"policies": [{"policy": p, "true": {"domain": "real", "normalized_return": r, "failure_rate": 0.5,
                                                 "episodes": 64}} for p, r in zip(pols, (0.3, 0.1, 0.2), strict=True)]}
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    again = tmp_path / "again.json"
    rc = eval_cli.main(["imagination", "--world-model", str(world["ckpt"]), "--dataset", world["ref"],
                        "--catalog", str(world["catalog"].root), "--policy", *pols, "--episodes", "4",
                        "--steps", "10", "--history", str(M), "--json", str(again),
                        "--true-from", str(tmp_path / "truth.json"), "--starts", "episode-start"])
    assert rc in (0, None)
    second = json.loads(again.read_text())
    assert report["starts"] == "anywhere" and second["starts"] == "episode-start"
    assert [p["true"]["normalized_return"] for p in second["policies"]] == [0.3, 0.1, 0.2]
    imagined = [p["normalized_return"] for p in second["policies"]]
    assert second["spearman"] == pytest.approx(spearman(imagined, [0.3, 0.1, 0.2]))
    assert second["max_failure_rate_gap"] == pytest.approx(max(abs(p["failure_rate"] - 0.5)
                                                               for p in second["policies"]))
    assert second["imagine_domain"] == "real"
    rc = eval_cli.main(["imagination", "--world-model", str(world["ckpt"]), "--dataset", world["ref"],
                        "--catalog", str(world["catalog"].root), "--policy", *pols, "random:0.5", "--episodes", "4",
                        "--steps", "10", "--history", str(M), "--true-from", str(tmp_path / "truth.json")])
    assert rc == 2 and "no true score for random:0.5" in capsys.readouterr().err


def test_eval_select_ranks_candidates_and_measures_the_pick(world, tmp_path, capsys):
    from cli import eval as eval_cli
    from rwmu_rl.behaviour.tiers import tier_policies

    pols = [tier_policies("random")[0], tier_policies("medium")[0], tier_policies("expert")[0]]
    truth = {"policies": [{"policy": p, "true": {"domain": "real", "normalized_return": r, "failure_rate": 0.0,
                                                 "episodes": 64}} for p, r in zip(pols, (0.1, 0.4, 0.8), strict=True)]}
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    out = tmp_path / "select.json"
    common = ["--world-model", str(world["ckpt"]), "--dataset", world["ref"], "--catalog", str(world["catalog"].root),
              "--episodes", "4", "--steps", "10", "--history", str(M)]
    rc = eval_cli.main(["select", *common, "--policy", *pols, "--true-from", str(tmp_path / "truth.json"),
                        "--json", str(out)])
    assert rc in (0, None)
    report = json.loads(out.read_text())
    assert sorted(r["policy"] for r in report["ranking"]) == sorted(pols)
    assert report["picked"] == report["ranking"][0]["policy"]
    estimates = [r["estimate"] for r in report["ranking"]]
    assert estimates == sorted(estimates, reverse=True)
    assert report["best_true"] == 0.8 and report["regret"] == pytest.approx(0.8 - report["picked_true"])
    assert f"picked {report['picked']}" in capsys.readouterr().out
    # The same estimates as the gate's imagined return: one definition of the estimate.
    gate = tmp_path / "gate.json"
    eval_cli.main(["imagination", *common, "--policy", *pols, "--json", str(gate)])
    imagined = {p["policy"]: p["normalized_return"] for p in json.loads(gate.read_text())["policies"]}
    assert {r["policy"]: r["estimate"] for r in report["ranking"]} == pytest.approx(imagined)
    # A truth file without a candidate fails before any imagination runs.
    rc = eval_cli.main(["select", *common, "--policy", *pols, "random:0.5", "--true-from", str(tmp_path / "truth.json")])
    assert rc == 2 and "no true score for random:0.5" in capsys.readouterr().err


def test_eval_select_by_fitted_q_needs_no_world_model(world, tmp_path, capsys):
    from cli import eval as eval_cli
    from rwmu_rl.behaviour.tiers import tier_policies

    pols = [tier_policies("random")[0], tier_policies("expert")[0]]
    out = tmp_path / "fqe.json"
    common = ["--dataset", world["ref"], "--catalog", str(world["catalog"].root), "--policy", *pols]
    rc = eval_cli.main(["select", *common, "--estimator", "fqe", "--fqe-steps", "20", "--json", str(out)])
    assert rc in (0, None)
    report = json.loads(out.read_text())
    assert report["method"] == "fqe" and report["starts"] == 4 and report["transitions"] == 4 * (EPISODE_FRAMES - 1)
    assert sorted(r["policy"] for r in report["ranking"]) == sorted(pols) and set(report["td_loss"]) == set(pols)
    assert "scored by fitted-Q evaluation" in capsys.readouterr().out
    rc = eval_cli.main(["select", *common])  # imagination, the default, needs the model
    assert rc == 2 and "give --world-model CKPT, or use --estimator fqe" in capsys.readouterr().err


def test_policy_training_in_imagination_never_builds_a_simulator(world, tmp_path, monkeypatch):
    import mujoco

    def no_simulator(*args, **kwargs):
        raise AssertionError("policy training built a MuJoCo model")

    for name in ("from_xml_path", "from_xml_string", "from_binary_path"):
        monkeypatch.setattr(mujoco.MjModel, name, no_simulator, raising=False)
    monkeypatch.setattr(mujoco.MjSpec, "from_file", no_simulator, raising=False)
    monkeypatch.setattr(mujoco, "MjData", no_simulator)
    config = make_config(world, num_envs=8, restart_every=5)
    curve = train_in_imagination(config, imagination_ppo(num_steps_per_env=5), 2, tmp_path / "run")
    assert len(curve) == 2
    with pytest.raises(AssertionError, match="built a MuJoCo model"):  # the guard itself works
        evaluate_policy(tmp_path / "run" / "policy.pt", "sim", episodes=1, steps=1)


def test_ppo_can_start_from_a_given_policy_and_records_it(world, tmp_path):
    from rwmu_rl.behaviour.tiers import tier_policies

    init = tier_policies("expert")[0]
    config = make_config(world, num_envs=8, restart_every=5)
    train_in_imagination(config, imagination_ppo(num_steps_per_env=5), 0, tmp_path / "run", init_policy=init)
    start, expert = load_policy(tmp_path / "run" / "policy_00000.pt"), load_policy(init)
    obs = torch.randn(4, 48)
    torch.testing.assert_close(start(obs), expert(obs))
    assert start.meta["lineage"]["init_policy"] == init
    with pytest.raises(ImaginationError, match="init-policy"):
        train_in_imagination(config, imagination_ppo(num_steps_per_env=5, hidden_dims=(32,)), 0, tmp_path / "r2",
                             init_policy=init)


def test_task_penalty_curriculum_scales_the_negative_terms_and_ramps_per_save_interval(world, tmp_path):
    env = make_env(world, penalty_lambda=0.0)
    env.scorer.tracking.penalty_scale = 0.25
    prev_state = env.robot_state(env.state.clone(), None)
    command, prev_action, timers = env.command.clone(), env.action.clone(), env.scorer.tracking.timers
    action = 0.3 * torch.ones(16, 12)
    _, reward, _, _ = env.step(action)
    pred = env.last_prediction
    _, terms, _ = compute_rewards(env.task, env.robot_state(pred["state"], pred["privileged"]), prev_state, command,
                                  action, prev_action, timers)
    weights = dict(env.task.weights.items())
    expected = sum(v * (0.25 if weights[k] < 0 else 1.0) for k, v in terms.items())
    assert not torch.allclose(expected, sum(terms.values()))  # the penalties matter on this step
    torch.testing.assert_close(reward, expected)
    # In training: 0.1 at iterations 0-1, 0.1 + 0.9 * 2 / 4 = 0.55 at 2-3 (set per save interval), recorded.
    config = make_config(world, num_envs=8, restart_every=5)
    curve = train_in_imagination(config, imagination_ppo(num_steps_per_env=5), 4, tmp_path / "run", save_interval=2,
                                 task_penalty_start=0.1, task_penalty_ramp=4)
    assert [r["task_penalty_scale"] for r in curve] == pytest.approx([0.1, 0.1, 0.55, 0.55])
    assert load_policy(tmp_path / "run" / "policy.pt").meta["task_penalty"] == {"start": 0.1, "ramp_iterations": 4}
    with pytest.raises(ImaginationError, match="needs a ramp"):
        train_in_imagination(config, imagination_ppo(num_steps_per_env=5), 1, tmp_path / "r2", task_penalty_start=0.1)


def rewards_and_uncertainty(env: ImaginationEnv, actions: torch.Tensor):
    """(rewards, epistemic u, the env's reference level, env) of stepping ``env`` through ``actions`` (T, n, A)."""
    rewards, us = [], []
    for a in actions:
        _, r, _, _ = env.step(a)
        rewards.append(r)
        us.append(env.last_prediction["epistemic"])
    return torch.stack(rewards), torch.stack(us), env.u_data, env


def test_data_relative_penalty_charges_only_uncertainty_above_the_data_level(world):
    from rwmu_rl.imagination.penalty import data_uncertainty, relative_penalty

    u = torch.tensor([0.0, 0.5, 1.0, 2.0, 3.0])
    torch.testing.assert_close(relative_penalty(u, 1.0, 0.03), torch.tensor([0.0, 0.0, 0.0, 0.03, 0.06]))
    actions = 0.3 * torch.randn(10, 16, 12, generator=torch.Generator().manual_seed(1))
    runs = {lam: rewards_and_uncertainty(make_env(world, penalty_lambda=lam, penalty_reference="data",
                                                  restart_every=10), actions) for lam in (0.0, 2.0)}
    (r0, u0, level, env), (r2, _, level2, _) = runs[0.0], runs[2.0]
    assert level == level2 > 0 and env.r_max == pytest.approx(1.5 * 0.02)  # (w_lin_xy + w_yaw) * dt, ANYmal D
    torch.testing.assert_close(r0 - r2, 2.0 * 0.03 * (u0 / level - 1).clamp(min=0), rtol=1e-5, atol=1e-7)
    # The level is the uncertainty along the logged actions: a rollout of them, warmed up on M frames, costs
    # nothing on average beyond it; windows never cross an episode or a failure.
    h = env.histories
    ref = data_uncertainty(env.model, h, history=M, steps=10, samples=256, generator=torch.Generator().manual_seed(0))
    assert ref["median"] <= ref["p90"] and ref["windows"] == 256 and ref["mean"] > 0
    with pytest.raises(ValueError, match="no window"):
        data_uncertainty(env.model, h, history=M, steps=EPISODE_FRAMES, samples=4)
    with pytest.raises(ImaginationError, match="agree exactly"):
        ImaginationEnv(make_config(world, penalty_reference="data", restart_every=10),
                       model=quiet_model(world, termination_logit=-20))
    with pytest.raises(ImaginationError, match="no window of 6 \\+ 100"):
        make_env(world, penalty_reference="data")
    with pytest.raises(ImaginationError, match="penalty_reference"):
        make_config(world, penalty_reference="raw")


def test_ratio_penalty_prices_u_in_units_of_r_max_at_the_reference_level(world):
    """``ratio``: the paper's penalty rescaled, lambda * r_max * u / u_ref: proportional to u (no free zone), and
    exactly r_max per lambda where u equals the reference level."""
    from rwmu_rl.imagination.penalty import relative_penalty

    u = torch.tensor([0.0, 0.5, 1.0, 2.0])
    torch.testing.assert_close(relative_penalty(u, 0.5, 0.002, "ratio"), torch.tensor([0.0, 0.002, 0.004, 0.008]))
    with pytest.raises(ConfigError, match="penalty_form"):
        relative_penalty(u, 0.5, 0.002, "raw")
    actions = 0.3 * torch.randn(6, 16, 12, generator=torch.Generator().manual_seed(2))
    runs = {lam: rewards_and_uncertainty(make_env(world, penalty_lambda=lam, penalty_reference="data",
                                                  penalty_form="ratio", restart_every=10), actions)
            for lam in (0.0, 0.5)}
    (r0, u0, level, env), (r5, _, _, _) = runs[0.0], runs[0.5]
    torch.testing.assert_close(r0 - r5, 0.5 * env.r_max * u0 / level, rtol=1e-5, atol=1e-8)
    assert bool(((r0 - r5) > 0).all())  # every imagined step pays, unlike ``excess`` below the level
    with pytest.raises(ImaginationError, match="penalty_form"):
        make_config(world, penalty_form="relative")


def test_behaviour_term_by_hand():
    """``penalty``: -W r_max d, unbounded below; ``kernel``: W r_max exp(-d / 0.25), in [0, W r_max]."""
    from rwmu_rl.imagination.penalty import behaviour_term

    d = torch.tensor([0.0, 0.25, 1.0, 100.0])
    torch.testing.assert_close(behaviour_term(d, 2.0, 0.03, "penalty"), torch.tensor([0.0, -0.015, -0.06, -6.0]))
    e = torch.tensor([1.0, math.exp(-1.0), math.exp(-4.0), 0.0])
    torch.testing.assert_close(behaviour_term(d, 2.0, 0.03, "kernel"), 0.06 * e)
    with pytest.raises(ConfigError, match="behaviour_form"):
        behaviour_term(d, 2.0, 0.03, "gauss")


def test_penalty_reference_can_be_a_policy_in_this_imagination(world, tmp_path):
    from dataclasses import asdict

    from rwmu_rl.behaviour.policy import PPOConfig, build_actor, save_policy

    ppo = PPOConfig(hidden_dims=(8,))
    ref = tmp_path / "ref.pt"
    save_policy(ref, build_actor(48, 12, ppo), {"task": "anymal-velocity", "obs_dim": 48, "num_actions": 12,
                                           "action_scale": 0.5, "default_pose": [0.0] * 12, "ppo": asdict(ppo)})
    env = make_env(world, penalty_reference=str(ref), restart_every=5)
    # The level is that policy's mean epistemic uncertainty over 5 steps here; training starts afresh after it.
    assert env.u_data > 0 and env.stats.drain()["steps"] == 0 and int(env.episode_length_buf.max()) == 0
    with pytest.raises(ImaginationError, match="no such file"):
        make_config(world, penalty_reference=str(tmp_path / "missing.pt"))


def test_behaviour_term_charges_the_squared_distance_from_the_behaviour_policys_action(world):
    from rwmu_rl.behaviour.tiers import tier_policies

    bc = tier_policies("expert")[0]
    base, anchored = make_env(world, penalty_lambda=0.0), make_env(world, penalty_lambda=0.0, behaviour_policy=bc,
                                                                    behaviour_weight=2.0)
    policy = load_policy(bc)
    actions = 0.3 * torch.randn(5, 16, 12, generator=torch.Generator().manual_seed(2))
    for t in range(5):
        a_bc = policy(anchored.get_observations()["policy"])  # what the behaviour policy does where the actor acts
        _, r0, _, _ = base.step(actions[t])
        _, r1, _, extras = anchored.step(actions[t])
        # r_max = (1.0 + 0.5) * dt: ANYmal D's two tracking weights, dt-scaled; same seed, same imagined steps
        expected = 2.0 * 0.03 * (actions[t] - a_bc).square().mean(dim=1)
        torch.testing.assert_close(r0 - r1, expected, rtol=1e-5, atol=1e-7)
        assert extras["log"]["reward/behaviour"] == pytest.approx(-expected.mean().item(), rel=1e-5)
    # The kernel form pays W * r_max * exp(-d / 0.25) instead: never negative, at most W * r_max.
    kernel = make_env(world, penalty_lambda=0.0, behaviour_policy=bc, behaviour_weight=2.0, behaviour_form="kernel")
    base = make_env(world, penalty_lambda=0.0)
    for t in range(3):
        a_bc = policy(kernel.get_observations()["policy"])
        _, r0, _, _ = base.step(actions[t])
        _, r2, _, _ = kernel.step(actions[t])
        expected = 2.0 * 0.03 * torch.exp(-(actions[t] - a_bc).square().mean(dim=1) / 0.25)
        torch.testing.assert_close(r2 - r0, expected, rtol=1e-5, atol=1e-7)
    assert kernel.last_terms["behaviour"].min() >= 0 and kernel.last_terms["behaviour"].max() <= 0.06
    # Acting as the behaviour policy costs nothing.
    env = make_env(world, penalty_lambda=0.0, behaviour_policy=bc)
    env.step(policy(env.get_observations()["policy"]))
    assert env.last_terms["behaviour"].abs().max() < 1e-7
    # With a policy's penalty reference too (its level is measured by stepping this env before training).
    both = make_env(world, behaviour_policy=bc, penalty_reference=bc, restart_every=5)
    assert both.u_data > 0 and both.stats.drain()["steps"] == 0
    with pytest.raises(ImaginationError, match="behaviour_policy"):
        make_config(world, behaviour_policy="missing.pt")
    with pytest.raises(ImaginationError, match="behaviour_weight"):
        make_config(world, behaviour_policy=bc, behaviour_weight=-1.0)
    with pytest.raises(ImaginationError, match="behaviour_form"):
        make_config(world, behaviour_policy=bc, behaviour_form="bonus")


def test_penalty_model_prices_its_own_heads_disagreement_along_the_imagined_trajectory(world, tmp_path):
    torch.manual_seed(1)  # another model over the same layout: a different size, other weights
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=4, gru_hidden=16,
                              gru_layers=1, head_hidden=(16,))
    judge = WorldModel(config)
    judge.set_normalization(normalization_stats(world["frames"].columns))
    path = tmp_path / "judge.pt"
    save_checkpoint(path, {"model_config": config.to_dict(), "model": judge.state_dict(), "lineage": {}})
    # The imagining model predicts "nothing changes" and no failure, so that no env resets in between.
    base = make_env(world, penalty_lambda=0.0, model=quiet_model(world, termination_logit=-20.0))
    priced = make_env(world, penalty_lambda=2.0, penalty_model=str(path), model=quiet_model(world, termination_logit=-20.0))
    h = base.histories
    rows = priced.history_start[:, None] + torch.arange(M)
    hidden = judge.warmup(h.state[rows][:, :-1], h.action[rows][:, :-1])
    actions = 0.3 * torch.randn(3, 16, 12, generator=torch.Generator().manual_seed(4))
    for t in range(3):
        state = priced.state.clone()
        _, r0, d0, _ = base.step(actions[t])
        _, r1, _, extras = priced.step(actions[t])
        assert not d0.any()
        pred, hidden = judge.step(state, priced.joint_targets(actions[t]), hidden)
        # The dynamics are the imagining model's (same seed, same states); only the price changes.
        torch.testing.assert_close(priced.state, base.state, rtol=0, atol=0)
        torch.testing.assert_close(priced.last_prediction["dynamics_epistemic"], base.last_prediction["epistemic"])
        torch.testing.assert_close(r0 - r1, 2.0 * 0.02 * pred["epistemic"], rtol=1e-5, atol=1e-7)
        assert extras["log"]["uncertainty/epistemic"] == pytest.approx(pred["epistemic"].mean().item(), rel=1e-5)
    single = replace(config, ensemble_size=1)
    save_checkpoint(tmp_path / "rwm.pt", {"model_config": single.to_dict(), "model": WorldModel(single).state_dict(),
                                          "lineage": {}})
    with pytest.raises(ImaginationError, match="B = 1"):
        make_env(world, penalty_model=str(tmp_path / "rwm.pt"))
    with pytest.raises(ImaginationError, match="penalty_model"):
        make_config(world, penalty_model=str(tmp_path / "missing.pt"))


def test_ensemble_with_stacks_the_heads_of_models_trained_apart(world, tmp_path):
    # A second model of another size and seed joins the imagining model's three heads: six head trajectories, each
    # member's on its own GRU, and an any-head fall of the second model's trajectory ends the env.
    from rwmu_models.stack import ModelStack

    torch.manual_seed(5)
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=16,
                              gru_layers=2, head_hidden=(16,))
    other = WorldModel(config)
    other.set_normalization(normalization_stats(world["frames"].columns))
    with torch.no_grad():  # every head of it moves each state by 0.01 std, and it predicts no contact or failure
        other.head_out.weight.zero_()
        other.head_out.bias.zero_()
        other.head_out.bias[:, :45] = 0.01
        other.aux[-1].weight.zero_()
        other.aux[-1].bias.fill_(-20.0)
    path = tmp_path / "other.pt"
    save_checkpoint(path, {"model_config": config.to_dict(), "model": other.state_dict(), "lineage": {}})
    env = make_env(world, head_mode="head_trajectories", fall_rule="any_head", ensemble_with=(str(path),),
                   model=quiet_model(world, termination_logit=-20.0), exits="head_and_rules")
    assert isinstance(env.model, ModelStack) and env.ensemble_size == 6 and env.head_state.shape == (6, 16, 45)
    assert env.hidden.shape == (2, 6 * 16, 32 + 16)
    start = env.head_state.clone()
    env.step(torch.zeros(16, 12))
    ok = ~env.last_terminated
    assert ok.all()
    torch.testing.assert_close(env.head_state[:3], start[:3])  # the quiet model keeps its heads still
    moved = env.head_state[3:, :, 9:21] - start[3:, :, 9:21]  # joint positions: the second model's 0.01 std step
    torch.testing.assert_close(moved, (0.01 * other.state_std[9:21]).expand_as(moved), rtol=1e-4, atol=1e-6)
    env.head_state[4, :5, 6:9] = torch.tensor([1.0, 0.0, 0.0])  # a head of the second model lies on its side
    followed = env.head[:5] != 4
    env.step(torch.zeros(16, 12))
    assert env.last_terminated[:5][followed].all()
    with pytest.raises(ImaginationError, match="`ensemble_with`"):
        make_config(world, ensemble_with=(str(tmp_path / "missing.pt"),))
    narrow = replace(config, state_dim=44)
    save_checkpoint(tmp_path / "narrow.pt", {"model_config": narrow.to_dict(), "model": WorldModel(narrow).state_dict(),
                                             "lineage": {}})
    with pytest.raises(ImaginationError, match="`ensemble_with`: stacked world model 1"):
        make_env(world, ensemble_with=(str(tmp_path / "narrow.pt"),))


def test_behaviour_cloning_phase_pulls_the_mean_action_to_the_behaviour_policy(world, tmp_path):
    from rwmu_rl.algorithms.clone_ppo import clone_loss
    from rwmu_rl.behaviour.tiers import tier_policies

    assert clone_loss(torch.tensor([[1.0, 2.0], [0.0, 0.0]]), torch.zeros(2, 2)).item() == pytest.approx(1.25)
    expert = tier_policies("expert")[0]
    config = make_config(world, num_envs=8, restart_every=5)
    ppo = imagination_ppo(num_steps_per_env=5, behaviour_clone=expert, behaviour_clone_epochs=25)
    curve = train_in_imagination(config, ppo, 4, tmp_path / "run")
    before, after = [c["clone_mse_before"] for c in curve], [c["clone_mse_after"] for c in curve]
    assert all(a < b for a, b in zip(after, before)) and after[-1] < 0.3 * before[0]
    assert all(c["clone_s"] > 0 for c in curve)

    def clone_steps() -> int:  # Adam steps of the phase's optimizer, as runner_last.pt holds them
        state = torch.load(tmp_path / "run" / "runner_last.pt", weights_only=True)["clone_optimizer_state_dict"]
        return max(int(p["step"]) for p in state["state"].values())

    per_update = 25 * ppo.num_mini_batches  # 40 samples in minibatches of 10
    assert clone_steps() == 4 * per_update
    # A resumed run continues the phase's Adam moments instead of restarting them.
    train_in_imagination(config, ppo, 6, tmp_path / "run", resume=True)
    assert clone_steps() == 6 * per_update
    policy = load_policy(tmp_path / "run" / "policy.pt")  # what the checkpoint holds is the cloned actor
    assert policy.meta["ppo"]["behaviour_clone"] == expert and policy.meta["ppo"]["behaviour_clone_epochs"] == 25
    # No passes: the phase only measures; plain PPO writes no clone columns.
    measured = train_in_imagination(config, imagination_ppo(num_steps_per_env=5, behaviour_clone=expert,
                                                            behaviour_clone_epochs=0), 1, tmp_path / "zero")
    assert measured[0]["clone_mse_after"] == measured[0]["clone_mse_before"] > 0
    plain = train_in_imagination(config, imagination_ppo(num_steps_per_env=5), 1, tmp_path / "plain")
    assert "clone_mse_before" not in plain[0]


def test_behaviour_cloning_needs_a_behaviour_policy_and_ppo(world, tmp_path, capsys):
    args = ["policy", "--world-model", str(world["ckpt"]), "--dataset", "tiny", "--num-envs", "4",
            "--iterations", "1", "--steps-per-env", "4", "--history", str(M), "--horizon", "5",
            "--catalog", str(world["catalog"].root), "--behaviour-clone-epochs", "2"]
    assert train_cli.main([*args, "--algo", "mbpo-ppo", "--out", str(tmp_path / "a")]) == 2
    assert "give --behaviour-policy CKPT" in capsys.readouterr().err
    from rwmu_rl.behaviour.tiers import tier_policies

    expert = tier_policies("expert")[0]
    assert train_cli.main([*args, "--algo", "mbpo", "--behaviour-policy", expert, "--out", str(tmp_path / "b")]) == 2
    assert "a PPO --algo" in capsys.readouterr().err
    assert train_cli.main([*args, "--algo", "mbpo-ppo", "--behaviour-policy", expert, "--behaviour-weight", "0",
                           "--out", str(tmp_path / "c")]) == 0
    assert "behaviour cloning (departure): 2 pass(es)" in capsys.readouterr().out
    ppo = load_policy(tmp_path / "c" / "policy.pt").meta["ppo"]
    assert (ppo["behaviour_clone_epochs"], ppo["behaviour_clone_lr"]) == (2, 1e-3)
    assert train_cli.main([*args, "--algo", "mbpo-ppo", "--behaviour-policy", expert, "--behaviour-clone-lr", "0",
                           "--out", str(tmp_path / "d")]) == 2
    assert "--behaviour-clone-lr) must be a finite number > 0" in capsys.readouterr().err


def test_a_domain_conditioned_model_imagines_the_configured_domain(world, tmp_path):
    # The env feeds the model the domain of ImaginationConfig.domain at every GRU input, histories included: its
    # first step equals the model's teacher-forced pass over the M frames under that domain, and the two domains
    # imagine different next states. An unknown domain is refused by name; a model without the input ignores it.
    torch.manual_seed(1)
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=32,
                              gru_layers=2, head_hidden=(32,), domains=("sim", "real"))
    model = WorldModel(config)
    model.set_normalization(normalization_stats(world["frames"].columns))
    ckpt = tmp_path / "wm_domains.pt"
    save_checkpoint(ckpt, {"model_config": config.to_dict(), "model": model.state_dict(), "lineage": {}})
    policy_action = 0.2 * torch.ones(16, 12)
    firsts = {}
    for domain in ("sim", "real"):
        env = make_env(world, world_model=str(ckpt), head_mode="ensemble_mean", domain=domain)
        assert env.domain == ("sim", "real").index(domain)
        rows = env.history_start[:, None] + torch.arange(M)
        s = torch.from_numpy(world["frames"].columns["observation.state"])[rows]
        a = torch.from_numpy(world["frames"].columns["action"])[rows].clone()
        a[:, -1] = env.joint_targets(policy_action)
        expected = env.model.rollout(s, a, a[:, :0], domain=env.domain)["state"][:, 0]
        env.step(policy_action)
        torch.testing.assert_close(env.last_prediction["state"], expected, rtol=1e-5, atol=1e-5)
        firsts[domain] = env.last_prediction["state"]
        traj = make_env(world, world_model=str(ckpt), head_mode="head_trajectories", domain=domain)
        traj.step(policy_action)  # every head's trajectory under the same domain
    assert not torch.allclose(firsts["sim"], firsts["real"])
    with pytest.raises(ImaginationError, match=r"`domain` 'moon': .*knows the domains \(sim, real\)"):
        make_env(world, world_model=str(ckpt), domain="moon")
    assert make_env(world, domain="moon").domain is None


# ------------------------------------------------------------------------------ the authors' imagination settings


def test_cold_starts_step_the_last_frame_from_a_zero_gru_state(world, monkeypatch):
    frames = world["frames"].columns
    state = torch.from_numpy(frames["observation.state"])
    calls = []
    monkeypatch.setattr(WorldModel, "warmup", lambda *a, **k: calls.append(1))  # a cold start never warms up
    env = make_env(world, model=quiet_model(world, termination_logit=20.0), warmup="cold")
    for _ in range(2):  # the first start, then a reset after a certain predicted failure
        assert not calls and env.hidden.eq(0).all()
        # The start is the drawn history's last frame, so it lies where a warm start's would.
        torch.testing.assert_close(env.state, state[env.history_start + M - 1], rtol=0, atol=0)
        env.step(torch.zeros(16, 12))
    with pytest.raises(ImaginationError, match="`warmup` must be 'warm' or 'cold'"):
        make_config(world, warmup="tepid")


def test_imagined_pushes_kick_base_x_y_velocity_at_their_interval(world):
    # The quiet model keeps the state as it is, so the only change of base velocity is the push.
    env = make_env(world, model=quiet_model(world, termination_logit=-20.0), push_interval=(3, 3), push_speed=0.5,
                   max_episode_length=50)
    assert env.push_timer.eq(3).all()
    for t in range(1, 7):
        before = env.state.clone()
        env.step(torch.zeros(16, 12))
        delta = env.state - env.scorer.project(before)
        if t % 3:
            torch.testing.assert_close(delta[:, :3], torch.zeros(16, 3), rtol=0, atol=1e-6)
        else:  # steps 3 and 6: every env kicked in x and y within +-0.5 m/s, never in z
            assert delta[:, :2].abs().max() <= 0.5 and delta[:, :2].abs().min() > 0
            torch.testing.assert_close(delta[:, 2], torch.zeros(16), rtol=0, atol=1e-6)
    assert env.push_timer.eq(3).all()
    for bad in ((5, 2), (0, 4), (1.5, 3)):
        with pytest.raises(ImaginationError, match="`push_interval` must be"):
            make_config(world, push_interval=bad)


def test_uniform_observation_noise_has_the_authors_widths(world):
    from rwmu_rl.imagination.config import AUTHORS_OBS_NOISE

    clean = make_env(world, num_envs=4096)
    noisy = make_env(world, num_envs=4096, obs_noise=1.0, obs_noise_form="uniform")
    diff = noisy.get_observations()["policy"] - clean.get_observations()["policy"]  # same seed: same starts
    # U(-a, a): |x| <= a, std a / sqrt(3).
    for cols, a in ((slice(0, 3), AUTHORS_OBS_NOISE["base_lin_vel"]), (slice(3, 6), AUTHORS_OBS_NOISE["base_ang_vel"]),
                    (slice(24, 36), AUTHORS_OBS_NOISE["joint_vel"])):
        assert diff[:, cols].abs().max() <= a + 1e-6
        torch.testing.assert_close(diff[:, cols].std(dim=0), torch.full((cols.stop - cols.start,), a / math.sqrt(3)),
                                   rtol=0.05, atol=0)
    assert diff[:, 9:12].eq(0).all() and diff[:, 36:48].eq(0).all()  # command and last action exact


def test_only_positive_rewards_clips_each_steps_total_at_zero(world):
    """legged_gym's clipping, a departure: the same imagined steps, each step's total reward floored at 0."""
    plain, clipped = (make_env(world, penalty_lambda=50.0, only_positive_rewards=flag) for flag in (False, True))
    actions = torch.randn(5, 16, 12, generator=torch.Generator().manual_seed(0))
    for a in actions:
        _, r, _, _ = plain.step(a)
        _, rc, _, _ = clipped.step(a)
        assert (r < 0).any()  # lambda 50 makes steps net negative
        torch.testing.assert_close(rc, r.clamp(min=0.0))
