"""The policy checkpoint file and its loader registry (rwmu_rl.policy_io)."""

import importlib

import pytest
import torch

from rwmu_rl.errors import PolicyError
from rwmu_rl.policy_io import (
    POLICY_LOADERS,
    load_policy,
    parse_random_spec,
    read_policy_file,
    register_policy_loader,
    save_policy,
)


def test_every_named_loader_imports_as_a_callable():
    """The ``module:function`` names are only imported when a checkpoint needs them: check each one here."""
    for algorithm, loader in POLICY_LOADERS.items():
        module, _, name = loader.partition(":")
        assert callable(getattr(importlib.import_module(module), name)), algorithm


def test_load_policy_dispatches_on_the_algorithm_of_the_meta(tmp_path, monkeypatch):
    """A registered loader gets the checked file; an algorithm without a loader or PPO settings is refused."""
    actor = torch.nn.Linear(3, 2)
    save_policy(tmp_path / "mine.pt", actor, {"algorithm": "mine", "obs_dim": 3, "num_actions": 2})
    blob, meta = read_policy_file(tmp_path / "mine.pt")
    assert meta == {"algorithm": "mine", "obs_dim": 3, "num_actions": 2}
    assert torch.equal(blob["actor"]["weight"], actor.weight.detach())
    with pytest.raises(PolicyError, match="no loader for policies of algorithm 'mine'; known: PPO"):
        load_policy(tmp_path / "mine.pt")

    def load_mine(path, blob, meta, device):
        module = torch.nn.Linear(meta["obs_dim"], meta["num_actions"])
        module.load_state_dict(blob["actor"])
        module.meta = meta
        return module

    monkeypatch.setitem(POLICY_LOADERS, "mine", "unused:placeholder")  # the registry is restored after the test
    register_policy_loader("mine", load_mine)
    policy = load_policy(tmp_path / "mine.pt")
    assert policy.meta["algorithm"] == "mine" and torch.equal(policy.weight, actor.weight)


def test_random_spec_parses_to_std_and_task():
    assert parse_random_spec("random:1.0") == (1.0, None)
    assert parse_random_spec("random:0.5:g1-velocity") == (0.5, "g1-velocity")
    for bad in ("random:", "random:-1", "random:x", "random:1:a:b"):
        with pytest.raises(PolicyError, match="write random:STD"):
            parse_random_spec(bad)
    policy = load_policy("random:0.5:g1-velocity")
    assert policy.meta["task"] == "g1-velocity" and policy.meta["std"] == 0.5
