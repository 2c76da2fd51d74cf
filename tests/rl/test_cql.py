"""CQL baseline: dataset transitions, the conservative term by hand, offline learning on a bandit, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import torch

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Frames
from rwmu_rl.algorithms.cql import CQLConfig, conservative_term, make_cql, train_cql
from rwmu_rl.algorithms.sac import SACConfig
from rwmu_rl.offline import dataset_transitions
from rwmu_rl.tasks.state import split_features
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.observations import policy_observation
from rwmu_rl.tasks.velocity.rewards import RewardTimers, compute_rewards

torch.set_num_threads(1)


def _frames(anymal, lengths, done_last):
    """Random frames of episodes ``lengths``; contacts 0/1 so the feet air-time term fires."""
    rng = np.random.default_rng(0)
    n = sum(lengths)
    cols = {k: rng.normal(size=(n, f.dim)).astype(np.float32) for k, f in anymal.features.items()}
    cols["observation.privileged"] = (rng.random((n, 8)) > 0.5).astype(np.float32)
    cols["observation.command"][:, :2] = 1.0  # above the air-time minimum command
    done = np.zeros(n, dtype=bool)
    ends = np.cumsum(lengths) - 1
    done[ends[np.asarray(done_last)]] = True
    cols[DONE_KEY] = done
    cols["episode_index"] = np.repeat(np.arange(len(lengths)), lengths).astype(np.int64)
    cols["frame_index"] = np.concatenate([np.arange(k) for k in lengths]).astype(np.int64)
    return Frames(columns=cols, episodes=[{} for _ in lengths])


def test_transitions_match_a_step_by_step_replay_of_the_task(anymal):
    task = VelocityTaskConfig.anymal_d()
    lengths, done_last = [5, 3, 4], [False, True, False]
    frames = _frames(anymal, lengths, done_last)
    tr = dataset_transitions(frames, anymal, task)
    assert tr["obs"].shape == (9, 48) and tr["next_obs"].shape == (9, 48) and tr["action"].shape == (9, 12)

    # Reference: each episode replayed one step at a time, as VelocityEnv.step does.
    q0 = torch.tensor(task.default_joint_pos)
    c = {k: torch.as_tensor(v) for k, v in frames.columns.items()}
    feats = lambda r: {k: c[k][r:r + 1] for k in anymal.features}
    rewards, obs, next_obs, actions, lo = [], [], [], [], 0
    for n in lengths:
        timers, prev_a = RewardTimers.zeros(1, 4), torch.zeros(1, 12)
        for t in range(lo, lo + n - 1):
            s, s1 = split_features(anymal, feats(t)), split_features(anymal, feats(t + 1))
            a = (c["action"][t:t + 1] - q0) / 0.5  # raw policy units
            r, _, timers = compute_rewards(task, s1, s, c["observation.command"][t:t + 1], a, prev_a, timers)
            rewards.append(r)
            obs.append(policy_observation(task, s, c["observation.command"][t:t + 1], prev_a))
            next_obs.append(policy_observation(task, s1, c["observation.command"][t + 1:t + 2], a))
            actions.append(a)
            prev_a = a
        lo += n
    torch.testing.assert_close(tr["reward"], torch.cat(rewards))
    torch.testing.assert_close(tr["obs"], torch.cat(obs))
    torch.testing.assert_close(tr["next_obs"], torch.cat(next_obs))
    torch.testing.assert_close(tr["action"], torch.cat(actions))
    assert (tr["reward"] != 0).all()

    # No pair crosses an episode: frame t+1's counter (state[:, 0] of next_obs) follows frame t's in the same episode.
    state0 = c["observation.state"][:, 0]
    pairs = [(t, t + 1) for lo, hi in frames.episode_bounds() for t in range(lo, hi - 1)]
    assert torch.equal(tr["obs"][:, 0], state0[[p[0] for p in pairs]])
    assert torch.equal(tr["next_obs"][:, 0], state0[[p[1] for p in pairs]])
    # Episode ends: pairs 3 (ep 0, time-out), 5 (ep 1, terminated), 8 (ep 2, time-out).
    assert tr["terminated"].tolist() == [False] * 5 + [True] + [False] * 3
    assert tr["truncated"].tolist() == [False, False, False, True, False, False, False, False, True]


def test_conservative_term_by_hand():
    # One state, N = 1: Q(s, a_rand) = 1 with log mu = log(1/2) (uniform on (-1, 1)), Q(s, a_pi) = 2 with
    # log pi = 0, Q(s, a_data) = 1.5.
    # logsumexp([1 - log 0.5, 2 - 0]) = logsumexp([1 + log 2, 2]) = log(2e + e^2) = 2 + log(1 + 2/e);
    # minus log(2N) = log 2, minus Q_data 1.5: 0.5 + log(1 + 2/e) - log 2.
    got = conservative_term(torch.tensor([[1.0]]), math.log(0.5), torch.tensor([[2.0]]), torch.tensor([[0.0]]),
                            torch.tensor([1.5]))
    assert math.isclose(got.item(), 0.5 + math.log(1 + 2 / math.e) - math.log(2), rel_tol=1e-6)
    # Two states, N = 2, all Q equal to the data Q and log mu = 0: logsumexp of 4 equal values q is
    # q + log 4, minus log 4, minus q: a gap of exactly 0 (in-distribution actions are not penalised).
    q = torch.tensor([[3.0, 3.0], [-1.0, -1.0]])
    gap = conservative_term(q, 0.0, q, torch.zeros(2, 2), torch.tensor([3.0, -1.0]))
    assert abs(gap.item()) < 1e-6


def _bandit(n=512):
    """A 1-D one-step bandit logged by a mixed policy: a = -0.5 earns 1, a = +0.5 earns 0; only these two."""
    g = torch.Generator().manual_seed(0)
    obs = torch.rand(n, 1, generator=g) * 2 - 1
    good = torch.arange(n) % 2 == 0
    action = torch.where(good, -0.5, 0.5)[:, None]
    return {"obs": obs, "action": action, "reward": good.float(), "next_obs": obs,
            "terminated": torch.ones(n, dtype=torch.bool), "truncated": torch.zeros(n, dtype=torch.bool)}


def test_cql_learns_the_good_logged_action_and_pushes_down_unseen_ones():
    tr = _bandit()
    config = CQLConfig(sac=SACConfig(hidden_dims=(32, 32), batch_size=128, learning_rate=3e-3, seed=0),
                       cql_alpha=1.0, num_sampled_actions=4)
    agent = make_cql(tr, config)
    curve = train_cql(tr, config, 600, cql=agent)
    assert curve[-1]["step"] == 600
    obs = torch.linspace(-0.9, 0.9, 7)[:, None]
    with torch.no_grad():
        pi = agent.actor(obs)
        assert (pi - -0.5).abs().max() < 0.2, pi.flatten()
        q = lambda a: agent.q1(obs, torch.full((7, 1), a)).mean().item()
        q_good, q_bad = q(-0.5), q(0.5)
        q_ood = [q(a) for a in (-1.0, -0.95, 0.0, 0.95, 1.0)]
    assert q_good > q_bad + 0.5
    # Every unseen action is valued below both logged ones (plain SAC, cql_alpha = 0, extrapolates
    # Q(s, -1) ~ 1.46 > Q(s, -0.5) ~ 1.0 on this data and its policy drifts to a ~ -0.83).
    assert max(q_ood) < min(q_good, q_bad), (q_good, q_bad, q_ood)


def test_cql_cli_trains_and_the_policy_loads(tmp_path, capsys):
    from cli.train import main
    from rwmu_rl.behaviour.ppo import load_policy
    from tests.factories import make_dataset

    catalog = Catalog(tmp_path / "catalog")
    ref = make_dataset(catalog, "tiny", [6, 5], failed=[False, True])
    out = tmp_path / "cql"
    assert main(["policy", "--algo", "cql", "--dataset", str(ref), "--gradient-steps", "3", "--batch-size", "8", "--out", str(out),
                 "--catalog", str(catalog.root)]) == 0
    assert "9 transitions" in capsys.readouterr().out
    policy = load_policy(out / "policy.pt")
    assert policy.meta["algorithm"] == "sac" and policy.meta["baseline"] == "CQL"
    assert policy(torch.zeros(2, 48)).shape == (2, 12)
    assert len((out / "curve.jsonl").read_text().splitlines()) == 1
    assert json.loads((out / "curve.jsonl").read_text())["step"] == 3
