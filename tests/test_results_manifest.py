"""The shipped results manifests: every file listed with its sha256, stable keys, and the README's headline table
taken from their headline rows."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from cli.eval import main as eval_main
from rwmu_rl.results import ResultsError, check_manifest, find, load_manifest, render_readme

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
TASKS = sorted(p.name for p in RESULTS.iterdir() if (p / "results.json").is_file())


@pytest.mark.parametrize("task", TASKS)
def test_shipped_manifest_matches_its_files(task):
    assert check_manifest(RESULTS / task) == []


@pytest.mark.parametrize("task", TASKS)
def test_one_headline_row_per_algo_and_recipe(task):
    m = load_manifest(RESULTS / task)
    keys = [(e["algo"], e["recipe"], e["departure"]) for e in find(m, role="policy", headline=True)]
    assert len(keys) == len(set(keys)), keys
    assert {"expert", "bc", "iql", "mopo-ppo"} <= {k[0] for k in keys}


def test_generated_readme_is_current():
    assert (RESULTS / "README.md").read_text() == render_readme(RESULTS)


def test_readme_headline_table_is_the_manifests():
    """Each headline score in the README's table is its manifest entry's, to the printed digits."""
    table = (ROOT / "README.md").read_text().split("## Where it stands")[1].split("**Status.**")[0]
    for task in TASKS:
        for e in find(load_manifest(RESULTS / task), role="policy", headline=True):
            score = f"{e['scores']['normalized_return_mean']:.3f}"
            assert re.search(rf"(?<![\d.]){re.escape(score)}(?!\d)", table), (task, e["id"], score)


def _copy(tmp_path: Path, task: str = "reach-franka") -> Path:
    folder = tmp_path / "results" / task
    shutil.copytree(RESULTS / task, folder)
    return folder


def test_a_changed_or_unlisted_file_is_reported(tmp_path):
    folder = _copy(tmp_path)
    with open(folder / "bc.pt", "ab") as f:
        f.write(b"\0")
    (folder / "stray.json").write_text("{}")
    problems = check_manifest(folder)
    assert any("bc.pt changed" in p for p in problems)
    assert any("stray.json is in no entry" in p for p in problems)
    assert eval_main(["results", "--results", str(folder.parent), "--check"]) == 1


def test_a_bad_manifest_is_one_error_naming_the_file_and_key(tmp_path):
    folder = _copy(tmp_path)
    m = json.loads((folder / "results.json").read_text())
    m["entries"][0]["algo"] = "MOPO-PPO (BC start)"
    (folder / "results.json").write_text(json.dumps(m))
    with pytest.raises(ResultsError, match=r"results.json: entry .*`algo` must be one of"):
        load_manifest(folder)
    m["schema"] = None
    (folder / "results.json").write_text(json.dumps(m))
    assert eval_main(["results", "--results", str(folder.parent)]) == 2


def test_cli_finds_the_mopo_ppo_row_by_keys(capsys):
    assert eval_main(["results", "--task", "anymal-velocity", "--algo", "mopo-ppo", "--headline", "--paper-only",
                      "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted(r["id"] for r in rows) == ["mopo-ppo-authors", "mopo-ppo-paper-defaults-50"]  # one per recipe
    assert all(r["scores"]["normalized_return_mean"] < 0.1 for r in rows)
    assert eval_main(["results", "--task", "anymal-velocity", "--algo", "mopo-ppo", "--recipe", "authors",
                      "--headline", "--json"]) == 0
    row, = json.loads(capsys.readouterr().out)
    assert row["id"] == "mopo-ppo-authors" and row["world_model"] == "world-model-history-authors"
    assert row["scores"]["eval_seeds"] == [1, 2, 3] and row["scores"]["failure_rate"] == 1.0


def test_add_file_lists_a_report_and_keeps_the_layout(tmp_path):
    from rwmu_rl.results import add_file

    folder = tmp_path / "reach-franka"
    shutil.copytree(Path("results/reach-franka"), folder)
    before = (folder / "results.json").read_text()
    (folder / "probe").mkdir()
    (folder / "probe" / "x.json").write_text('{"a": 1}')
    assert check_manifest(folder) == [f"{folder / 'probe' / 'x.json'} is in no entry of {folder / 'results.json'}"]
    entry = add_file(folder, "probe/x.json", id="exp-x", role="experiment", title="x", docs="docs/x.md")
    assert check_manifest(folder) == [] and entry["sha256"] == load_manifest(folder)["entries"][-1]["sha256"]
    after = (folder / "results.json").read_text()
    assert after.startswith(before[:-len("\n ]\n}\n")])  # the old entries byte for byte, the new one appended
    (folder / "probe" / "x.json").write_text('{"a": 2}')
    add_file(folder, "probe/x.json", id="exp-x", role="experiment", title="x")  # refreshed, not doubled
    assert check_manifest(folder) == [] and [e["id"] for e in load_manifest(folder)["entries"]].count("exp-x") == 1
    with pytest.raises(ResultsError, match="already names"):
        add_file(folder, "bc.pt", id="exp-x", role="experiment", title="x")
    with pytest.raises(ResultsError, match="scripts/results_table.py"):
        add_file(folder, "bc.pt", id="bc2", role="policy", title="x")
