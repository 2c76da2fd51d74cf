"""``ingest --workers N``: files decoded in worker processes make the serial ingest's version, byte for byte."""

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
