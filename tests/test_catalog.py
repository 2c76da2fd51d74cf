"""The catalog: versions are immutable, written atomically, carry lineage and validate."""

import json
import os

import numpy as np
import pytest

from rwmu_data.catalog import Catalog, DatasetRef, content_hash, default_catalog
from rwmu_data.errors import CatalogError
from rwmu_data.profile import load_profile
from tests.factories import make_dataset, make_episode


@pytest.fixture
def catalog(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    return Catalog(tmp_path / "catalog")


def test_refs_parse_and_reject_bad_names():
    assert DatasetRef.parse("anymal-real@v3") == DatasetRef("anymal-real", 3)
    assert DatasetRef.parse("anymal-real") == DatasetRef("anymal-real", None)
    for bad in ["Anymal", "a b", "x@3", "x@vv1", "../x", ""]:
        with pytest.raises(CatalogError):
            DatasetRef.parse(bad)


def test_catalog_location_from_env(monkeypatch, tmp_path):
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "c"))
    assert default_catalog() == tmp_path / "c"


def test_versions_count_up_and_are_never_overwritten(catalog):
    a = make_dataset(catalog, "robot", [60, 50])
    first = catalog.path(a)
    before = content_hash(first)
    b = make_dataset(catalog, "robot", [70])
    assert (str(a), str(b)) == ("robot@v1", "robot@v2")
    assert catalog.versions("robot") == [1, 2]
    assert content_hash(first) == before  # v1 untouched
    assert catalog.resolve("robot") == b  # latest
    assert all(not os.access(p, os.W_OK) or os.geteuid() == 0 for p in first.rglob("*") if p.is_file())
    assert oct(next(first.rglob("*.parquet")).stat().st_mode & 0o777) == "0o444"


def test_failed_write_leaves_nothing(catalog):
    prof = load_profile("anymal_d")

    def episodes():
        yield make_episode(prof, 50)
        raise RuntimeError("crash while writing")

    with pytest.raises(RuntimeError):
        catalog.create("robot", prof, episodes(), {"kind": "ingest", "sources": []})
    assert catalog.versions("robot") == []
    assert not (catalog.root / "robot").exists()  # no temporary folder, no empty dataset folder left behind


def test_lineage_and_info(catalog):
    ref = make_dataset(catalog, "robot", [60, 40, 55], domain="real", tiers=["expert", "expert", "random"])
    lin = catalog.lineage(ref)
    assert lin["frames"] == 155 and lin["episodes"] == 3
    assert lin["frames_by_domain"] == {"real": 155}
    assert lin["frames_by_tier"] == {"expert": 100, "random": 55}
    assert lin["profile"]["name"] == "anymal_d" and lin["tool"]["rwmu"]
    assert lin["content_hash"] == content_hash(catalog.path(ref))
    assert catalog.profile(ref).features["observation.state"].dim == 45
    info = catalog.info("robot")
    assert info["ref"] == "robot@v1" and info["frames"] == 155 and info["episodes"] == 3
    assert info["features"]["observation.state"]["shape"] == [45]
    assert len(info["stats"]["observation.state"]["mean"]) == 45
    assert catalog.find(profile="anymal_d", domain="real") == [ref]
    assert catalog.find(domain="sim") == []


def test_validate_finds_tampering(catalog):
    ref = make_dataset(catalog, "robot", [60, 50])
    assert catalog.validate(ref) == []
    stats = catalog.path(ref) / "meta" / "stats.json"
    s = json.loads(stats.read_text())
    s["action"]["mean"][0] += 1.0
    stats.chmod(0o644)
    stats.write_text(json.dumps(s))
    problems = catalog.validate(ref)
    assert any("content hash" in p for p in problems)
    assert any("action: stats mean[0]" in p for p in problems)


def test_unknown_names_and_versions_say_what_exists(catalog):
    make_dataset(catalog, "robot", [50])
    with pytest.raises(CatalogError, match=r"no dataset 'other'.*\['robot'\]"):
        catalog.resolve("other")
    with pytest.raises(CatalogError, match="robot@v7 does not exist.*v1"):
        catalog.resolve("robot@v7")


def test_empty_result_is_an_error_not_a_version(catalog):
    with pytest.raises(CatalogError, match="nothing to write"):
        catalog.create("robot", load_profile("anymal_d"), [], {"kind": "ingest", "sources": []})
    assert catalog.versions("robot") == []
    np.testing.assert_equal(catalog.names(), [])


def test_a_name_with_a_version_in_it_is_refused_and_stray_folders_do_not_break_the_catalog(catalog):
    good = make_dataset(catalog, "robot", [50])
    with pytest.raises(CatalogError, match="no '@'"):
        make_dataset(catalog, "x@v3", [50])
    assert not (catalog.root / "x@v3").exists()
    (catalog.root / "evil@v7" / "v1" / "rwmu").mkdir(parents=True)  # left by an older rwmu
    (catalog.root / "evil@v7" / "v1" / "rwmu" / "lineage.json").write_text("{}")
    assert catalog.names() == ["robot"] and catalog.find() == [good]


def test_a_writer_that_loses_the_race_for_a_version_takes_the_next(catalog, monkeypatch):
    import rwmu_data.catalog as cat_mod

    make_dataset(catalog, "robot", [50])
    real_rename = os.rename

    def racing_rename(src, dst):  # another writer lands v2 between our check and our rename
        if str(dst).endswith("v2") and not os.path.exists(dst):
            other = make_dataset(Catalog(catalog.root), "other", [50])
            real_rename(catalog.path(other), dst)
        return real_rename(src, dst)

    monkeypatch.setattr(cat_mod.os, "rename", racing_rename)
    ref = make_dataset(catalog, "robot", [60])
    assert str(ref) == "robot@v3" and catalog.versions("robot") == [1, 2, 3]
    assert catalog.lineage(ref)["version"] == 3 and catalog.lineage(ref)["frames"] == 60
