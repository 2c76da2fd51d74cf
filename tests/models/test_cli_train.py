"""``rwmu-train world-model`` end to end on a tiny catalog dataset, as a user types it."""

import pytest
import torch

from cli import train
from rwmu_data.catalog import Catalog
from rwmu_models.checkpoint import load_world_model
from tests.factories import make_dataset

TINY = ["--iterations", "3", "--batch-size", "8", "--history", "8", "--forecast", "4", "--val-every", "2", "--val-windows", "16",
        "--precision", "fp32", "--no-progress"]


@pytest.fixture
def catalog(tmp_path, monkeypatch):
    monkeypatch.setenv("RWMU_CATALOG", str(tmp_path / "catalog"))
    monkeypatch.chdir(tmp_path)
    cat = Catalog(tmp_path / "catalog")
    make_dataset(cat, "tiny", [60, 60, 60, 60])
    return cat


def test_world_model_trains_saves_and_resumes(catalog, tmp_path, capsys):
    out = tmp_path / "run"
    code = train.main(["world-model", "--dataset", "tiny@v1", "--ensemble", "2", "--out", str(out), *TINY])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert f"checkpoints -> {out}" in printed.out and "final validation loss" in printed.out
    assert "RWM-U (B = 2) on tiny@v1" in printed.out
    model, ckpt = load_world_model(out / "best.pt")
    lin = catalog.lineage("tiny@v1")
    assert ckpt["lineage"]["dataset"] == "tiny@v1" and ckpt["lineage"]["content_hash"] == lin["content_hash"]
    assert ckpt["lineage"]["tools"]["rwmu"] and ckpt["model_config"]["state_dim"] == 45
    assert ckpt["model_config"]["privileged_dim"] == 8 and model.config.ensemble_size == 2
    assert (out / "last.pt").exists() and (out / "run.json").exists() and any((out / "tb").iterdir())
    pred, _ = model.step(torch.zeros(3, 45), torch.zeros(3, 12), model.init_hidden(3))
    assert pred["state"].shape == (3, 45) and pred["privileged"].shape == (3, 8)

    # Continue the same run to 5 iterations; a plain rerun into the same folder is refused.
    resume_args = ["world-model", "--dataset", "tiny@v1", "--ensemble", "2", "--out", str(out), *TINY]
    resume_args[resume_args.index("--iterations") + 1] = "5"
    assert train.main([*resume_args, "--resume"]) == 0
    assert "done: 5 iterations" in capsys.readouterr().out
    assert train.main(resume_args) == 2
    assert "already holds a run" in capsys.readouterr().err

    # Fine-tune from it with a longer forecast; the new run records where its weights came from.
    tuned_args = ["world-model", "--dataset", "tiny@v1", "--ensemble", "2", "--out", str(tmp_path / "tuned"), *TINY,
                  "--init", str(out / "last.pt")]
    tuned_args[tuned_args.index("--forecast") + 1] = "6"
    assert train.main(tuned_args) == 0, capsys.readouterr().err
    _, tuned = load_world_model(tmp_path / "tuned" / "last.pt")
    assert tuned["lineage"]["init"]["checkpoint"] == str((out / "last.pt").resolve())
    assert tuned["lineage"]["init"]["iterations"] == 5 and tuned["train_config"]["forecast"] == 6
    tuned_args[tuned_args.index("--ensemble") + 1] = "3"
    tuned_args[tuned_args.index("--out") + 1] = str(tmp_path / "other")
    assert train.main(tuned_args) == 2
    assert "model config differs" in capsys.readouterr().err

    # --domain-input on top of it: the GRU reads each episode's domain, its weights on it starting at zero.
    told_args = ["world-model", "--dataset", "tiny@v1", "--ensemble", "2", "--out", str(tmp_path / "told"), *TINY,
                 "--init", str(out / "last.pt"), "--domain-input"]
    assert train.main(told_args) == 0, capsys.readouterr().err
    told, ckpt = load_world_model(tmp_path / "told" / "last.pt")
    assert told.config.domains == ("sim", "real") and ckpt["lineage"]["init"]["domains_added"] == ["sim", "real"]
    assert told.gru.input_size == 45 + 12 + 2


def test_world_model_errors_are_one_line(catalog, capsys):
    assert train.main(["world-model", "--dataset", "missing@v1", *TINY]) == 2
    err = capsys.readouterr().err
    assert "no dataset 'missing'" in err and "Traceback" not in err
    too_long = [*TINY]
    too_long[too_long.index("--history") + 1] = "80"  # episodes hold 60 frames
    assert train.main(["world-model", "--dataset", "tiny", *too_long]) == 2
    assert "no window of" in capsys.readouterr().err


def test_bare_command_lists_the_commands_and_help_works(capsys):
    assert train.main([]) == 2
    assert "world-model" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        train.main(["world-model", "--help"])
    assert e.value.code == 0 and "--resume" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        train.main(["policy", "--help"])
    assert e.value.code == 0 and "--lambda" in capsys.readouterr().out
