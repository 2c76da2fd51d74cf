"""The imagination's builder and its terms: each config choice is one term, and the loop only runs the lists."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from rwmu_data.profile import load_profile
from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv, ImaginationError, build_imagination
from rwmu_rl.imagination.predict import HeadTrajectories, SharedTrajectory, make_predictor
from rwmu_rl.imagination.tasks import imagined_task
from rwmu_rl.imagination.terms import (
    AnyHeadRules,
    AnyHeadTermination,
    BehaviourReward,
    Horizon,
    NonFinite,
    Push,
    RawPenalty,
    RelativePenalty,
    RestartEvery,
    StepContext,
    TaskRules,
    TerminationHead,
    UniformObsNoise,
    make_terms,
    relative_to_reference,
)
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from tests.rl.test_imagination import make_config, world  # noqa: F401  (the module's fixture)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def scorer(task, robot: str, n: int = 4):
    return imagined_task(task, load_profile(robot), n, torch.Generator().manual_seed(0), torch.device("cpu"))


def config(**overrides) -> ImaginationConfig:
    return ImaginationConfig(world_model="wm.pt", dataset="tiny@v1", **overrides)


def kinds(terms: list) -> list[type]:
    return [type(t) for t in terms]


def test_the_papers_imagination_has_only_the_core_terms():
    terms = make_terms(config(), scorer(VelocityTaskConfig.anymal_d(), "anymal_d"), behaviour=None,
                       penalty_model=False, device=torch.device("cpu"))
    assert kinds(terms.penalty) == [RawPenalty] and kinds(terms.exits) == [TerminationHead, NonFinite]
    assert kinds(terms.time_outs) == [Horizon]
    assert terms.reward == terms.obs_noise == terms.events == terms.pricing == []
    assert isinstance(make_predictor("random_per_env", "mean"), SharedTrajectory)
    assert isinstance(make_predictor("head_trajectories", "sample"), HeadTrajectories)


def test_each_departure_is_one_registered_term():
    c = config(head_mode="head_trajectories", fall_rule="any_head", exits="head_and_rules", restart_every=5,
               obs_noise=1.0, obs_noise_form="uniform", push_interval=(2, 3))
    terms = make_terms(c, scorer(VelocityTaskConfig.anymal_d(), "anymal_d"), behaviour=torch.nn.Identity(),
                       penalty_model=True, device=torch.device("cpu"))
    assert kinds(terms.exits) == [TerminationHead, AnyHeadTermination, AnyHeadRules, NonFinite, TaskRules]
    assert kinds(terms.reward) == [BehaviourReward] and kinds(terms.time_outs) == [Horizon, RestartEvery]
    assert kinds(terms.obs_noise) == [UniformObsNoise] and kinds(terms.events) == [Push] and len(terms.pricing) == 1
    relative_to_reference(terms)
    assert kinds(terms.penalty) == [RelativePenalty]


def test_the_arm_refuses_the_legged_robots_departures():
    arm = scorer(ReachTaskConfig(), "franka_reach")
    for c, field in ((config(push_interval=(2, 3)), "push_interval"),
                     (config(obs_noise=1.0, obs_noise_form="uniform"), "obs_noise_form")):
        with pytest.raises(ImaginationError, match=field):
            make_terms(c, arm, behaviour=None, penalty_model=False, device=torch.device("cpu"))


def test_exit_and_time_out_terms_by_hand():
    env = SimpleNamespace(cfg=config(termination_threshold=0.5, restart_every=3), num_envs=3,
                          device=torch.device("cpu"), episode_length_buf=torch.tensor([1, 9, 10]),
                          max_episode_length=10, steps_since_restart=3)
    # Followed heads' termination 0.2, 0.6, 0.4; head 1 of env 0 fires (0.7) where the env follows another.
    head_termination = torch.tensor([[0.2, 0.6, 0.4], [0.7, 0.1, 0.3]])
    ctx = StepContext(obs=torch.zeros(3, 1), pred={"termination": torch.tensor([0.2, 0.6, 0.4]),
                                                   "head_termination": head_termination},
                      next_state=torch.zeros(3, 1), contacts=None, finite=torch.tensor([True, True, False]),
                      epistemic=torch.zeros(3), failed=torch.tensor([False, False, True]))
    assert TerminationHead()(env, ctx).tolist() == [False, True, False]
    assert AnyHeadTermination()(env, ctx).tolist() == [True, True, False]
    assert NonFinite()(env, ctx).tolist() == [False, False, True] and TaskRules()(env, ctx).tolist() == [False] * 2 + [True]
    assert Horizon()(env).tolist() == [False, False, True]  # lengths 1, 9, 10 against a horizon of 10
    assert RestartEvery()(env).tolist() == [True] * 3 and env.steps_since_restart == 0  # 3 >= 3: all restart
    env.steps_since_restart = 2
    assert RestartEvery()(env).tolist() == [False] * 3 and env.steps_since_restart == 2


def test_builder_parts_reused_through_the_keyword_overrides_give_the_same_imagination(world):  # noqa: F811
    c = make_config(world, head_mode="head_trajectories", push_interval=(2, 4))
    parts = build_imagination(c)
    assert parts.histories.state.shape[1] == 45 and parts.model_lineage["dataset"] == world["ref"]
    assert c.task is not None and c.action_scale == 0.5  # filled in from the registry, for the stored config
    a = ImaginationEnv(make_config(world, head_mode="head_trajectories", push_interval=(2, 4)))
    b = ImaginationEnv(c, model=parts.model, histories=parts.histories, profile=parts.profile)
    actions = 0.3 * torch.randn(4, 16, 12, generator=torch.Generator().manual_seed(1))
    for t in range(4):
        oa, ra, da, _ = a.step(actions[t])
        ob, rb, db, _ = b.step(actions[t])
        torch.testing.assert_close(oa["policy"], ob["policy"], rtol=0, atol=0)
        torch.testing.assert_close(ra, rb, rtol=0, atol=0)
        assert torch.equal(da, db) and torch.equal(a.push_timer, b.push_timer)
