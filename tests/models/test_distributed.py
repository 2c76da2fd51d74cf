"""Data-parallel training on 2 CPU processes (gloo), launched as torchrun would: RANK / WORLD_SIZE / LOCAL_RANK.

One ``torch.multiprocessing.spawn`` of 2 workers (about 10 s: each process imports torch and builds an optimizer)
serves the two multi-process tests: each worker runs both scenarios and writes what the parent checks to files
beside the run folders, whose contents are checked too.
"""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import multiprocessing as mp

from rwmu_data.catalog import Catalog
from rwmu_models import distributed
from rwmu_models.checkpoint import load_checkpoint
from rwmu_models.config import TrainConfig
from rwmu_models.errors import ModelError
from rwmu_models.loss import forecast_loss
from rwmu_models.train import build_trainer, train_world_model
from tests.factories import make_dataset
from tests.models.systems import oscillator_frames

M, N = 8, 4
SMALL = {"ensemble_size": 3, "gru_hidden": 16, "head_hidden": (16,)}
WORLD = 2
TIMEOUT_S = 60  # a collective that waits longer fails the worker instead of hanging the test


def small_config(**kw) -> TrainConfig:
    # Mean feedback: no sample noise, so one rank's step can be redone by hand bit for bit.
    base = {"iterations": 4, "batch_size": 16, "history": M, "forecast": N, "lr": 3e-3, "val_windows": 32,
            "val_every": 2, "checkpoint_every": 2, "precision": "fp32", "feedback": "mean"}
    return TrainConfig(**{**base, **kw})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(worker, tmp_path: Path) -> None:
    """Run ``worker(rank, out)`` in WORLD processes joined by a gloo group, as under torchrun."""
    mp.spawn(_entry, args=(worker, _free_port(), str(tmp_path)), nprocs=WORLD, join=True)


def _both(rank: int, out: Path) -> None:
    for name, scenario in (("one_step", _one_step), ("run", _run_and_resume)):
        (out / name).mkdir(exist_ok=True)
        scenario(rank, out / name)


@pytest.fixture(scope="module")
def spawned(tmp_path_factory) -> Path:
    """The folder where 2 gloo workers left both scenarios' results."""
    out = tmp_path_factory.mktemp("ddp")
    _launch(_both, out)
    return out


def _entry(rank: int, worker, port: int, out: str) -> None:
    torch.set_num_threads(1)  # as tests/models/conftest.py: tiny tensors, 2 shared cores
    os.environ.update({"RANK": str(rank), "LOCAL_RANK": str(rank), "WORLD_SIZE": str(WORLD),
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)})
    with distributed.process_group("cpu", timeout_s=TIMEOUT_S) as device:
        assert device == "cpu" and distributed.world_size() == WORLD and distributed.rank() == rank
        worker(rank, Path(out))


# --------------------------------------------------------------------------------------- one step by hand
def _one_step(rank: int, out: Path) -> None:
    frames = oscillator_frames(num_episodes=4)
    with pytest.raises(ModelError, match="`batch_size` must be a multiple of the 2 processes"):
        build_trainer(frames, dict(SMALL), small_config(batch_size=15))
    trainer = build_trainer(frames, dict(SMALL), small_config(bootstrap=False, grad_clip=0.0))
    gen = torch.Generator().set_state(trainer.sample_gen.get_state())  # the windows train_step is about to draw
    batch = trainer.train_sampler.sample(trainer.rank_batch_size, generator=gen)
    stats = trainer.train_step()
    model = trainer.model
    torch.save({"batch": batch, "stats": stats, "params": {k: v.detach().clone() for k, v in model.named_parameters()},
                "grads": {k: v.grad.clone() for k, v in model.named_parameters() if v.grad is not None}},
               out / f"rank{rank}.pt")


def test_one_step_averages_gradients_and_equals_the_union_batch(spawned):
    tmp_path = spawned / "one_step"
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(WORLD))
    assert len(r0["batch"]["start"]) == len(r1["batch"]["start"]) == 8  # batch 16 split over 2 ranks
    assert not torch.equal(r0["batch"]["start"], r1["batch"]["start"])  # each rank draws its own windows
    for k in r0["params"]:  # the replicas stay identical, bit for bit
        assert torch.equal(r0["params"][k], r1["params"][k]), k
    assert r0["stats"] == r1["stats"]  # losses are averaged over ranks too

    # The same step by hand in this process: build_trainer seeds the same initial weights.
    cfg = small_config(bootstrap=False, grad_clip=0.0)
    trainer = build_trainer(oscillator_frames(num_episodes=4), dict(SMALL), cfg)
    model = trainer.model

    def grads(batch):
        model.zero_grad(set_to_none=True)
        loss, _ = forecast_loss(model, batch, cfg)
        loss.backward()
        return {k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None}

    g0, g1 = grads(r0["batch"]), grads(r1["batch"])
    union = grads({k: torch.cat([r0["batch"][k], r1["batch"][k]]) for k in r0["batch"]})
    assert set(r0["grads"]) == set(g0)
    for k in g0:
        hand = (g0[k] + g1[k]) / 2  # the all-reduce mean of the two ranks' gradients
        torch.testing.assert_close(r0["grads"][k], hand, rtol=1e-5, atol=1e-7, msg=k)
        # Equal halves and no bootstrap: mean over 16 windows = (mean over first 8 + mean over last 8) / 2.
        torch.testing.assert_close(union[k], hand, rtol=1e-5, atol=1e-7, msg=k)
    trainer.optimizer.step()  # Adam on the union batch's gradient (still in .grad)
    for k, p in model.named_parameters():
        torch.testing.assert_close(r0["params"][k], p.detach(), rtol=1e-5, atol=1e-6, msg=k)


