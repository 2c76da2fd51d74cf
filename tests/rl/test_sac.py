"""SAC (MBPO / MOPO baselines): critic target, squashed log-prob, time-out bootstrapping, replay ring, learning."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensordict import TensorDict

from rwmu_rl.algorithms import (
    SAC,
    ReplayBuffer,
    SACConfig,
    SACError,
    load_sac_policy,
    save_sac_policy,
    squashed_log_prob,
    step_targets,
    train_sac,
)

torch.set_num_threads(1)


class PointMass:
    """A batched 1-D point mass VecEnv: x' = x + 0.1 a, reward -|x'|, terminates past |x| > 2, times out at horizon.

    Starts are uniform in [-1, 1]; ``final_obs`` adds ``extras["final_observations"]`` (the pre-reset obs).
    """

    def __init__(self, num_envs: int = 64, horizon: int = 30, seed: int = 0, final_obs: bool = False):
        self.num_envs, self.num_actions, self.max_episode_length = num_envs, 1, horizon
        self.device = torch.device("cpu")
        self.final_obs = final_obs
        self._gen = torch.Generator().manual_seed(seed)
        self.x = torch.zeros(num_envs)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self._reset(torch.ones(num_envs, dtype=torch.bool))

    def _reset(self, ids: torch.Tensor) -> None:
        self.x[ids] = 2.0 * torch.rand(int(ids.sum()), generator=self._gen) - 1.0
        self.episode_length_buf[ids] = 0

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": self.x[:, None].clone()}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor):
        self.x = self.x + 0.1 * actions[:, 0]
        self.episode_length_buf += 1
        reward = -self.x.abs()
        terminated = self.x.abs() > 2.0
        truncated = (self.episode_length_buf >= self.max_episode_length) & ~terminated
        dones = terminated | truncated
        extras = {"time_outs": truncated, "log": {}}
        if self.final_obs:
            extras["final_observations"] = self.get_observations()
        self._reset(dones)
        return self.get_observations(), reward, dones, extras


def mean_return(policy, seed: int = 1) -> float:
    """Mean undiscounted return of one full episode in 256 fresh point masses."""
    env = PointMass(num_envs=256, seed=seed)
    obs, total = env.get_observations()["policy"], torch.zeros(env.num_envs)
    for _ in range(env.max_episode_length):
        td, reward, _, _ = env.step(policy(obs))
        obs, total = td["policy"], total + reward
    return total.mean().item()


def test_critic_target_by_hand():
    sac = SAC(1, 1, SACConfig(gamma=0.99, init_alpha=0.5, buffer_capacity=8))
    sac.actor.sample = lambda obs: (torch.zeros(2, 1), torch.tensor([-1.0, 0.5]))  # a', log pi(a'|s')
    sac.q1_target = lambda obs, action: torch.tensor([2.0, 1.0])
    sac.q2_target = lambda obs, action: torch.tensor([3.0, -1.0])
    batch = {"next_obs": torch.zeros(2, 1), "reward": torch.tensor([1.0, -0.5]), "terminated": torch.tensor([0.0, 1.0])}
    y = sac.critic_target(batch)
    # row 0: min(2, 3) - 0.5 * (-1) = 2.5;  1 + 0.99 * 1 * 2.5 = 3.475
    # row 1: terminated, so the bootstrap (min(1, -1) - 0.5 * 0.5 = -1.25) is cut: y = r = -0.5
    torch.testing.assert_close(y, torch.tensor([3.475, -0.5]))


@pytest.mark.parametrize("action_scale", [1.0, 2.0])
def test_squashed_log_prob_matches_numerical_change_of_variables(action_scale):
    mean, log_std = torch.tensor([[0.3]], dtype=torch.float64), torch.tensor([[-0.2]], dtype=torch.float64)
    u = torch.linspace(-6.0, 6.0, 4001, dtype=torch.float64)[:, None]
    log_p = squashed_log_prob(u, mean, log_std, action_scale)
    # p_a(a) = p_u(u) / |da/du| with da/du by central differences of a(u) = scale * tanh(u)
    h = 1e-5
    da_du = (action_scale * torch.tanh(u + h) - action_scale * torch.tanh(u - h)) / (2 * h)
    p_u = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).exp()
    torch.testing.assert_close(log_p.exp(), (p_u / da_du)[:, 0], rtol=1e-6, atol=1e-12)
    # and p_a integrates to ~1 over a in (-scale, scale): sum p_a(a(u_k)) * (a(u_{k+1}) - a(u_k))
    a = action_scale * torch.tanh(u[:, 0])
    assert torch.sum(0.5 * (log_p[1:].exp() + log_p[:-1].exp()) * a.diff()).item() == pytest.approx(1.0, abs=1e-4)
    # stable in the saturated tails (naive log(1 - tanh(u)^2) gives -inf at |u| = 20), summed over action dims
    far = squashed_log_prob(torch.tensor([[20.0, -20.0]]), torch.zeros(1, 2), torch.zeros(1, 2), action_scale)
    assert far.shape == (1,) and torch.isfinite(far).all()


def test_time_outs_bootstrap_and_terminations_do_not():
    obs, next_obs, final = torch.tensor([[1.0], [2.0], [3.0]]), torch.tensor([[10.0], [20.0], [30.0]]), \
        torch.tensor([[-1.0], [-2.0], [-3.0]])
    dones, time_outs = torch.tensor([False, True, True]), torch.tensor([False, True, False])
    # env 0 goes on, env 1 times out, env 2 fails
    stored, terminated, truncated = step_targets(obs, next_obs, dones, {"time_outs": time_outs})
    assert terminated.tolist() == [False, False, True] and truncated.tolist() == [False, True, False]
    torch.testing.assert_close(stored, torch.tensor([[10.0], [2.0], [3.0]]))  # no final obs: the pre-step obs
    stored, _, _ = step_targets(obs, next_obs, dones, {"time_outs": time_outs,
                                                       "final_observations": TensorDict({"policy": final}, [3])})
    torch.testing.assert_close(stored, torch.tensor([[10.0], [-2.0], [-3.0]]))  # the env's final obs

    sac = SAC(1, 1, SACConfig(buffer_capacity=8, batch_size=3))
    sac.process_step(obs, torch.zeros(3, 1), torch.ones(3), stored, terminated, truncated)
    batch = {k: v[:3] for k, v in vars(sac.storage).items() if isinstance(v, torch.Tensor)}
    torch.manual_seed(0)
    y = sac.critic_target(batch)
    assert y[0] != 1.0 and y[1] != 1.0  # bootstrapped: r + gamma * (min Q' - alpha log pi) with Q' != 0
    assert y[2] == 1.0  # terminated: r only

    # through the runner: a horizon-5 env with no failures stores only non-terminal rows, and a time-out's next
    # obs is its own (pre-step) observation, never the next episode's first
    sac = SAC(1, 1, SACConfig(buffer_capacity=1000, learning_starts=10**6))
    train_sac(PointMass(num_envs=4, horizon=5), sac.cfg, 10, sac=sac)
    assert sac.storage.size == 40 and sac.storage.terminated[:40].sum() == 0
    time_out_rows = torch.cat([torch.arange(16, 20), torch.arange(36, 40)])
    torch.testing.assert_close(sac.storage.next_obs[time_out_rows], sac.storage.obs[time_out_rows])
    torch.testing.assert_close(sac.storage.next_obs[:16], sac.storage.obs[4:20])  # within an episode: s_{t+1}


def test_replay_ring_wraps():
    buffer = ReplayBuffer(5, obs_dim=1, action_dim=1)

    def add(values):
        x = torch.tensor(values, dtype=torch.float32)
        buffer.add(x[:, None], -x[:, None], x, x[:, None] + 0.5, x > 100)

    add([0, 1, 2])
    assert (buffer.ptr, buffer.size) == (3, 3)
    assert set(buffer.sample(64, torch.Generator().manual_seed(0))["reward"].tolist()) <= {0.0, 1.0, 2.0}
    add([3, 4, 5, 6])  # rows 3, 4, then wraps onto rows 0, 1
    assert (buffer.ptr, buffer.size) == (2, 5)
    assert buffer.obs[:, 0].tolist() == [5, 6, 2, 3, 4]
    assert buffer.action[:, 0].tolist() == [-5, -6, -2, -3, -4] and buffer.next_obs[:, 0].tolist() == [5.5, 6.5, 2.5,
                                                                                                      3.5, 4.5]
    add(list(range(10, 22)))  # 12 rows at once from row 2: the newest 5 (17..21) survive where they would land
    assert (buffer.ptr, buffer.size) == (4, 5)
    assert buffer.reward.tolist() == [18, 19, 20, 21, 17]  # value k sits at row (2 + k - 10) % 5
    batch = buffer.sample(7)
    assert batch["obs"].shape == (7, 1) and torch.equal(batch["next_obs"], batch["obs"] + 0.5)


def test_batches_mix_real_transitions_at_the_configured_ratio():
    config = SACConfig(batch_size=200, learning_starts=0, real_ratio=0.05)
    sac = SAC(1, 1, config)
    n = 50
    sac.process_step(torch.zeros(n, 1), torch.zeros(n, 1), torch.zeros(n), torch.zeros(n, 1),
                     torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool))
    assert sac.sample_batch()["reward"].eq(0).all()  # no real data yet: the replay alone
    real = {"obs": torch.ones(7, 1), "action": torch.ones(7, 1), "reward": torch.full((7,), 3.0),
            "next_obs": torch.ones(7, 1), "terminated": torch.tensor([True] + [False] * 6)}
    sac.add_real(real)
    for _ in range(5):
        batch = sac.sample_batch()
        assert batch["reward"].shape == (200,) and int(batch["reward"].eq(3.0).sum()) == 10  # 5% of 200, exactly
        assert batch["terminated"][:10].sum() <= 10 and batch["obs"][:10].eq(1).all()
    assert math.isfinite(sac.update()["loss/critic"])
    with pytest.raises(SACError, match="`real_ratio` must be"):
        SACConfig(real_ratio=1.0)


def test_sac_improves_return_on_point_mass():
    config = SACConfig(batch_size=256, learning_starts=1000, updates_per_step=2, init_alpha=0.05, log_interval=50)
    sac = SAC(1, 1, config)
    curve = train_sac(PointMass(num_envs=64), config, 250, sac=sac)
    random_return = mean_return(lambda obs: 2.0 * torch.rand(obs.shape[0], 1) - 1.0)
    sac_return = mean_return(lambda obs: sac.act(obs, deterministic=True))
    assert random_return < -12.0  # about -15: the mass random-walks around its start
    assert sac_return > -5.0  # about -2: heads straight for 0
    assert curve[-1]["episode/return"] > curve[0]["episode/return"] + 5.0  # the stochastic policy improved too
    assert {"loss/critic", "loss/actor", "loss/alpha", "q/mean", "alpha"} <= curve[-1].keys()
    assert curve[-1]["alpha"] < config.init_alpha


def test_save_load_round_trip(tmp_path):
    config = SACConfig(hidden_dims=(32, 32), batch_size=32, learning_starts=64, action_scale=2.0, log_interval=2)
    sac = SAC(1, 1, config)
    curve = train_sac(PointMass(num_envs=16), config, 6, out=tmp_path, sac=sac)
    written = [json.loads(line) for line in (tmp_path / "curve.jsonl").read_text().splitlines()]
    assert [r["step"] for r in written] == [2, 4, 6] and written[-1]["loss/critic"] == curve[-1]["loss/critic"]
    policy = load_sac_policy(tmp_path / "policy.pt")
    obs = torch.linspace(-3.0, 3.0, 11)[:, None]
    torch.testing.assert_close(policy(obs), sac.act(obs, deterministic=True))
    assert policy(obs).abs().max() < 2.0  # within action_scale
    assert policy.meta["num_actions"] == 1 and policy.meta["sac"]["hidden_dims"] == [32, 32]
    save_sac_policy(tmp_path / "again.pt", sac, {"note": "x"})
    assert load_sac_policy(tmp_path / "again.pt").meta["note"] == "x"
    from rwmu_rl.behaviour.ppo import PolicyError

    with pytest.raises(PolicyError, match="no such"):  # the one policy-file reader's error
        load_sac_policy(tmp_path / "missing.pt")


def test_config_validation():
    with pytest.raises(SACError, match="`tau` must be"):
        SACConfig(tau=0.0)
    with pytest.raises(SACError, match="`activation` must be"):
        SACConfig(activation="gelu")
    assert math.isclose(SAC(3, 2, SACConfig(buffer_capacity=4)).target_entropy, -2.0)
