"""LeRobot round trips: what rwmu writes, lerobot and HF datasets read unchanged."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from rwmu_data.dataset import DONE_KEY, read_frames, write_lerobot
from rwmu_data.profile import load_profile
from tests.factories import make_episode


@pytest.fixture
def written(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    prof = load_profile("anymal_d")
    eps = [make_episode(prof, 60, first_row=0, failed=True), make_episode(prof, 45, first_row=60, domain="real")]
    root = tmp_path / "ds"
    frames = write_lerobot(root, prof, eps, repo_id="rwmu/test")
    return root, prof, eps, frames


def test_lerobot_reads_what_we_write(written):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, prof, eps, frames = written
    assert frames == 105
    ds = LeRobotDataset("rwmu/test", root=root, video_backend="pyav")
    assert len(ds) == 105 and ds.num_episodes == 2 and ds.fps == 50
    assert ds.meta.features["observation.state"]["names"] == prof.features["observation.state"].names
    item = ds[70]  # episode 1, frame 10
    assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == 10
    np.testing.assert_array_equal(item["observation.state"].numpy(), eps[1].data["observation.state"][10])
    np.testing.assert_array_equal(item["action"].numpy(), eps[1].data["action"][10])
    assert float(item["timestamp"]) == pytest.approx(10 / 50)
    assert bool(ds[59][DONE_KEY]) and not bool(ds[58][DONE_KEY])
    assert item["task"] == prof.task


def test_hf_datasets_reads_the_parquet(written):
    import datasets

    root, _, eps, _ = written
    files = sorted(str(p) for p in (root / "data").rglob("*.parquet"))
    hf = datasets.load_dataset("parquet", data_files=files, split="train")
    assert len(hf) == 105
    np.testing.assert_allclose(hf[60]["observation.state"], eps[1].data["observation.state"][0])


def test_read_frames_and_episode_meta(written):
    root, _, eps, _ = written
    fr = read_frames(root)
    assert fr.columns["observation.state"].shape == (105, 45)
    np.testing.assert_array_equal(fr.episode_bounds(), [[0, 60], [60, 105]])
    np.testing.assert_array_equal(fr.columns["observation.state"][:, 0], np.arange(105))  # rows in order
    assert [e["domain"] for e in fr.episodes] == ["sim", "real"]
    back = fr.episode(1)
    np.testing.assert_array_equal(back.data["action"], eps[1].data["action"])
    assert back.meta["domain"] == "real"


def test_fast_path_writes_the_same_parquet_as_lerobots_own(tmp_path, monkeypatch):
    """Skipping lerobot's per-row image embedding changes nothing for state-only data."""
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    prof = load_profile("anymal_d")
    eps = [make_episode(prof, 30, first_row=0), make_episode(prof, 20, first_row=30)]
    write_lerobot(tmp_path / "fast", prof, eps, repo_id="rwmu/a", fast=True)
    write_lerobot(tmp_path / "slow", prof, eps, repo_id="rwmu/a", fast=False)
    for rel in ["data/chunk-000/file-000.parquet"]:
        assert pq.read_table(tmp_path / "fast" / rel).equals(pq.read_table(tmp_path / "slow" / rel))
    for rel in ["meta/info.json", "meta/stats.json"]:
        assert json.loads((tmp_path / "fast" / rel).read_text()) == json.loads((tmp_path / "slow" / rel).read_text())


def test_same_episodes_give_the_same_content_hash_under_any_hash_seed(tmp_path):
    """lerobot orders stats.json's features by a set; we sort them, so a version's hash is reproducible."""
    import os
    import subprocess
    import sys

    script = ("import sys; from pathlib import Path; from rwmu_data.dataset import write_lerobot; "
              "from rwmu_data.catalog import content_hash; from rwmu_data.profile import load_profile; "
              "from tests.factories import make_episode; p = load_profile('anymal_d'); "
              "eps = [make_episode(p, 30, first_row=0, failed=True), make_episode(p, 20, first_row=30)]; "
              "root = Path(sys.argv[1]); write_lerobot(root, p, eps, repo_id='rwmu/h'); print(content_hash(root))")
    hashes = set()
    for seed in ("1", "2", "3"):
        env = os.environ | {"PYTHONHASHSEED": seed, "HF_HOME": str(tmp_path / "hf"), "HF_HUB_OFFLINE": "1"}
        out = subprocess.run([sys.executable, "-c", script, str(tmp_path / f"ds{seed}")], env=env, check=True,
                             capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
        hashes.add(out.stdout.strip().splitlines()[-1])
    assert len(hashes) == 1
