"""Training windows: valid starts worked out by hand, gathered values, splits, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rwmu_data.dataset import DONE_KEY, Episode, Frames, write_lerobot
from rwmu_data.errors import RwmuError
from rwmu_data.profile import load_profile
from rwmu_data.windows import WindowConfig, WindowError, WindowSampler, split_episodes, valid_starts

CFG = WindowConfig(history=32, forecast=8, batch_size=256)  # windows of 40 frames


def make_frames(lengths, done_rows=()) -> Frames:
    """Frames whose values name their row: state[i] = i, action[i] = -i."""
    n = sum(lengths)
    rows = np.arange(n, dtype=np.float32)
    done = np.zeros(n, dtype=bool)
    done[list(done_rows)] = True
    cols = {
        "observation.state": np.repeat(rows[:, None], 45, axis=1),
        "action": np.repeat(-rows[:, None], 12, axis=1),
        DONE_KEY: done,
        "episode_index": np.repeat(np.arange(len(lengths)), lengths).astype(np.int64),
        "frame_index": np.concatenate([np.arange(m) for m in lengths]).astype(np.int64),
    }
    return Frames(columns=cols, episodes=[{"episode_index": i, "length": m} for i, m in enumerate(lengths)])


def starts_of(sampler: WindowSampler) -> list[int]:
    return sampler.starts.tolist()


def test_starts_by_episode_length():
    # Episodes of 45, 39, 50 frames occupy rows [0, 45), [45, 84), [84, 134). A 40-frame window
    # starting at s needs s + 40 <= end: episode 0 -> s in 0..5 (6), episode 1 (39 < 40) -> none,
    # episode 2 -> s in 84..94 (11). 6 + 0 + 11 = 17.
    sampler = WindowSampler(make_frames([45, 39, 50]), CFG)
    assert sampler.num_windows == 17
    assert starts_of(sampler) == list(range(6)) + list(range(84, 95))


def test_done_excludes_windows_holding_it_before_their_last_row():
    # One episode of 50 frames: starts 0..10 without dones. A done at row 45 lies in window
    # [s, s + 40) before its last row s + 39 when s <= 45 <= s + 38, i.e. s in 7..45: starts 7..10 go.
    # s = 6 ends exactly at row 45 (the failure as the last forecast frame) and stays.
    sampler = WindowSampler(make_frames([50], done_rows=[45]), CFG)
    assert starts_of(sampler) == list(range(7))


def test_failure_at_episode_end_keeps_every_window():
    # A 45-frame episode that ends in a failure (done at its last row 44): 44 is inside windows
    # 0..5 only as s = 5's last row, so all 6 starts stay, and s = 5's last done is True.
    sampler = WindowSampler(make_frames([45, 45], done_rows=[44]), CFG)
    assert starts_of(sampler) == list(range(6)) + list(range(45, 51))
    batch = sampler.sample(2000)
    last_done = batch[DONE_KEY][:, -1]
    assert torch.equal(last_done, batch["start"] == 5)
    assert not batch[DONE_KEY][:, :-1].any()


@pytest.mark.parametrize("seed", range(5))
def test_valid_starts_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    lengths = rng.integers(1, 30, size=12).tolist()
    frames = make_frames(lengths, done_rows=np.flatnonzero(rng.random(sum(lengths)) < 0.05))
    length = int(rng.integers(1, 12))
    done, ep = frames.columns[DONE_KEY], frames.columns["episode_index"]
    expected = [s for s in range(len(done) - length + 1)
                if len(set(ep[s:s + length])) == 1 and not done[s:s + length - 1].any()]
    assert valid_starts(frames.episode_bounds(), done, length).tolist() == expected


def test_windows_hold_their_source_rows():
    frames = make_frames([45, 39, 50], done_rows=[120])
    sampler = WindowSampler(frames, CFG)
    batch = sampler.sample()
    rows = batch["start"][:, None] + torch.arange(40)  # (256, 40)
    assert batch["observation.state"].shape == (256, 40, 45)
    assert batch["action"].shape == (256, 40, 12)
    assert batch[DONE_KEY].shape == (256, 40) and batch[DONE_KEY].dtype == torch.bool
    assert batch["start"].dtype == torch.int64
    assert torch.equal(batch["observation.state"], rows[..., None].float().expand(-1, -1, 45))
    assert torch.equal(batch["action"], -rows[..., None].float().expand(-1, -1, 12))
    assert torch.equal(batch[DONE_KEY], torch.from_numpy(frames.columns[DONE_KEY])[rows])
    episode = torch.from_numpy(frames.columns["episode_index"])[rows]
    assert (episode == episode[:, :1]).all()  # never two episodes in one window


def test_draws_are_uniform_over_valid_starts():
    sampler = WindowSampler(make_frames([45, 39, 50]), CFG)
    counts = torch.bincount(sampler.sample(34_000)["start"], minlength=134)
    valid = torch.tensor(list(range(6)) + list(range(84, 95)))
    assert counts.sum() == counts[valid].sum()  # nothing drawn outside the 17 valid starts
    # 34,000 / 17 = 2,000 per start, standard deviation about sqrt(2000) = 45; 20% is > 8 sigma.
    assert ((counts[valid] - 2000).abs() < 400).all()


def test_same_seed_same_batches():
    frames = make_frames([45, 39, 50])
    a, b = WindowSampler(frames, CFG), WindowSampler(frames, CFG)
    for _ in range(3):
        assert torch.equal(a.sample()["start"], b.sample()["start"])
    other = WindowSampler(frames, WindowConfig(history=32, forecast=8, seed=1))
    assert not torch.equal(other.sample(256)["start"], WindowSampler(frames, CFG).sample()["start"])
    g1, g2 = torch.Generator().manual_seed(7), torch.Generator().manual_seed(7)
    assert torch.equal(a.sample(64, generator=g1)["start"], b.sample(64, generator=g2)["start"])


def test_episode_subset_and_split():
    frames = make_frames([45, 39, 50])
    only_last = WindowSampler(frames, CFG, episodes=[2])
    assert starts_of(only_last) == list(range(84, 95))
    assert only_last.episodes == [2]
    first = only_last.subset([0])
    assert starts_of(first) == list(range(6))
    assert first.data["observation.state"] is only_last.data["observation.state"]  # shared, not copied
    assert set(first.sample()["start"].tolist()) <= set(range(6))

    train, val = split_episodes(10, 0.2, seed=3)
    assert len(val) == 2 and len(train) == 8 and sorted(train + val) == list(range(10))
    assert (train, val) == split_episodes(10, 0.2, seed=3)
    assert split_episodes(10, 0.0) == (list(range(10)), [])
    assert len(split_episodes(3, 0.01)[1]) == 1  # a positive fraction holds out at least one episode


def test_keys_restrict_the_batch():
    sampler = WindowSampler(make_frames([45]), WindowConfig(keys=("action",), batch_size=4))
    assert sorted(sampler.sample()) == ["action", DONE_KEY, "start"]


def test_no_window_fits_says_why():
    with pytest.raises(WindowError, match=r"40 frames \(history 32 \+ forecast 8\).*\[39, 20\].*lower `history`"):
        WindowSampler(make_frames([39, 20]), CFG)
    # Long enough, but a done every 30 rows leaves no 40-frame window free of failures.
    with pytest.raises(WindowError, match="longest 100"):
        WindowSampler(make_frames([100], done_rows=range(0, 100, 30)), CFG)
    with pytest.raises(WindowError, match="no window"):
        WindowSampler(make_frames([45, 39, 50]), CFG, episodes=[1])
    assert issubclass(WindowError, RwmuError)


def test_bad_requests():
    frames = make_frames([45, 39, 50])
    with pytest.raises(WindowError, match=r"episodes \[7\] are not in the dataset"):
        WindowSampler(frames, CFG, episodes=[0, 7])
    with pytest.raises(WindowError, match="observation.privileged"):
        WindowSampler(frames, WindowConfig(keys=("observation.privileged",)))
    with pytest.raises(WindowError, match="`history` must be an integer >= 1, got 0"):
        WindowConfig(history=0)
    with pytest.raises(WindowError, match="`keys` must name float features"):
        WindowConfig(keys=(DONE_KEY,))
    with pytest.raises(WindowError, match="cannot hold out"):
        split_episodes(1, 0.5)


def test_from_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    profile = load_profile("anymal_d")
    rng = np.random.default_rng(0)
    episodes = []
    for n, fails in ((45, False), (41, True)):
        data = {k: rng.standard_normal((n, f.dim)).astype(np.float32) for k, f in profile.features.items()}
        data[DONE_KEY] = np.zeros(n, dtype=bool)
        data[DONE_KEY][-1] = fails
        episodes.append(Episode(data=data))
    root = tmp_path / "ds"
    write_lerobot(root, profile, episodes, repo_id="local/windows")

    sampler = WindowSampler.from_dataset(root, CFG)
    # Rows [0, 45) and [45, 86): starts 0..5 and 45..46 (the second's failure is its last frame).
    assert starts_of(sampler) == list(range(6)) + [45, 46]
    assert sampler.keys == list(profile.features)
    batch = sampler.sample(32)
    for b, s in enumerate(batch["start"].tolist()):
        ep, lo = (0, s) if s < 45 else (1, s - 45)
        for k in profile.features:
            assert np.array_equal(batch[k][b].numpy(), episodes[ep].data[k][lo:lo + 40])
        assert batch[DONE_KEY][b].tolist() == episodes[ep].data[DONE_KEY][lo:lo + 40].tolist()


def test_failure_fraction_draws_windows_that_end_on_a_failure():
    frames = make_frames([30, 30, 30], done_rows=[59])  # episode 1 ends on a failure
    sampler = WindowSampler(frames, WindowConfig(history=4, forecast=2, batch_size=200, failure_fraction=0.25))
    assert sampler.failure_starts.tolist() == [30 + 30 - 6]  # the one window whose last frame is the failure
    batch = sampler.sample()
    assert int(batch["next.done"][:, -1].sum()) >= 50  # 50 drawn on purpose, plus any uniform hit
    assert not batch["next.done"][:, :-1].any()
    uniform = WindowSampler(frames, WindowConfig(history=4, forecast=2, batch_size=200))
    assert int(uniform.sample()["next.done"].sum()) < 50
    with pytest.raises(WindowError, match="failure_fraction"):
        WindowConfig(failure_fraction=1.0)
