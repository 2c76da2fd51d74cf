"""``rwmu-repro``: the budget table, the step runner's records, resume and failure, and Table 1 end to end at the
smoke budget (reach-franka, one tier, two learners)."""

from __future__ import annotations

import json
import sys
import time

import pytest

from cli import repro as repro_cli
from rwmu_data.catalog import LINEAGE_FILE
from rwmu_rl.errors import ReproError
from rwmu_rl.repro import BUDGETS, NO_EXPERT, Step, StepRunner, Table1Config, budget, mean_sem, run_table1
from rwmu_rl.repro.plan import policy_step, world_model_step


def _write(path, text="x") -> tuple[str, ...]:
    """A step command that writes ``text`` to ``path``: a Python one-liner, no rwmu import (fast)."""
    return (sys.executable, "-c", f"open({str(path)!r}, 'w').write({text!r})")


def test_budget_table_smoke_is_tiny_and_the_others_use_the_presets():
    smoke = BUDGETS["smoke"]
    assert smoke.transitions <= 3_000 and smoke.world_model_iterations <= 10 and smoke.ppo_iterations <= 2
    assert smoke.ppo_num_envs == 64 and 2 <= smoke.eval_episodes <= 4 and len(smoke.eval_seeds) == 3
    assert smoke.tiers == ("expert",) and len(smoke.learners) == 2
    for name in ("cpu", "paper"):
        b = BUDGETS[name]
        assert b.world_model_preset == b.policy_preset == name
        assert b.world_model_iterations is None and b.ppo_iterations is None and b.gradient_steps is None
        assert b.tiers == ("random", "medium", "expert", "mixed") and "mopo-ppo" in b.learners
        assert b.mix_transitions == 1_000_000  # the paper's mixtures, 1M transitions each
    with pytest.raises(ReproError, match="--budget 'huge' is not a budget; choose one of smoke, cpu, paper"):
        budget("huge")


def test_mean_and_standard_error_by_hand():
    # 0.2, 0.4, 0.6: mean 0.4; sample std sqrt((0.04 + 0 + 0.04) / 2) = 0.2; s.e. 0.2 / sqrt(3) = 0.115470
    mean, sem = mean_sem([0.2, 0.4, 0.6])
    assert mean == pytest.approx(0.4) and sem == pytest.approx(0.2 / 3 ** 0.5)
    assert mean_sem([0.5]) == (0.5, None) and mean_sem([]) == (None, None)


def test_runner_records_each_step_and_resume_skips_what_is_done(tmp_path):
    out = tmp_path / "exp"
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    steps = [Step(name="first", argv=_write(a), outputs=(str(a),)), Step(name="second", argv=_write(b),
                                                                         outputs=(str(b),))]
    runner = StepRunner(out=out, experiment="unit")
    assert [runner.run(s).status for s in steps] == ["done", "done"]
    record = json.loads((out / "commands.json").read_text())
    assert record["experiment"] == "unit" and [r["name"] for r in record["steps"]] == ["first", "second"]
    for i, r in enumerate(record["steps"], start=1):
        assert r["exit_code"] == 0 and r["status"] == "done" and r["wall_s"] > 0 and r["index"] == i
        assert r["log"].endswith(f"logs/0{i}-{r['name']}.log")
    assert (out / "logs" / "01-first.log").read_text().startswith("$ ")  # the command heads its log

    again = StepRunner(out=out, experiment="unit")
    assert [again.run(s).status for s in steps] == ["skipped", "skipped"]
    b.unlink()  # an output gone: that step runs again, the other stays skipped
    changed = Step(name="first", argv=_write(a, "y"), outputs=(str(a),))  # a new command line runs again too
    third = StepRunner(out=out, experiment="unit")
    assert [third.run(s).status for s in (changed, steps[1])] == ["done", "done"]
    assert a.read_text() == "y" and b.exists()


def test_a_step_stopped_part_way_continues_from_its_checkpoint_with_resume(tmp_path):
    """A training killed mid-way (here: it writes its checkpoint, then fails) runs again with --resume."""
    out, ckpt, done = tmp_path / "exp", tmp_path / "last.pt", tmp_path / "best.pt"
    script = ("import sys, pathlib; c, d = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]); "
              "assert ('--resume' in sys.argv) == c.exists(), sys.argv; "
              "c.write_text('half'); sys.exit(0 if '--resume' in sys.argv and d.write_text('x') else 3)")
    step = Step(name="world-model-x", argv=(sys.executable, "-c", script, str(ckpt), str(done)),
                outputs=(str(done),), resume_from=str(ckpt))
    with pytest.raises(ReproError, match="exited with code 3"):
        StepRunner(out=out, experiment="unit").run(step)
    assert ckpt.exists() and not done.exists()
    assert StepRunner(out=out, experiment="unit").run(step).status == "done"
    log = (out / "logs" / "01-world-model-x.log").read_text()
    assert [line.endswith("--resume") for line in log.splitlines() if line.startswith("$ ")] == [False, True]
    record, = json.loads((out / "commands.json").read_text())["steps"]
    assert record["status"] == "done" and not record["command"].endswith("--resume")  # the step's identity
    assert StepRunner(out=out, experiment="unit").run(step).status == "skipped"  # done: never resumed again


