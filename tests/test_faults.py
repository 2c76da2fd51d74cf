"""Bad input and crashes, as a user and as a crash would bring them: one clear line, exit 1 or 2, nothing lost."""

import os
import re
import signal

import pytest
import torch

from cli import data, export, viz
from cli import eval as eval_cli
from cli.common import run_main
from rwmu_data.catalog import Catalog
from rwmu_data.errors import CatalogError, IngestError
from rwmu_data.ingest import ingest_logs
from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model, save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.model import WorldModel
from rwmu_rl.behaviour.ppo import PolicyError, load_policy
from rwmu_rl.behaviour.tiers import tier_policies
from tests.factories import make_dataset


def one_line_error(capsys, code, expect: str):
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (1, 2) and err and "Traceback" not in "\n".join(err), err
    assert re.search(expect, err[-1]), err
    return err[-1]


@pytest.mark.parametrize("argv, expect", [
    (["demo", "--duration-s", "nan"], "finite number > 0"),
    (["demo", "--duration-s", "0"], "finite number > 0"),
    (["demo", "--duration-s", "-5"], "finite number > 0"),
    (["demo", "--duration-s", "inf"], "finite number > 0"),
    (["ingest", "mcap", "x.mcap", "--profile", "anymal_d", "--domain", "sim", "--name", "x", "--gap-s", "nan"],
     "finite number > 0"),
    (["mix", "--sim", "1k", "--seed", "-1"], "whole number >= 0"),
])
def test_bad_numbers_are_one_line_errors(env, capsys, argv, expect):
    with pytest.raises(SystemExit) as e:
        data.main(argv)
    one_line_error(capsys, e.value.code, expect)


def test_viz_port_out_of_range(env, capsys):
    with pytest.raises(SystemExit) as e:
        viz.main(["dataset", "x@v1", "--serve", "--port", "70000"])
    one_line_error(capsys, e.value.code, "1..65535")


def test_demo_out_and_catalog_that_are_files(env, capsys):
    (env / "f").write_text("")
    one_line_error(capsys, data.main(["demo", "--out", "f"]), "is a file")
    one_line_error(capsys, data.main(["list", "--catalog", "f"]), "is a file")


def test_a_name_with_a_version_is_refused_by_the_cli(env, capsys):
    code = data.main(["demo", "--duration-s", "2", "--name", "x@v3"])
    one_line_error(capsys, code, "no '@'")
    assert not (env / "catalog" / "x@v3").exists()


