"""Shared fixtures: every test runs offline, with Hugging Face and LeRobot caches in its own tmp dir."""

from __future__ import annotations

import pytest
import torch

from rwmu_data.profile import Profile, load_profile


@pytest.fixture(autouse=True)
def _offline_hf_home(tmp_path_factory, monkeypatch):
    """No test reads or writes the user's caches or reaches the Hub."""
    home = tmp_path_factory.mktemp("hf_home")
    monkeypatch.setenv("HF_HOME", str(home))
    monkeypatch.setenv("HF_LEROBOT_HOME", str(home / "lerobot"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")


@pytest.fixture(scope="session")
def anymal() -> Profile:
    """The shipped ``anymal_d`` profile (frozen; safe to share)."""
    return load_profile("anymal_d")


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for the module: small tensors gain nothing from two, and CI shares its cores."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A user's shell for CLI tests: its own catalog and HF home, the working directory a fresh tmp dir."""
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.chdir(tmp_path)
    return tmp_path
