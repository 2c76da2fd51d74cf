"""LeRobot interplay: rwmu's episode columns in lerobot's own tables, and datasets edited by lerobot's tools
coming back into the catalog."""

import json
import shutil

import numpy as np
import pytest

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, EPISODES_FILE, read_episode_meta, read_frames
from rwmu_data.errors import IngestError
from rwmu_data.ingest_lerobot import ingest_lerobot
from rwmu_data.profile import load_profile
from tests.factories import make_dataset


@pytest.fixture
def catalog(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    return Catalog(tmp_path / "catalog")


def lerobot(root, repo="rwmu/x"):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo, root=root, video_backend="pyav")


def writable_copy(src, dst):
    """Catalog versions are read-only; lerobot's tools write into their output only, but copy to be safe."""
    shutil.copytree(src, dst)
    for p in [dst, *dst.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


def test_lerobot_episode_table_carries_domain_tier_source_and_outcome(catalog):
    ref = make_dataset(catalog, "tagged", [60, 55, 70], domain="real", tiers=["expert", "random", "expert"],
                       failed=[False, True, False])
    ds = lerobot(catalog.path(ref))
    table = ds.meta.episodes
    assert table["rwmu_domain"] == ["real"] * 3 and table["rwmu_tier"] == ["expert", "random", "expert"]
    assert table["rwmu_source"] == ["ep0.mcap", "ep60.mcap", "ep115.mcap"]
    assert len(ds) == 185 and bool(ds[114][DONE_KEY])  # lerobot still reads every frame
    # A LeRobot user filters on them with lerobot's own API.
    expert = ds.meta.filter_episodes(lambda e: e["rwmu_tier"] == "expert")
    assert expert == [0, 2]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # the README's snippet

    assert len(LeRobotDataset("rwmu/x", root=ds.root, episodes=expert, video_backend="pyav")) == 130


def test_a_merged_dataset_comes_back_with_its_domains_and_failures(catalog, tmp_path):
    from lerobot.datasets.dataset_tools import merge_datasets

    sim = make_dataset(catalog, "sim", [60, 52], domain="sim", tiers=["mixed", "mixed"], failed=[True, False])
    real = make_dataset(catalog, "real", [64], domain="real", tiers=["expert"])
    merge_datasets([lerobot(catalog.path(sim), "rwmu/sim"), lerobot(catalog.path(real), "rwmu/real")],
                   output_repo_id="rwmu/merged", output_dir=tmp_path / "merged")
    assert not (tmp_path / "merged" / EPISODES_FILE).exists()  # lerobot drops rwmu's sidecar ...
    ref, rep = ingest_lerobot(tmp_path / "merged", load_profile("anymal_d"), name="merged", catalog=catalog)
    assert rep.metadata_from == "columns" and (rep.episodes, rep.frames, rep.failures) == (3, 176, 1)
    back = read_frames(catalog.path(ref))  # ... but its episode table kept what the catalog needs
    assert [e["domain"] for e in back.episodes] == ["sim", "sim", "real"]
    assert [e["tier"] for e in back.episodes] == ["mixed", "mixed", "expert"]
    src = [read_frames(catalog.path(r)) for r in (sim, real)]
    for key in ("observation.state", "action"):
        np.testing.assert_array_equal(back.columns[key], np.concatenate([f.columns[key] for f in src]))
    np.testing.assert_array_equal(np.flatnonzero(back.columns[DONE_KEY]), [59])
    assert catalog.lineage(ref)["frames_by_domain"] == {"real": 64, "sim": 112}


def test_after_delete_episodes_the_domain_must_be_given(catalog, tmp_path):
    from lerobot.datasets.dataset_tools import delete_episodes

    ref = make_dataset(catalog, "three", [60, 58, 61], domain="real", failed=[False, True, False])
    delete_episodes(lerobot(catalog.path(ref)), [0], output_dir=tmp_path / "cut", repo_id="rwmu/cut")
    assert read_episode_meta(tmp_path / "cut")[0].keys() == {"episode_index", "length"}  # columns are gone
    profile = load_profile("anymal_d")
    with pytest.raises(IngestError, match="--domain"):
        ingest_lerobot(tmp_path / "cut", profile, name="cut", catalog=catalog)
    new, rep = ingest_lerobot(tmp_path / "cut", profile, name="cut", catalog=catalog, domain="real", tier="expert")
    assert rep.metadata_from == "arguments" and (rep.episodes, rep.frames, rep.failures) == (2, 119, 1)
    back, orig = read_frames(catalog.path(new)), read_frames(catalog.path(ref))
    np.testing.assert_array_equal(back.columns["observation.state"], orig.columns["observation.state"][60:])
    assert [e["tier"] for e in back.episodes] == ["expert", "expert"]
    assert [e["outcome"] for e in back.episodes] == ["failure", "end"]


def test_features_that_do_not_fit_the_profile_are_named(catalog, tmp_path):
    ref = make_dataset(catalog, "src", [60], domain="sim")
    root = writable_copy(catalog.path(ref), tmp_path / "src")
    profile = load_profile("anymal_d")
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    with pytest.raises(IngestError, match="'observation.state' is float32 \\(45,\\).*needs float32 or float64 \\(21,\\)"):
        ingest_lerobot(root, load_profile("franka_reach"), name="x", catalog=catalog)
    info_path.write_text(json.dumps(info | {"fps": 30}))
    with pytest.raises(IngestError, match="fps 30, profile anymal_d is 50 Hz"):
        ingest_lerobot(root, profile, name="x", catalog=catalog)
    info["features"]["observation.joints"] = info["features"].pop("observation.state")
    info_path.write_text(json.dumps(info))
    with pytest.raises(IngestError, match="no feature 'observation.state'.*--rename SOURCE=observation.state"):
        ingest_lerobot(root, profile, name="x", catalog=catalog)
    with pytest.raises(IngestError, match="--rename nope=observation.state: no feature 'nope'"):
        ingest_lerobot(root, profile, name="x", catalog=catalog, rename={"nope": "observation.state"})
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    with pytest.raises(IngestError, match="v2.1.*convert"):
        ingest_lerobot(root, profile, name="x", catalog=catalog)
    with pytest.raises(IngestError, match="no meta/info.json"):
        ingest_lerobot(tmp_path, profile, name="x", catalog=catalog)


def test_ingest_lerobot_cli(catalog, tmp_path, capsys):
    from cli.data import main

    ref = make_dataset(catalog, "cli-src", [60, 20], domain="sim")
    assert main(["ingest", "lerobot", str(catalog.path(ref)), "--profile", "anymal_d", "--name", "again",
                 "--catalog", str(catalog.root)]) == 0
    out = capsys.readouterr().out
    assert "created again@v1: 60 frames in 1 episode(s) (0 failed)" in out and "dropped 1 episode(s) under 50" in out


def test_lerobot_dataset_viz_records_a_dataset_with_rwmu_columns(catalog, tmp_path):
    import os
    import subprocess
    import sys

    ref = make_dataset(catalog, "viz", [60], domain="real", tiers=["expert"])
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-m", "lerobot.scripts.lerobot_dataset_viz", "--repo-id", "rwmu/viz",
                          "--root", str(catalog.path(ref)), "--episode-index", "0", "--save", "1",
                          "--output-dir", str(tmp_path / "viz"), "--num-workers", "0"],
                         check=False, capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert [p.suffix for p in (tmp_path / "viz").iterdir()] == [".rrd"]
