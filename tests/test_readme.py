"""The README's session from logs to a mixture runs as written, right after the two install commands."""

from __future__ import annotations

import glob
import re
import shlex
from pathlib import Path

from cli import data as data_cli

README = Path(__file__).resolve().parents[1] / "README.md"


def session_lines() -> list[str]:
    text = README.read_text()
    block = re.search(r"A session from logs to a mixture.*?```bash\n(.*?)```", text, re.DOTALL)
    assert block, "README: the session block is gone"
    return [line.split("  #")[0].strip() for line in block.group(1).splitlines() if line.strip()]


def test_the_readme_session_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    assert data_cli.main(["demo"]) == 0  # the second half of the two commands: a real anymal_d dataset exists
    lines = session_lines()
    assert lines and all(line.startswith("rwmu-data ") for line in lines)
    for line in lines:
        argv = []
        for arg in shlex.split(line)[1:]:
            argv += sorted(glob.glob(arg)) if "*" in arg else [arg]
        code = data_cli.main(argv)
        out, err = capsys.readouterr()
        assert code == 0, f"`{line}` failed: {err}"
    assert "anymal-mix@v1" in out and "sim 5,000" in out and "real 2,000" in out
    assert "mixed 5,000" in out and "expert 2,000" in out