@pytest.mark.parametrize("damage", ["truncate-parquet", "delete-parquet", "info", "stats", "lineage"])
def test_damaged_versions_are_found_listed_and_refused(env, capsys, damage):
    catalog = Catalog(env / "catalog")
    good = make_dataset(catalog, "good", [60, 60])
    bad = make_dataset(catalog, "bad", [60, 60])
    root = catalog.path(bad)
    parquet = next((root / "data").rglob("*.parquet"))
    target = {"info": root / "meta/info.json", "stats": root / "meta/stats.json",
              "lineage": root / "rwmu/lineage.json"}.get(damage, parquet)
    target.chmod(0o644)
    if damage == "delete-parquet":
        parquet.unlink()
    else:
        target.write_bytes(target.read_bytes()[: len(target.read_bytes()) // 2])
    assert data.main(["validate", str(bad)]) == 1
    assert "INVALID" in capsys.readouterr().out
    assert data.main(["list"]) == 0
    out = capsys.readouterr().out
    assert f"{bad} " in out and "BROKEN" in out and f"{good} " in out
    one_line_error(capsys, data.main(["info", str(bad)]), "damaged")
    one_line_error(capsys, data.main(["mix", "--sim", "100", "--sim-from", str(bad), "--name", "m"]), "damaged")
    assert data.main(["info", str(good)]) == 0


def test_broken_policy_files_are_policy_errors(tmp_path, capsys):
    from rwmu_rl.behaviour.ppo import save_policy

    shipped = load_policy(tier_policies("expert")[0])
    save_policy(tmp_path / "fresh.pt", shipped.actor, shipped.meta)  # records the weights' sha256
    blob = (tmp_path / "fresh.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(blob[: len(blob) // 2])
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0xFF  # inside the weights
    (tmp_path / "flipped.pt").write_bytes(bytes(flipped))

    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    torch.save({"actor": {}, "meta": "{}", "x": Evil()}, tmp_path / "evil.pt")
    save_checkpoint(tmp_path / "wm.pt", {"model_config": WorldModelConfig(state_dim=3, action_dim=2).to_dict(),
                                         "model": WorldModel(WorldModelConfig(state_dim=3, action_dim=2)).state_dict()})
    for name, expect in (("cut.pt", "not a readable policy"), ("flipped.pt", "sha256|not a readable"), ("evil.pt", "not a readable"),
                         ("wm.pt", "world-model checkpoint")):
        with pytest.raises(PolicyError, match=expect):
            load_policy(tmp_path / name)
        one_line_error(capsys, eval_cli.main(["policy", "--policy", str(tmp_path / name), "--episodes", "1"]), expect)
        one_line_error(capsys, export.main(["--policy", str(tmp_path / name)]), expect)
    assert not (tmp_path / "pwned").exists()


def test_world_model_checkpoints_missing_keys_or_damaged(tmp_path):
    cfg = WorldModelConfig(state_dim=3, action_dim=2)
    save_checkpoint(tmp_path / "nokeys.pt", {"lineage": {}})
    with pytest.raises(ModelError, match="without model_config"):
        load_world_model(tmp_path / "nokeys.pt")
    model = WorldModel(cfg)
    state = model.state_dict()
    save_checkpoint(tmp_path / "ok.pt", {"model_config": cfg.to_dict(), "model": state})
    blob = torch.load(tmp_path / "ok.pt", weights_only=True)
    first = next(k for k, v in blob["model"].items() if v.is_floating_point() and v.numel())
    blob["model"][first].view(-1)[0] += 1.0  # one weight changed after saving
    torch.save(blob, tmp_path / "edited.pt")
    load_world_model(tmp_path / "ok.pt")
    with pytest.raises(ModelError, match="sha256"):
        load_world_model(tmp_path / "edited.pt")


def test_orphaned_temporaries_are_removed_and_live_ones_kept(env):
    catalog = Catalog(env / "catalog")
    make_dataset(catalog, "robot", [50])
    dead = catalog.root / "robot" / ".v2.tmp-999999999-deadbeef"
    live = catalog.root / "robot" / f".v2.tmp-{os.getpid()}-cafef00d"
    for d in (dead, live):
        (d / "data").mkdir(parents=True)
    make_dataset(catalog, "robot", [50])
    assert not dead.exists() and live.exists()


def test_the_same_log_twice_is_refused(env):
    from rwmu_data.demo import DemoLogConfig, write_demo_log

    write_demo_log(env / "a.mcap", "anymal_d", DemoLogConfig(duration_s=2, habits="sim"))
    (env / "b.mcap").write_bytes((env / "a.mcap").read_bytes())
    catalog = Catalog(env / "catalog")
    for files, expect in (([env / "a.mcap", env / "a.mcap"], "given twice"), ([env / "a.mcap", env / "b.mcap"],
                                                                              "same content")):
        with pytest.raises(IngestError, match=expect):
            ingest_logs(files, load_profile("anymal_d"), domain="sim", name="twice", catalog=catalog)
    assert not (catalog.root / "twice").exists()


def test_sigterm_is_handled_like_ctrl_c(capsys):
    def killed():
        os.kill(os.getpid(), signal.SIGTERM)

    assert run_main(killed) == 143
    assert "interrupted" in capsys.readouterr().err
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def test_catalog_that_is_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(CatalogError, match="is a file"):
        Catalog(tmp_path / "f")


def test_serving_on_a_port_in_use_fails_at_once():
    import socket

    from rwmu_data.errors import RwmuError
    from rwmu_viz import open_recording

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(RwmuError, match="in use"):
            open_recording("test", port=s.getsockname()[1])


@pytest.mark.parametrize("edit, expect", [
    (lambda t: t.replace('names = ["LF_THIGH"', 'names = 3 #', 1), "names"),
    (lambda t: t.replace('names = ["LF_THIGH"', 'names = "xyz" #', 1), "must be a list"),
    (lambda t: re.sub(r"joints = \[[^\]]*\]", "joints = []", t, count=1), "at least one joint"),
    (lambda t: re.sub(r'select = \["LF_THIGH"[^\]]*\]', "select = 12", t, count=1), "select"),
])
def test_profile_type_errors_name_the_field(tmp_path, edit, expect):
    from importlib import resources

    from rwmu_data.errors import ProfileError

    text = (resources.files("rwmu_data") / "profiles" / "anymal_d.toml").read_text()
    changed = edit(text)
    assert changed != text
    (tmp_path / "p.toml").write_text(changed)
    with pytest.raises(ProfileError, match=expect):
        load_profile(tmp_path / "p.toml")


def test_a_binary_profile_is_a_profile_error(tmp_path):
    from rwmu_data.errors import ProfileError

    (tmp_path / "p.toml").write_bytes(bytes(range(256)))
    with pytest.raises(ProfileError, match="not text|not valid TOML"):
        load_profile(tmp_path / "p.toml")