# --------------------------------------------------------------------------------------- a run and its resume
def _run_and_resume(rank: int, out: Path) -> None:
    frames = oscillator_frames(num_episodes=4)
    cfg = {"feedback": "sample"}  # bootstrap weights and feedback noise drawn per rank
    trainer = build_trainer(frames, dict(SMALL), small_config(**cfg), out_dir=out / "whole")
    trainer.run(progress=False)
    torch.save({k: v.detach().clone() for k, v in trainer.model.state_dict().items()}, out / f"rank{rank}.pt")
    torch.save(trainer.metrics, out / f"metrics{rank}.pt")
    train_world_model(frames, dict(SMALL), small_config(**cfg, iterations=2), out_dir=out / "cut", progress=False)
    result = train_world_model(frames, dict(SMALL), small_config(**cfg), out_dir=out / "cut", resume=True,
                               progress=False)
    assert result.iterations == 4 and result.last.is_file()  # rank 0's files are complete when any rank returns


def test_run_writes_only_on_rank_0_and_resumes_exactly(spawned):
    tmp_path = spawned / "run"
    a, b = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(WORLD))
    for k in a:
        assert torch.equal(a[k], b[k]), k
    metrics = [torch.load(tmp_path / f"metrics{r}.pt", weights_only=True) for r in range(WORLD)]
    assert metrics[0] == metrics[1]  # validation sums are all-reduced: one best-checkpoint decision

    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert sorted(p.name for p in whole.iterdir()) == ["best.pt", "last.pt", "run.json", "tb"]
    assert len(list((whole / "tb").iterdir())) == 1  # one TensorBoard writer: rank 0's
    assert len(list((cut / "tb").iterdir())) == 2  # rank 0's, once per call
    full, resumed = load_checkpoint(whole / "last.pt"), load_checkpoint(cut / "last.pt")
    assert len(full["rng"]["ranks"]) == WORLD
    assert not torch.equal(full["rng"]["ranks"][0]["sample"], full["rng"]["ranks"][1]["sample"])
    assert torch.equal(full["rng"]["ranks"][0]["sample"], full["rng"]["sample"])  # rank 0 in the one-process keys
    assert resumed["iteration"] == full["iteration"] == 4
    for k in full["model"]:  # resumed on 2 ranks, every rank's streams restored: the same run
        assert torch.equal(full["model"][k], resumed["model"][k]), k
        assert torch.equal(full["model"][k], a[k]), k
    for r in range(WORLD):
        for s in ("sample", "noise"):
            assert torch.equal(full["rng"]["ranks"][r][s], resumed["rng"]["ranks"][r][s]), (r, s)
    assert full["metrics"] == resumed["metrics"] == metrics[0]


# --------------------------------------------------------------------------------------- the CLI under torchrun
@pytest.mark.slow  # torchrun's agent and 2 fresh processes: about 15 s alone
def test_cli_under_torchrun_trains_on_two_processes(tmp_path):
    """``torchrun --standalone --nproc_per_node 2 -m cli.train world-model ...`` as a user types it ."""
    make_dataset(Catalog(tmp_path / "catalog"), "tiny", [60, 60, 60, 60])
    out = tmp_path / "run"
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "RWMU_CATALOG": str(tmp_path / "catalog"),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(WORLD),
           "-m", "cli.train", "world-model", "--dataset", "tiny@v1", "--ensemble", "2", "--out", str(out),
           "--iterations", "3", "--batch-size", "8", "--history", "8", "--forecast", "4", "--val-every", "2",
           "--val-windows", "16", "--precision", "fp32", "--no-progress"]
    done = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("fp32 on cpu x 2 processes (4 windows each)") == 1  # rank 0 alone prints
    assert done.stdout.count("done: 3 iterations") == 1
    assert len(list((out / "tb").iterdir())) == 1 and len(load_checkpoint(out / "last.pt")["rng"]["ranks"]) == WORLD


# --------------------------------------------------------------------------------------- one process
def test_single_process_helpers_are_no_ops(monkeypatch):
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(key, raising=False)
    assert not distributed.launched() and not distributed.active()
    assert (distributed.rank(), distributed.world_size(), distributed.local_rank(), distributed.is_main()) == (
        0, 1, 0, True)
    x = torch.tensor([1.0, 3.0])
    assert distributed.all_reduce_mean(x) is x and x.tolist() == [1.0, 3.0]
    distributed.all_reduce_mean_([x])
    distributed.barrier()
    assert distributed.all_gather_object({"a": 1}) == [{"a": 1}]
    with distributed.process_group("cuda") as device:  # no torchrun: the device is passed through, no group
        assert device == "cuda" and not torch.distributed.is_initialized()
    assert distributed.rank_seed(7) == distributed.rank_seed(7, 0) == 7  # rank 0 keeps the single-process seed
    others = {distributed.rank_seed(7, r) for r in (1, 2, 3)}
    assert len(others) == 3 and not others & {7, 8, 9}  # no rank replays another's (or the noise seed + 1) stream


def test_torchrun_gpu_placement_errors(monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert distributed.launched() and distributed.local_rank() == 1
    assert distributed.resolve_device("cpu") == "cpu"
    with pytest.raises(ModelError, match="--device cuda:0 under torchrun would put every process on one GPU"):
        distributed.resolve_device("cuda:0")
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ModelError, match="LOCAL_RANK 1 has no GPU: 1 visible here"):
        distributed.resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert distributed.resolve_device("cuda") == "cuda:1"
