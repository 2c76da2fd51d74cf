"""Offline selection's arithmetic against hand-computed values, and its true-score sources."""

import json

import pytest

from rwmu_data.errors import ConfigError
from rwmu_rl.selection import select, true_scores


def test_the_pick_its_regret_and_the_rank_correlation():
    estimates = {"a": 0.2, "b": 0.9, "c": 0.5, "d": -0.1}
    truth = {"a": 0.3, "b": 0.6, "c": 0.8, "d": 0.1}
    report = select(estimates, truth)
    assert [r["policy"] for r in report["ranking"]] == ["b", "c", "a", "d"]
    assert report["picked"] == "b" and report["best"] == "c"
    assert report["picked_true"] == 0.6 and report["best_true"] == 0.8
    assert report["regret"] == pytest.approx(0.2) and report["picked_true_rank"] == 2
    # ranks: estimate b1 c2 a3 d4, truth c1 b2 a3 d4: d^2 = 1 + 1 + 0 + 0 -> 1 - 6 * 2 / (4 * 15) = 0.8
    assert report["spearman"] == pytest.approx(0.8)
    assert [r["true_rank"] for r in report["ranking"]] == [2, 1, 3, 4]


def test_without_truth_only_the_ranking():
    report = select({"x": 1.0, "y": 2.0})
    assert report == {"ranking": [{"policy": "y", "estimate": 2.0, "rank": 1},
                                  {"policy": "x", "estimate": 1.0, "rank": 2}], "picked": "y"}
    with pytest.raises(ConfigError, match="no candidate"):
        select({})


def test_true_scores_from_a_manifest_and_from_a_gate_report(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    manifest = {"entries": [{"file": "bc.pt", "scores": {"normalized_return_mean": 0.77}},
                            {"file": "wm.pt", "scores": None}]}
    (tmp_path / "results" / "results.json").write_text(json.dumps(manifest))
    assert true_scores(tmp_path / "results" / "results.json", ["results/bc.pt"]) == {"results/bc.pt": 0.77}
    gate = {"policies": [{"policy": "results/bc.pt", "true": {"normalized_return": 0.5}}, {"policy": "x.pt"}]}
    (tmp_path / "gate.json").write_text(json.dumps(gate))
    assert true_scores(tmp_path / "gate.json", ["results/bc.pt"]) == {"results/bc.pt": 0.5}
    with pytest.raises(ConfigError, match=r"no true score for x\.pt and 1 more"):
        true_scores(tmp_path / "gate.json", ["x.pt", "y.pt"])
    (tmp_path / "junk.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match="not a gate report .* or a results manifest"):
        true_scores(tmp_path / "junk.json", ["x.pt"])
