"""Faults as a user meets them at the command line (issue 38): a closed stdout, Ctrl-C, the environment's errors
(full disk, ``ulimit -f``, long names, unwritable folders), budgets of 0, non-finite losses and killed trainings.

Most run the console scripts of this environment as subprocesses, the way a shell does; each fails without its fix.
"""

from __future__ import annotations

import errno
import io
import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from cli import data, train, viz
from cli.common import finite_numbers, printable, run_main, writing_under
from rwmu_data.catalog import Catalog
from rwmu_data.errors import CatalogError, RwmuError
from rwmu_data.files import atomic_write, remove_stale_temporaries
from rwmu_data.profile import load_profile
from tests.factories import make_dataset, make_episode

BIN = Path(sys.executable).parent


def one_line_error(capsys, code, expect: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (1, 2) and err and "Traceback" not in "\n".join(err), err
    assert re.search(expect, err[-1]), err
    assert len(err[-1]) < 600, err[-1]  # one readable line, not a 5,000-character name
    return err[-1]


def script_env(tmp_path) -> dict[str, str]:
    return {**os.environ, "RWMU_CATALOG": str(tmp_path / "catalog"), "HF_HOME": str(tmp_path / "hf"),
            "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}


# ------------------------------------------------------------------------------------------ a closed stdout
def test_a_closed_stdout_ends_the_printing_not_the_work(tmp_path):
    """`rwmu-data mix ... | head -c1`: the reader leaves after one byte; the mixture must still be written."""
    make_dataset(Catalog(tmp_path / "catalog"), "src", [60, 60], domain="real")
    p = subprocess.Popen([BIN / "rwmu-data", "mix", "--real", "100", "--real-from", "src@v1", "--name", "m"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=script_env(tmp_path), cwd=tmp_path)
    assert p.stdout.read(1)  # the first line is printed (and flushed) before the work starts
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert Catalog(tmp_path / "catalog").versions("m") == [1]


class _ReaderLeft(io.StringIO):
    def write(self, text):
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")


def test_run_main_finishes_the_work_when_stdout_breaks(monkeypatch):
    done = []

    def work():
        for i in range(3):
            print(f"line {i}", flush=True)
            done.append(i)
        return 0

    monkeypatch.setattr(sys, "stdout", _ReaderLeft())
    assert run_main(work) == 0 and done == [0, 1, 2]

    def fails():
        print("starting")
        raise RwmuError("the work failed")

    monkeypatch.setattr(sys, "stdout", _ReaderLeft())
    assert run_main(fails) == 2  # a failure stays a failure, printed or not

    def pipe_of_the_work():  # a BrokenPipeError that is not stdout's is the work failing
        raise BrokenPipeError(errno.EPIPE, "Broken pipe", "fifo")

    assert run_main(pipe_of_the_work) == 1


# ------------------------------------------------------------------------------------------ Ctrl-C
def default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_while_importing_is_one_line_and_exit_130(tmp_path):
    # A job started in the background by a non-interactive shell inherits an ignored SIGINT: restore the default,
    # as a terminal's foreground job has it.
    p = subprocess.Popen([BIN / "rwmu-train", "world-model", "--dataset", "x@v1"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=script_env(tmp_path), cwd=tmp_path,
                         preexec_fn=default_sigint)  # noqa: PLW1509
    time.sleep(0.4)  # torch and the task registry take seconds to import
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err.decode() and err.decode().strip().splitlines()[-1].startswith("interrupted")


def test_a_swallowed_ctrl_c_is_not_success(capsys):
    def swallows():  # a library's bare `except:` around the moment Ctrl-C came
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        except BaseException:  # noqa: BLE001, S110 - what the library did
            pass
        return 0

    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a foreground job (see above)
    try:
        assert run_main(swallows) == 130
    finally:
        signal.signal(signal.SIGINT, before)
    assert "interrupted" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ the environment
def test_a_file_size_limit_is_one_line_naming_the_catalog(tmp_path):
    """`ulimit -f` (EFBIG; a full disk, ENOSPC, takes the same road): exit 1, the path, no traceback, no version."""
    make_dataset(Catalog(tmp_path / "catalog"), "src", [60, 60], domain="real")

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (16 << 10, resource.RLIM_INFINITY))

    done = subprocess.run([BIN / "rwmu-data", "mix", "--real", "100", "--real-from", "src@v1", "--name", "m"],
                          capture_output=True, text=True, env=script_env(tmp_path), cwd=tmp_path, preexec_fn=limit,
                          timeout=120, check=False)
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert "ulimit -f" in last and str(tmp_path / "catalog" / "m") in last, last
    assert Catalog(tmp_path / "catalog").versions("m") == []


def test_os_errors_name_the_path_and_the_fix(capsys):
    def fail(err):
        def fn():
            raise err
        return fn

    line = one_line_error(capsys, run_main(fail(PermissionError(errno.EACCES, "Permission denied", "/cat/x"))),
                          "/cat/x: Permission denied")
    assert "--catalog" in line
    one_line_error(capsys, run_main(fail(OSError(errno.EROFS, "Read-only file system", "/cat"))), "read-only")

    def full_disk():
        with writing_under("/cat/m"):  # pyarrow's error names no file
            raise OSError(errno.ENOSPC, "Error writing bytes to file. Detail: [errno 28] No space left on device")

    one_line_error(capsys, run_main(full_disk), r"^error: /cat/m: .*disk is full")


def test_atomic_write_names_its_path_when_the_writer_does_not(tmp_path):
    def short(tmp):
        raise OSError(errno.EFBIG, "File too large")

    with pytest.raises(OSError) as e:
        atomic_write(tmp_path / "a.pt", short)
    assert e.value.filename == str(tmp_path / "a.pt")

    def torch_short(tmp):  # how torch.save reports a short write
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")

    with pytest.raises(OSError) as e:
        atomic_write(tmp_path / "b.pt", torch_short)
    assert e.value.filename == str(tmp_path / "b.pt") and "written whole" in e.value.strerror
    assert not list(tmp_path.iterdir())  # no temporary left


def test_names_and_paths_of_5000_characters(env, capsys):
    long = "a" * 5000
    one_line_error(capsys, data.main(["list", "--catalog", str(env / long)]), "too long")
    one_line_error(capsys, data.main(["info", long]), "5,000 characters")


def test_no_catalog_set_and_a_home_that_cannot_hold_one(env, monkeypatch, capsys):
    (env / "home").write_text("")  # HOME is a file: ~/.cache/rwmu/catalog cannot be made
    monkeypatch.delenv("RWMU_CATALOG")
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(env / "home"))
    line = one_line_error(capsys, data.main(["demo", "--duration-s", "1", "--out", "d"]), "home/.cache")
    assert "--catalog" in line


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes to read-only folders")
def test_a_read_only_catalog(env, capsys):
    catalog = Catalog(env / "catalog")
    make_dataset(catalog, "src", [60, 60], domain="real")
    catalog.root.chmod(0o555)
    try:
        one_line_error(capsys, data.main(["mix", "--real", "100", "--real-from", "src@v1", "--name", "m"]),
                       "Permission denied")
    finally:
        catalog.root.chmod(0o755)


def test_every_float_option_refuses_nan_and_inf(env, capsys):
    from cli import eval as eval_cli
    from cli import export

    def floats(parser):
        for action in parser._actions:
            yield action
            if isinstance(action.choices, dict):  # a command's subcommands
                for sub in action.choices.values():
                    yield from floats(sub)

    for module in (data, train, eval_cli, viz, export):
        assert not [a.dest for a in floats(module.build_parser()) if a.type is float], module
    with pytest.raises(SystemExit) as e:
        train.main(["world-model", "--dataset", "x@v1", "--lr", "inf"])
    assert e.value.code == 2 and "--lr: must be a finite number, got 'inf'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["sweep", "--lambda", "0,nan", "--world-model", "wm.pt", "--dataset", "x@v1"])
    assert "finite" in capsys.readouterr().err
    assert finite_numbers  # the one home of the check


def test_viz_rollout_with_no_history_or_another_robots_data():
    from rwmu_models.config import WorldModelConfig
    from rwmu_models.errors import ModelError
    from rwmu_models.model import WorldModel
    from rwmu_viz.rollout import rollout_episode

    model = WorldModel(WorldModelConfig(state_dim=45, action_dim=12, ensemble_size=2, gru_hidden=8, gru_layers=1,
                                        head_hidden=(8,)))
    anymal = make_episode(load_profile("anymal_d"), 40)
    with pytest.raises(ModelError, match="--history 0"):
        rollout_episode(model, anymal, start=0, history=0, horizon=5)
    g1 = make_episode(load_profile("unitree_g1"), 40)
    with pytest.raises(ModelError, match="width 45, the dataset's is 96"):
        rollout_episode(model, g1, start=0, history=4, horizon=5)


# ------------------------------------------------------------------------------------------ names and labels
def test_a_name_with_a_trailing_newline_is_refused(env, capsys):
    catalog = Catalog(env / "catalog")
    with pytest.raises(CatalogError, match="must be lower-case"):
        make_dataset(catalog, "nl\n", [50])
    assert not catalog.root.exists() or not list(catalog.root.iterdir())
    from rwmu_data.mix import parse_budget

    assert parse_budget("100\n") == 100  # a budget is stripped first; the pattern still matches it whole


def test_a_tier_from_a_logs_metadata_is_checked(env, monkeypatch):
    from rwmu_data import demo
    from rwmu_data.ingest import ingest_logs
    from rwmu_data.robot_log import RobotLogWriter

    class Tiered(RobotLogWriter):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.metadata("rwmu.collect", {"tier": "../../etc/passwd"})

    monkeypatch.setattr(demo, "RobotLogWriter", Tiered)
    demo.write_demo_log(env / "a.mcap", "anymal_d", demo.DemoLogConfig(duration_s=2, habits="sim"))
    catalog = Catalog(env / "catalog")
    with pytest.raises(CatalogError, match=r"tier '\.\./\.\./etc/passwd' .* not one of random, medium"):
        ingest_logs([env / "a.mcap"], load_profile("anymal_d"), domain="sim", name="x", catalog=catalog)
    assert catalog.versions("x") == []
    ref, _ = ingest_logs([env / "a.mcap"], load_profile("anymal_d"), domain="sim", name="x", catalog=catalog,
                         tier="expert")  # the user's --tier wins over the record
    assert catalog.lineage(ref)["frames_by_tier"] == {"expert": catalog.lineage(ref)["frames"]}


def test_validate_checks_the_lineage_against_the_folder(env, capsys):
    catalog = Catalog(env / "catalog")
    a = make_dataset(catalog, "a", [50])
    make_dataset(catalog, "b", [50])
    os.symlink(catalog.path(a), catalog.root / "b" / "v2")  # b@v2 is a link to a@v1
    assert catalog.validate("b@v1") == []
    problems = catalog.validate("b@v2")
    assert problems and "the lineage is that of a@v1" in problems[0]
    assert data.main(["validate", "b@v2"]) == 1 and "INVALID" in capsys.readouterr().out


def test_escape_sequences_from_a_log_reach_a_terminal_escaped(env, monkeypatch):
    from rwmu_data.demo import DemoLogConfig, write_demo_log

    evil = "/imu\x1b]0;pwned\x07\x1b[2J"
    write_demo_log(env / "a.mcap", load_profile("anymal_d", {"imu": evil}), DemoLogConfig(duration_s=1, habits="sim"))

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    monkeypatch.setattr(sys, "stdout", tty)
    assert data.main(["inspect", str(env / "a.mcap")]) == 0
    shown = tty.getvalue()
    assert "\x1b" not in shown and "\x07" not in shown and "/imu\\x1b]0;pwned\\x07\\x1b[2J" in shown
    assert printable("a\tb\nc\x1b[1mbold\x1b[0m\r\x9b") == "a\tb\nc\x1b[1mbold\x1b[0m\\x0d\\x9b"


# ------------------------------------------------------------------------------------------ budgets of 0
def test_a_budget_of_0_is_refused_not_read_as_the_presets(env, capsys):
    from rwmu_rl.behaviour.policy import PPOConfig
    from rwmu_rl.errors import ImaginationError, PolicyError
    from rwmu_rl.policy_training import PolicyTrainConfig

    for name in ("num_envs", "steps_per_env", "gradient_steps", "updates_per_step"):
        with pytest.raises(ImaginationError, match=f"`{name}`.*>= 1, got 0"):
            PolicyTrainConfig.from_settings(dataset="x@v1", **{name: 0})
    assert PolicyTrainConfig.from_settings(dataset="x@v1", iterations=0).budget.iterations == 0  # 0 iterations means 0
    with pytest.raises(PolicyError, match="num_steps_per_env"):
        PPOConfig(num_steps_per_env=0)
    one_line_error(capsys, train.main(["policy", "--algo", "bc", "--dataset", "x@v1", "--gradient-steps", "0"]),
                   "gradient_steps")
    one_line_error(capsys, train.main(["policy", "--dataset", "x@v1", "--world-model", "w.pt", "--num-envs", "0"]),
                   "num_envs")
    for argv in (["tiers", "--run", "r", "--episodes", "0"], ["world-model", "--dataset", "x", "--checkpoint-every",
                                                              "0"]):
        with pytest.raises(SystemExit) as e:
            train.main(argv)
        assert e.value.code == 2 and ">= 1, got '0'" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ trainings
def test_a_non_finite_world_model_loss_stops_training(env, capsys):
    from rwmu_data.dataset import read_frames
    from rwmu_models.config import TrainConfig
    from rwmu_models.errors import ModelError
    from rwmu_models.train import train_world_model

    catalog = Catalog(env / "catalog")
    ref = make_dataset(catalog, "src", [60, 60])
    frames = read_frames(catalog.path(ref))
    frames.columns["observation.state"] = frames.columns["observation.state"].copy()
    frames.columns["observation.state"][::7, 3] = np.inf  # a float32 overflow, as an ingest once let through
    config = TrainConfig(iterations=3, batch_size=4, history=4, forecast=2, val_windows=4, val_every=1,
                         checkpoint_every=1)
    small = {"ensemble_size": 2, "gru_hidden": 8, "gru_layers": 1, "head_hidden": (8,)}
    with pytest.raises(ModelError, match="training stopped at iteration 1: the loss is (nan|inf)"):
        train_world_model(frames, small, config, out_dir=env / "wm", progress=False)
    assert not (env / "wm" / "last.pt").exists()  # nothing claims a trained model


def test_a_world_model_killed_early_resumes(env, capsys):
    """kill -9 at iteration ~10, long before 250: --checkpoint-every (default 50) left a last.pt to resume."""
    from rwmu_models.checkpoint import load_checkpoint

    make_dataset(Catalog(env / "catalog"), "src", [80, 80])
    argv = ["world-model", "--dataset", "src@v1", "--ensemble", "2", "--batch-size", "4", "--val-windows", "4",
            "--history", "4", "--forecast", "2", "--checkpoint-every", "3", "--no-progress", "--out", "wm"]
    p = subprocess.Popen([BIN / "rwmu-train", *argv, "--iterations", "100000"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, env=script_env(env), cwd=env)
    try:
        deadline = time.monotonic() + 90
        while not (env / "wm" / "last.pt").exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.1)
    finally:
        p.kill()
        p.wait()
    done = int(load_checkpoint(env / "wm" / "last.pt")["iteration"])
    assert 3 <= done < 250 and done % 3 == 0
    assert train.main([*argv, "--iterations", str(done + 2), "--resume"]) == 0
    assert int(load_checkpoint(env / "wm" / "last.pt")["iteration"]) == done + 2
    assert not list((env / "wm").glob(".*.tmp-*"))


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    dead = tmp_path / ".runner_last.pt.tmp-999999999-deadbeef"
    live = tmp_path / f".policy.pt.tmp-{os.getppid()}-cafef00d"
    old = tmp_path / ".last.pt.tmp-0badf00d"  # an older rwmu's name, without a pid
    fresh = tmp_path / ".best.pt.tmp-12345678"
    for f in (dead, live, old, fresh):
        f.write_bytes(b"x")
    os.utime(old, (time.time() - 3 * 86400,) * 2)
    assert sorted(remove_stale_temporaries(tmp_path)) == sorted([dead, old])
    assert live.exists() and fresh.exists()


@pytest.fixture(scope="module")
def imagination_world(tmp_path_factory):
    """A 4-episode anymal_d dataset of plausible frames and an untrained RWM-U (B = 3) checkpoint of it."""
    from rwmu_data.dataset import read_frames
    from rwmu_models.checkpoint import save_checkpoint
    from rwmu_models.config import WorldModelConfig
    from rwmu_models.model import WorldModel, normalization_stats
    from tests.rl.test_imagination import healthy_episode

    root = tmp_path_factory.mktemp("imagination")
    catalog, profile, rng = Catalog(root / "catalog"), load_profile("anymal_d"), np.random.default_rng(0)
    eps = [healthy_episode(profile, 40, rng, first_row=i * 40, failed=i == 2) for i in range(4)]
    ref = catalog.create("tiny", profile, eps, {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    torch.manual_seed(0)
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=16,
                              gru_layers=1, head_hidden=(16,))
    model = WorldModel(config)
    model.set_normalization(normalization_stats(read_frames(catalog.path(ref)).columns))
    save_checkpoint(root / "wm.pt", {"model_config": config.to_dict(), "model": model.state_dict(),
                                     "lineage": {"dataset": str(ref)}})
    return {"catalog": catalog, "ref": str(ref), "ckpt": root / "wm.pt"}


def _imagination(world, **overrides):
    from rwmu_rl.imagination import ImaginationConfig

    return ImaginationConfig(**{"world_model": str(world["ckpt"]), "dataset": world["ref"],
                                "catalog": str(world["catalog"].root), "num_envs": 8, "history": 6, "seed": 3,
                                "max_episode_length": 6, **overrides})


def test_ppo_killed_after_its_curve_resumes_where_its_checkpoint_is(imagination_world, tmp_path):
    """kill -9 between the curve lines and runner_last.pt: on --resume the curve is cut back to the checkpoint,
    the killed writer's temporary is removed, and a damaged runner_last.pt is one line, not a traceback."""
    from rwmu_rl.errors import PolicyError
    from rwmu_rl.imagination import imagination_ppo, train_in_imagination

    config, ppo, out = _imagination(imagination_world), imagination_ppo(num_steps_per_env=3), tmp_path / "run"
    train_in_imagination(config, ppo, 2, out, save_interval=2)
    curve_path = out / "curve.jsonl"
    lines = curve_path.read_text().splitlines()
    extra = [json.dumps({**json.loads(lines[-1]), "iteration": i}) for i in (3, 4, 5)]
    curve_path.write_text("\n".join([*lines, *extra]) + '\n{"iteration": 6, "env_')  # and a line cut short
    stale = out / ".runner_last.pt.tmp-999999999-deadbeef"
    stale.write_bytes(b"half a checkpoint")
    curve = train_in_imagination(config, ppo, 3, out, save_interval=2, resume=True)
    assert [r["iteration"] for r in curve] == [1, 2, 3]
    assert [json.loads(x)["iteration"] for x in curve_path.read_text().splitlines()] == [1, 2, 3]
    assert not stale.exists()
    blob = (out / "runner_last.pt").read_bytes()
    (out / "runner_last.pt").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(PolicyError, match="runner_last.pt is not a readable PPO checkpoint"):
        train_in_imagination(config, ppo, 4, out, save_interval=2, resume=True)


def test_ppo_whose_policy_turns_nan_stops_with_an_error(imagination_world, tmp_path):
    """A diverged PPO (nan weights; here a nan actor to start from) is a one-line error, not "done" with exit 0."""
    from rwmu_rl.algorithms.bc import policy_meta
    from rwmu_rl.behaviour.policy import build_actor, save_policy
    from rwmu_rl.errors import PolicyError
    from rwmu_rl.imagination import imagination_ppo, train_in_imagination

    ppo = imagination_ppo(num_steps_per_env=3)
    actor = build_actor(48, 12, ppo)
    with torch.no_grad():
        for p in actor.parameters():
            p.fill_(float("nan"))
    save_policy(tmp_path / "nan.pt", actor, policy_meta("anymal-velocity", 48, 12, 0.5, [0.0] * 12, ppo, "BC", {}))
    with pytest.raises(PolicyError, match="PPO training stopped near iteration 1: the policy's weights became nan"):
        train_in_imagination(_imagination(imagination_world), ppo, 2, tmp_path / "run", init_policy=tmp_path / "nan.pt")
    assert not (tmp_path / "run" / "runner_last.pt").exists()


def test_a_non_finite_offline_loss_stops_training():
    from rwmu_rl.algorithms.bc import BCConfig, train_bc
    from rwmu_rl.algorithms.sac import SACError

    obs, action = torch.randn(64, 48), torch.randn(64, 12)
    assert len(train_bc({"obs": obs, "action": action}, BCConfig(batch_size=16), 3, meta={}))
    action[5, 2] = float("inf")
    with pytest.raises(SACError, match="BC training stopped at gradient step 1: loss/action_mse is (nan|inf)"):
        train_bc({"obs": obs, "action": action}, BCConfig(batch_size=64), 3, meta={})


def test_a_json_stamp_of_1e400_is_a_rejected_message_not_a_traceback():
    from types import SimpleNamespace as NS

    from rwmu_data.streams import RejectedMessage, header_stamp_ns

    def msg(sec, nanosec):
        return NS(header=NS(stamp=NS(sec=sec, nanosec=nanosec)))

    assert header_stamp_ns(msg(2, 5)) == 2_000_000_005
    for sec, nanosec in ((json.loads("1e400"), 0), (json.loads("1" + "0" * 400), 0), (1 << 40, 0), ("x", 0)):
        with pytest.raises(RejectedMessage, match="header stamp"):
            header_stamp_ns(msg(sec, nanosec))
