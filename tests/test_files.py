"""The one atomic-write helper: a failed write keeps the old file and leaves nothing beside it."""

import json

import pytest

from rwmu_data.files import atomic_write, write_json


def test_a_failed_write_keeps_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "sub" / "report.json"
    write_json(path, {"b": 1, "a": [1, 2]})
    assert path.read_text() == json.dumps({"a": [1, 2], "b": 1}, indent=2)  # sorted keys: stable bytes

    def half_then_crash(tmp):
        tmp.write_text("{\"a\": ")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half_then_crash)
    assert json.loads(path.read_text()) == {"a": [1, 2], "b": 1}
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.json"]
