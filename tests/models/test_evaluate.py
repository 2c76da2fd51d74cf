"""World-model evaluation: metrics by hand, a report from a tiny trained model, and ``rwmu-eval world-model``."""

import json

import numpy as np
import pytest
import torch

from cli import eval as eval_cli
from rwmu_data.catalog import Catalog
from rwmu_data.dataset import read_frames
from rwmu_data.profile import parse_profile
from rwmu_models.errors import ModelError
from rwmu_models.evaluate import (
    EvalConfig,
    evaluate_world_model,
    held_out_episodes,
    pearson,
    rank,
    relative_l1,
    spearman,
    state_groups,
)
from rwmu_models.train import build_trainer
from tests.factories import make_dataset
from tests.models.systems import oscillator_frames
from tests.models.test_train import SMALL, small_config

M, H = 8, 40

# The oscillator's layout as a profile: state (x, v) = joint position and velocity of one joint.
OSCILLATOR = parse_profile({
    "name": "oscillator", "fps": 10, "joints": ["j"],
    "streams": {"js": {"topic": "/js", "kind": "joint_state", "max_age_s": 0.1},
                "contacts": {"topic": "/c", "kind": "contact_state", "max_age_s": 0.1, "names": ["tip"]},
                "cmd": {"topic": "/u", "kind": "array", "method": "next", "max_age_s": 0.1}},
    "features": {"observation.state": {"segments": [{"source": "js.position", "prefix": "pos"},
                                                    {"source": "js.velocity", "prefix": "vel"}]},
                 "observation.privileged": {"segments": [{"source": "contacts.in_contact", "prefix": "contact"}]},
                 "action": {"segments": [{"source": "cmd.data", "prefix": "u", "select": "joints"}]}}})


@pytest.fixture(scope="module")
def trained():
    """A small RWM-U (B = 3) trained 200 steps on the oscillator (about 2 s)."""
    trainer = build_trainer(oscillator_frames(), dict(SMALL), small_config(iterations=200))
    trainer.run(progress=False)
    return trainer


def test_relative_l1_by_hand():
    true = np.array([[1.0, -2.0], [2.0, 2.0]])  # (step, dim)
    pred = np.array([[1.5, -2.0], [1.0, 4.0]])
    # step 1: (|0.5| + 0) / (1 + 2) = 1/6; step 2: (1 + 2) / (2 + 2) = 3/4
    np.testing.assert_allclose(relative_l1(pred, true, axis=1), [1 / 6, 3 / 4])
    # both steps: (0.5 + 0 + 1 + 2) / (1 + 2 + 2 + 2) = 3.5 / 7 = 0.5
    assert relative_l1(pred, true) == pytest.approx(0.5)


def test_pearson_and_spearman_by_hand():
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([1.0, 3.0, 2.0, 4.0])
    # deviations dx = (-1.5, -.5, .5, 1.5), dy the same permuted as (-1.5, .5, -.5, 1.5):
    # sum dx dy = 2.25 - .25 - .25 + 2.25 = 4; sum dx^2 = sum dy^2 = 5 -> r = 4 / 5
    assert pearson(x, y) == pytest.approx(0.8)
    assert spearman(x, y) == pytest.approx(0.8)  # already ranks
    # monotone but not linear: Spearman 1, Pearson below 1
    assert spearman(x, np.exp(3 * x)) == pytest.approx(1.0) and pearson(x, np.exp(3 * x)) < 0.95
    np.testing.assert_allclose(rank([10.0, 20.0, 20.0, 5.0]), [2.0, 3.5, 3.5, 1.0])  # tie at ranks 3, 4 -> 3.5
    assert pearson(x, np.ones(4)) is None and spearman(np.ones(4), y) is None  # constant: undefined


def test_state_groups_come_from_the_profile_segments(anymal):
    groups = state_groups(anymal, 45)
    assert list(groups) == ["odometry.linear_velocity", "imu.angular_velocity", "imu.projected_gravity",
                            "joint_states.position", "joint_states.velocity", "joint_states.effort"]
    assert groups["imu.projected_gravity"] == [6, 7, 8] and groups["joint_states.effort"] == list(range(33, 45))
    with pytest.raises(ModelError, match="has 45 state dims but the model predicts 2"):
        state_groups(anymal, 2)