def test_the_plan_resumes_trainings_that_can(tmp_path):
    c = Table1Config(task="reach-franka", budget="smoke", out=tmp_path)
    wm = world_model_step(c, "d@v1", "expert")
    assert wm.resume_from == str(tmp_path / "world-models" / "expert" / "last.pt")
    assert policy_step(c, "mopo-ppo", "d@v1", "wm.pt", "p").resume_from.endswith("runner_last.pt")
    assert policy_step(c, "iql", "d@v1", None, "p").resume_from is None  # restarts: no --resume of its own


def test_a_failing_step_stops_with_one_line_naming_it_and_its_log(tmp_path):
    out = tmp_path / "exp"
    runner = StepRunner(out=out, experiment="unit")
    script = "import sys; print('error: the model diverged'); sys.exit(3)"
    fail = Step(name="train-it", argv=(sys.executable, "-c", script))
    with pytest.raises(ReproError) as err:
        runner.run(fail)
    message = str(err.value)
    assert "\n" not in message
    assert "step 01 train-it exited with code 3" in message and str(out / "logs" / "01-train-it.log") in message
    assert "error: the model diverged" in message and "rerun the same command to resume" in message
    record = json.loads((out / "commands.json").read_text())["steps"][0]
    assert record["status"] == "failed" and record["exit_code"] == 3
    # exit 0 without its output is a failure too
    quiet = Step(name="no-output", argv=(sys.executable, "-c", "pass"), outputs=(str(tmp_path / "never.pt"),))
    with pytest.raises(ReproError, match=r"step 02 no-output did not write .*never\.pt"):
        runner.run(quiet)


def test_a_dataset_the_catalog_holds_is_reused_never_written_again(tmp_path):
    catalog = tmp_path / "catalog"
    (catalog / "repro-x" / "v1" / LINEAGE_FILE).parent.mkdir(parents=True)
    (catalog / "repro-x" / "v1" / LINEAGE_FILE).write_text("{}")
    marker = tmp_path / "ran"
    runner = StepRunner(out=tmp_path / "exp", experiment="unit", catalog=catalog)
    result = runner.run(Step(name="collect", argv=_write(marker), dataset="repro-x"))
    assert result.status == "reused" and result.dataset == "repro-x@v1" and not marker.exists()
    # our commands get --catalog right after the program, so that the recorded line runs as it ran
    assert runner.argv(Step(name="s", argv=("rwmu-data", "info", "x")))[:3] == ("rwmu-data", "--catalog", str(catalog))


def test_a_task_without_shipped_tiers_says_no_expert_yet_and_runs_nothing(tmp_path, monkeypatch):
    # Every task ships tiers since the humanoid's walker (experiment 006); the row must still appear for one without.
    from rwmu_rl.repro import table1

    monkeypatch.setattr(table1, "has_expert", lambda task: False)
    report = run_table1(Table1Config(task="g1-velocity", out=tmp_path / "t1", learners=("bc",)))
    assert report["status"] == NO_EXPERT and report["table"] == {"expert": {"bc": NO_EXPERT}}
    assert json.loads((tmp_path / "t1" / "table1.json").read_text())["table"]["expert"]["bc"] == NO_EXPERT
    assert not (tmp_path / "t1" / "commands.json").exists()


def test_bad_settings_are_refused_before_any_step(tmp_path):
    with pytest.raises(ReproError, match="--learners 'ppo' is not a learner"):
        Table1Config(task="reach-franka", out=tmp_path, learners=("ppo",))


@pytest.mark.slow
def test_table1_smoke_end_to_end_then_resume(tmp_path, capsys, caplog):
    args = ["table1", "--task", "reach-franka", "--tiers", "expert", "--learners", "bc", "mbpo-ppo",
            "--catalog", str(tmp_path / "catalog"), "--out", str(tmp_path / "t1")]
    t0 = time.perf_counter()
    assert repro_cli.main(args) == 0, capsys.readouterr().err
    first_s = time.perf_counter() - t0
    out = tmp_path / "t1"
    report = json.loads((out / "table1.json").read_text())
    assert report["status"] == "done" and report["tiers"] == ["expert"] and report["learners"] == ["bc", "mbpo-ppo"]
    assert set(report["table"]) == {"expert"} and set(report["table"]["expert"]) == {"bc", "mbpo-ppo"}
    for cell in report["table"]["expert"].values():
        assert [s["seed"] for s in cell["seeds"]] == [1, 2, 3] and cell["sem"] is not None
        assert cell["mean"] == pytest.approx(sum(s["normalized_return"] for s in cell["seeds"]) / 3)
    assert (out / "table1.png").stat().st_size > 1000
    steps = json.loads((out / "commands.json").read_text())["steps"]
    names = [s["name"] for s in steps]
    assert names[:2] == ["collect-real-expert", "world-model-expert"] and len(names) == 2 + 2 * (1 + 3)
    assert all(s["status"] == "done" and s["exit_code"] == 0 and s["wall_s"] > 0 for s in steps)
    assert steps[0]["command"].startswith("rwmu-data --catalog ") and "--ingest repro-reach-franka-table1-smoke-real-" \
                                                                     "expert" in steps[0]["command"]
    assert all((out / "logs" / f"{s['index']:02d}-{s['name']}.log").is_file() for s in steps)
    capsys.readouterr()
    caplog.clear()

    t0 = time.perf_counter()
    assert repro_cli.main(args) == 0
    rerun_s = time.perf_counter() - t0
    assert sum("skipped" in r.getMessage() for r in caplog.records) == len(steps)
    assert json.loads((out / "commands.json").read_text())["steps"] == steps  # nothing ran, nothing re-recorded
    assert rerun_s < min(10.0, first_s / 3), (rerun_s, first_s)
