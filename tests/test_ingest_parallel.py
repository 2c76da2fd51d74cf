"""``ingest --workers N``: files decoded in worker processes make the serial ingest's version, byte for byte."""

import numpy as np
import pytest

from cli import data
from rwmu_data.catalog import Catalog
from rwmu_data.demo import DemoLogConfig, write_demo_log
from rwmu_data.errors import IngestError
from rwmu_data.ingest import ingest_logs


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Five distinct logs of both habits: more files than 2 x workers, so the pool refills as files finish."""
    root = tmp_path_factory.mktemp("logs")
    return [write_demo_log(root / f"log{i}.mcap", "anymal_d",
                           DemoLogConfig(duration_s=1.5 + 0.5 * i, habits=("sim", "real")[i % 2], seed=i))
            for i in range(5)]


def test_two_workers_make_the_serial_version(tmp_path, anymal, logs):
    catalog = Catalog(tmp_path / "catalog")
    seen = []
    serial, serial_reports = ingest_logs(logs, anymal, domain="sim", name="serial", catalog=catalog)
    parallel, parallel_reports = ingest_logs(logs, anymal, domain="sim", name="parallel", catalog=catalog,
                                             workers=2, on_file=lambda rep: seen.append(rep.file))
    a, b = catalog.lineage(serial), catalog.lineage(parallel)
    assert a["content_hash"] == b["content_hash"]
    assert a["sources"] == b["sources"]  # the same files, reports and order
    assert seen == [p.name for p in logs]  # progress lines in the order the files were given
    assert [r.frames for r in serial_reports] == [r.frames for r in parallel_reports]
    assert sum(r.frames for r in serial_reports) == a["frames"] > 0


def test_a_bad_file_in_a_worker_is_the_serial_error_and_writes_nothing(tmp_path, anymal, logs):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    catalog = Catalog(tmp_path / "catalog")
    with pytest.raises(IngestError) as serial:
        ingest_logs([*logs[:2], junk, *logs[2:]], anymal, domain="sim", name="x", catalog=catalog)
    with pytest.raises(IngestError) as parallel:
        ingest_logs([*logs[:2], junk, *logs[2:]], anymal, domain="sim", name="x", catalog=catalog, workers=2)
    assert str(parallel.value) == str(serial.value) and "junk.mcap" in str(parallel.value)
    assert not (tmp_path / "catalog" / "x").exists() or not any((tmp_path / "catalog" / "x").glob("v*"))


def test_cli_workers_option(env, capsys, logs):
    code = data.main(["ingest", "mcap", *map(str, logs), "--profile", "anymal_d", "--domain", "real", "--name", "w",
                      "--workers", "2"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "created w@v1" in out.out and out.out.index("log0.mcap") < out.out.index("log4.mcap")
    with pytest.raises(SystemExit) as bad:
        data.main(["ingest", "mcap", str(logs[0]), "--profile", "anymal_d", "--domain", "real", "--name", "w",
                   "--workers", "0"])
    assert bad.value.code == 2
    assert "--workers: must be a whole number >= 1" in capsys.readouterr().err


def test_no_ray_cluster_to_join_is_one_line(tmp_path, anymal, logs, monkeypatch):
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray cluster is already connected in this process")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(IngestError, match="--ray auto: cannot start or reach the Ray cluster"):
        ingest_logs(logs, anymal, domain="real", name="x", catalog=Catalog(tmp_path / "catalog"), ray_address="auto")
    assert not (tmp_path / "catalog" / "x").exists()


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray cluster of 2 CPUs for the module's Ray tests (starting one takes seconds)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_ray_tasks_make_the_serial_version(tmp_path, anymal, logs, ray_cluster):
    catalog = Catalog(tmp_path / "catalog")
    serial, _ = ingest_logs(logs, anymal, domain="real", name="serial", catalog=catalog)
    on_ray, _ = ingest_logs(logs, anymal, domain="real", name="ray", catalog=catalog, ray_address="auto")
    a, b = catalog.lineage(serial), catalog.lineage(on_ray)
    assert a["content_hash"] == b["content_hash"] and a["sources"] == b["sources"]


def _killing_read(marker_dir: str, always: bool):
    """A read_log that kills its own worker process on log2 (once, or every time), as a lost node would."""
    def read(path, profile, config):
        import os
        from pathlib import Path

        from rwmu_data.ingest import read_log
        marker = Path(marker_dir) / "killed"
        if Path(path).name == "log2.mcap" and (always or not marker.exists()):
            marker.touch()
            os._exit(9)
        return read_log(path, profile, config)
    return read


def test_a_killed_ray_worker_is_retried_and_the_version_is_unchanged(tmp_path, anymal, logs, ray_cluster):
    from rwmu_data.ingest import read_log
    from rwmu_data.ingest_ray import read_logs_on_ray

    got = list(read_logs_on_ray(logs, anymal, None, address="auto", read=_killing_read(str(tmp_path), False)))
    assert (tmp_path / "killed").exists()  # the worker did die once
    want = [read_log(p, anymal, None) for p in logs]
    assert [rep.sha256 for _, rep in got] == [rep.sha256 for _, rep in want]
    for (eps, _), (ref_eps, _) in zip(got, want):
        assert len(eps) == len(ref_eps)
        for ep, ref in zip(eps, ref_eps):
            assert ep.data.keys() == ref.data.keys()
            assert all(np.array_equal(ep.data[k], ref.data[k]) for k in ep.data)


def test_a_worker_killed_past_its_retries_leaves_no_version(tmp_path, anymal, logs, ray_cluster, monkeypatch):
    from rwmu_data import ingest_ray

    real = ingest_ray.read_logs_on_ray
    monkeypatch.setattr(ingest_ray, "read_logs_on_ray",
                        lambda *a, **k: real(*a, **{**k, "retries": 1, "read": _killing_read(str(tmp_path), True)}))
    catalog = Catalog(tmp_path / "catalog")
    with pytest.raises(IngestError, match=r"log2\.mcap: the Ray task decoding it failed .* nothing was written"):
        ingest_logs(logs, anymal, domain="real", name="lost", catalog=catalog, ray_address="auto")
    assert not (tmp_path / "catalog" / "lost").exists()
    assert catalog.versions("lost") == []


def _dies_on_log2(path, profile, config):
    """A read_log whose worker process dies on log2, as one killed by the OOM killer would (spawned workers
    import it from this module)."""
    import os
    from pathlib import Path

    from rwmu_data.ingest import read_log
    if Path(path).name == "log2.mcap":
        os._exit(9)
    return read_log(path, profile, config)


def test_a_killed_local_worker_is_one_ingest_error(tmp_path, anymal, logs):
    from rwmu_data import ingest

    with pytest.raises(IngestError, match=r"a worker process died .* nothing was written"):
        list(ingest._read_logs(list(logs), anymal, ingest.IngestConfig(), 2, read=_dies_on_log2))