def test_report_keys_shapes_and_consistency(trained):
    model = trained.model.eval()
    config = EvalConfig(history=M, horizon=H, episodes=(0, 3, 5), starts_per_episode=4, noise_std=(0.2,))
    report = evaluate_world_model(model, oscillator_frames(), OSCILLATOR, config)
    assert report["episodes"] == [0, 3, 5] and report["num_starts"] == 12 and report["steps"] == list(range(1, H + 1))
    assert report["groups"] == {"js.position": ["pos.j"], "js.velocity": ["vel.j"]}
    clean, noisy = report["results"]
    assert (clean["noise_std"], noisy["noise_std"]) == (0.0, 0.2)  # the clean run is always first
    for key in ("rel_l1", "error", "epistemic", "aleatoric"):
        assert set(clean[key]) == {"js.position", "js.velocity", "all"} and len(clean[key]["all"]) == H
    assert clean["contact_accuracy"]["overall"] > 0.8 and len(clean["contact_accuracy"]["by_step"]) == H
    assert clean["termination_accuracy"]["overall"] == 1.0 and clean["termination_accuracy"]["positives"] == 0
    assert set(clean["correlation"]["all"]) == {"pearson", "spearman"}
    assert clean["rel_l1"]["all"][0] < 0.1 and clean["rel_l1"]["all"][0] < clean["rel_l1"]["all"][-1]
    assert noisy["rel_l1"]["all"][0] > clean["rel_l1"]["all"][0]  # noisy history -> worse first step
    ex = report["example"]
    assert np.shape(ex["truth"]) == (M + H, 2) and np.shape(ex["pred"]) == np.shape(ex["band"]) == (H, 2)
    json.dumps(report, allow_nan=False)  # plain data, no nan

    # By hand on the first start: `all`'s epistemic is the model's own, its rel L1 the authors' metric.
    frames = oscillator_frames()
    s = torch.from_numpy(frames.columns["observation.state"][:M + H])[None]
    a = torch.from_numpy(frames.columns["action"][:M + H])[None]
    one = evaluate_world_model(model, frames, OSCILLATOR, EvalConfig(history=M, horizon=H, episodes=(0,),
                                                                     starts_per_episode=1))["results"][0]
    with torch.no_grad():
        roll = model.rollout(s[:, :M], a[:, :M], a[:, M:-1])
    np.testing.assert_allclose(one["epistemic"]["all"], roll["epistemic"][0].numpy(), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(one["rel_l1"]["all"], relative_l1(roll["state"][0].numpy(), s[0, M:].numpy(), axis=1),
                               rtol=1e-5)


def test_too_short_or_unknown_episodes_are_user_errors(trained):
    frames = oscillator_frames(num_episodes=2, length=30)
    with pytest.raises(ModelError, match="no episode has the 48 frames that history 8 \\+ horizon 40 need"):
        evaluate_world_model(trained.model, frames, OSCILLATOR, EvalConfig(history=M, horizon=H))
    with pytest.raises(ModelError, match=r"episodes \[7\] are not in the dataset"):
        evaluate_world_model(trained.model, frames, OSCILLATOR, EvalConfig(history=M, horizon=4, episodes=(7,)))
    with pytest.raises(ModelError, match="`horizon` must be an integer >= 1, got 0"):
        EvalConfig(horizon=0)


def test_held_out_episodes_only_on_the_training_dataset():
    lineage = {"dataset": "d@v1", "content_hash": "abc", "val_episodes": [2, 5]}
    assert held_out_episodes(lineage, "d@v1", "abc") == [2, 5]
    assert held_out_episodes(lineage, "d@v2", "abc") is None and held_out_episodes(lineage, "d@v1", "xyz") is None


def test_figure_is_a_png_with_every_panel_units_and_noise_levels(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from rwmu_models.figures import write_figure

    shown = []
    monkeypatch.setattr(plt, "close", shown.append)  # keep the figure to read its axes
    steps = list(range(1, 11))
    report = {"example": {"truth": np.zeros((14, 2)).tolist(), "pred": np.ones((10, 2)).tolist(),
                          "band": np.full((10, 2), 0.1).tolist(), "history": 4, "dims": ["a", "b"],
                          "units": ["m/s", None]},
              "results": [{"noise_std": sigma, **{k: {"all": [(0.1 + sigma) * s for s in steps]}
                                                  for k in ("error", "epistemic", "aleatoric")}}
                          for sigma in (0.0, 0.1)],
              "uncertainty": {"stat": "std", "reduce": "sum", "space": "normalized"}, "steps": steps, "fps": 50}
    write_figure(report, tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = shown
    left_a, left_b, right = fig.axes
    assert left_a.get_ylabel() == "a (m/s)" and left_b.get_ylabel() == "b"
    assert "std of head means" in right.get_ylabel() and "normalized units, sum over dims" in right.get_ylabel()
    assert len(right.get_lines()) == 6  # error, epistemic, aleatoric at each of the two noise levels
    assert "history noise 0.1" in [t.get_text() for t in right.get_legend().get_texts()]


def test_profile_units_follow_the_stream_kind_and_field():
    from rwmu_data.profile import load_profile

    anymal, arm = load_profile("anymal_d"), load_profile("franka_reach")
    units = anymal.units("observation.state")
    assert units[:9] == ["m/s"] * 3 + ["rad/s"] * 3 + ["g"] * 3
    assert units[9:] == ["rad"] * 12 + ["rad/s"] * 12 + ["N m"] * 12
    assert anymal.units("observation.command") == ["m/s", "m/s", "rad/s"]
    assert set(anymal.units("action")) == {None}  # an array: its robot's unit, not fixed by the field
    assert "m" in arm.units("observation.command")  # a pose's position is in m, a joint state's in rad



@pytest.fixture
def catalog_run(tmp_path, monkeypatch):
    """A tiny anymal_d catalog dataset and an (untrained) small checkpoint of it, as the trainer saves them."""
    monkeypatch.chdir(tmp_path)
    catalog = Catalog(tmp_path / "catalog")
    make_dataset(catalog, "tiny", [60, 60, 60, 60])
    lineage = {"dataset": "tiny@v1", "content_hash": catalog.lineage("tiny@v1")["content_hash"]}
    trainer = build_trainer(read_frames(catalog.path("tiny@v1")), dict(SMALL), small_config(iterations=1),
                            out_dir=tmp_path / "run", lineage=lineage)
    return catalog, trainer.save("best.pt"), trainer.lineage["val_episodes"]


def test_cli_writes_report_and_figure(catalog_run, tmp_path, capsys):
    catalog, ckpt, val = catalog_run
    code = eval_cli.main(["world-model", "--world-model", str(ckpt), "--dataset", "tiny@v1", "--catalog",
                          str(catalog.root), "--history", "8", "--horizon", "20", "--noise-std", "0.1",
                          "--termination-forecast", "4", "30"])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    out = tmp_path / "run" / "eval-tiny-v1"
    report = json.loads((out / "report.json").read_text())
    assert report["episodes"] == val and report["dataset"] == "tiny@v1" and len(report["results"]) == 2
    assert "odometry.linear_velocity" in report["results"][1]["rel_l1"]
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not list(out.glob(".*tmp*"))
    assert "rel L1 @20" in printed.out and "joint_states.effort" in printed.out and "saved" in printed.out
    # The termination head at each forecast length; the first is the report's `termination_held_out`.
    assert [t["forecast"] for t in report["termination_held_out_by_forecast"]] == [4, 30]
    assert report["termination_held_out"] == report["termination_held_out_by_forecast"][0]
    assert "(4 predicted steps after 8 logged" in printed.out and "(30 predicted steps after 8 logged" in printed.out


def test_cli_errors_are_one_line(catalog_run, tmp_path, capsys):
    catalog, ckpt, _ = catalog_run
    base = ["world-model", "--dataset", "tiny@v1", "--catalog", str(catalog.root)]
    assert eval_cli.main([*base, "--world-model", str(tmp_path / "missing.pt")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no checkpoint at") and err.count("\n") == 1
    assert eval_cli.main([*base, "--world-model", str(ckpt)]) == 2  # 60-frame episodes < 32 + 200
    err = capsys.readouterr().err
    assert err.startswith("error: no episode has the 232 frames") and err.count("\n") == 1


@pytest.mark.parametrize("logit, recall, fires", [(20.0, 1.0, True), (-20.0, 0.0, False)])
def test_termination_scores_count_failures_in_open_loop_windows(trained, logit, recall, fires):
    import copy

    from rwmu_models.evaluate import termination_scores

    frames = oscillator_frames(num_episodes=4, length=60)
    done = frames.columns["next.done"]
    done[[59, 179]] = True  # episodes 0 and 2 end on a failure
    model = copy.deepcopy(trained.model)
    with torch.no_grad():
        model.aux[-1].weight[-1].zero_()
        model.aux[-1].bias[-1] = logit  # a head that always (or never) says "failure"
    s = termination_scores(model, frames, history=M, forecast=4, negatives_per_episode=3)
    # 2 failure windows + 3 others per episode, 4 forecast frames each: 2 positives among 2 * 4 + 4 * 3 * 4 = 56.
    assert (s["failures"], s["frames"]) == (2, 56) and s["recall"] == recall
    assert (s["precision"] == pytest.approx(2 / 56)) if fires else s["precision"] is None
