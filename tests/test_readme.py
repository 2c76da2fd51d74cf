"""The README's quick start runs as written, right after the two install commands, and its links resolve."""

from __future__ import annotations

import glob
import importlib
import json
import re
import shlex
from pathlib import Path

from cli import data as data_cli

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CONSOLE = {"rwmu-data": "cli.data", "rwmu-train": "cli.train", "rwmu-eval": "cli.eval", "rwmu-viz": "cli.viz"}


def quick_start_lines() -> list[str]:
    block = re.search(r"## Quick start.*?```bash\n(.*?)```", README.read_text(), re.DOTALL)
    assert block, "README: the quick start block is gone"
    return [line.split("  #")[0].strip() for line in block.group(1).splitlines() if line.strip()]


def test_the_readme_quick_start_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    assert data_cli.main(["demo"]) == 0  # the second install command: a second real anymal_d dataset exists
    lines = quick_start_lines()
    assert [line.split()[0] for line in lines if line.split()[0] not in CONSOLE] == []
    outputs = {}
    for line in lines:
        words = shlex.split(line)
        argv = []
        for arg in words[1:]:
            argv += sorted(glob.glob(arg)) if "*" in arg else [arg]
        code = importlib.import_module(CONSOLE[words[0]]).main(argv)
        out, err = capsys.readouterr()
        assert code in (0, None), f"`{line}` failed: {err}"
        outputs[" ".join(words[:2])] = out
    info = outputs["rwmu-data info"]
    assert "anymal-mix@v1" in info and "sim 5,000" in info and "real 2,000" in info
    assert "mixed 5,000" in info and "expert 2,000" in info
    score = json.loads((tmp_path / "runs/mopo-ppo/policy.real.score.json").read_text())
    assert score["domain"] == "real" and score["episodes"] == 4
    assert (tmp_path / "imagined.rrd").stat().st_size > 0


def test_the_readme_and_docs_link_only_to_files_that_exist():
    pages = [README, *sorted((ROOT / "docs").rglob("*.md"))]
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+://", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            if not path.exists():
                missing.append(f"{page.relative_to(ROOT)} -> {target}")
    assert missing == []
