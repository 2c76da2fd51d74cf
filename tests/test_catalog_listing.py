"""The catalog listing: one row per version, a damaged one reported beside the healthy ones."""

import pytest

from rwmu_data.catalog import Catalog
from rwmu_data.catalog_listing import list_versions
from tests.factories import make_dataset


@pytest.fixture
def catalog(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    return Catalog(tmp_path / "catalog")


def test_an_empty_catalog_lists_nothing(catalog):
    assert list_versions(catalog) == []


def test_rows_per_version_and_a_damaged_one_has_only_its_problems(catalog):
    make_dataset(catalog, "robot", [60, 50], domain="real", tiers=["expert", "random"])
    make_dataset(catalog, "robot", [70])
    bad = make_dataset(catalog, "arm", [60])
    info = catalog.path(bad) / "meta" / "info.json"
    info.chmod(0o644)
    info.unlink()
    rows = list_versions(catalog)
    assert [r["dataset"] for r in rows] == ["arm@v1", "robot@v1", "robot@v2"]  # names sorted, versions ascending
    assert rows[0] == {"dataset": "arm@v1", "problems": ["meta/info.json is missing"]}
    first = rows[1]
    lin = catalog.lineage("robot@v1")
    assert first == {"dataset": "robot@v1", "profile": "anymal_d", "kind": "ingest", "episodes": 2, "frames": 110,
                     "frames_by_domain": {"real": 110}, "frames_by_tier": {"expert": 60, "random": 50},
                     "content_hash": lin["content_hash"], "created": lin["created"],
                     "path": str(catalog.path("robot@v1")), "problems": []}
    assert rows[2]["frames_by_domain"] == {"sim": 70}
