"""The step runner of ``rwmu-repro``: each step one of our own commands in a subprocess, recorded, resumable.

An experiment is a list of steps, each a command line of ``rwmu-data``, ``rwmu-train`` or ``rwmu-eval`` exactly
as a user would type it (so that ``commands.json`` can be pasted into a shell). The runner keeps its records in
the experiment's folder::

    OUT/
    ├── commands.json        per step: index, name, command, exit code, wall time, log, outputs, status
    └── logs/
        ├── 01-collect-real-expert.log     the step's stdout and stderr, its command on the first line
        └── ...

A rerun skips every step recorded as done whose outputs (files, or a dataset in the catalog) still exist, and a
step that creates a dataset the catalog already holds reuses that dataset (a dataset version is never written
twice). A step stopped part-way (a killed session, a failure) that left its checkpoint (``Step.resume_from``) runs
again with ``--resume``, so a training of hours survives the session that started it. A failed step stops the
experiment with one line naming the step and its log.
"""

from __future__ import annotations

import json
import logging
import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from rwmu_data.files import write_json
from rwmu_rl.errors import ReproError

log = logging.getLogger(__name__)

FORMAT = "rwmu-repro-commands/1"
"""The ``format`` key of ``commands.json``."""

SCRIPTS = {"rwmu-data": "cli.data", "rwmu-train": "cli.train", "rwmu-eval": "cli.eval", "rwmu-viz": "cli.viz",
           "rwmu-export": "cli.export"}
"""Our console scripts -> their modules (run as ``python -m MODULE`` where the script is not installed)."""


@dataclass(frozen=True, kw_only=True)
class Step:
    """One command of an experiment."""

    name: str
    """Unique within the experiment, e.g. ``collect-real-expert``; names the log file."""
    argv: tuple[str, ...]
    """The command line, its program first (``rwmu-data``, ...; any other program runs as given)."""
    outputs: tuple[str, ...] = ()
    """Files the step writes: all must exist after it for it to count as done."""
    dataset: str | None = None
    """The dataset name the step creates in the catalog (a new version of it), if any."""
    resume_from: str | None = None
    """The checkpoint the command leaves as it goes (a training's ``last.pt``); where it exists when the step runs,
    the command continues from it with ``--resume``."""


@dataclass(frozen=True, kw_only=True)
class StepResult:
    """What :meth:`StepRunner.run` did with a step."""

    step: Step
    index: int
    status: Literal["done", "skipped", "reused"]
    """``done``: ran now; ``skipped``: done before, outputs in place; ``reused``: its dataset existed already."""
    wall_s: float
    """Seconds the command ran (now, or when it ran before)."""
    log: Path
    dataset: str | None = None
    """The concrete ``name@vN`` of the step's dataset, if it has one."""


@dataclass(kw_only=True)
class StepRunner:
    """Runs an experiment's steps in order, recording them in ``out/commands.json`` (see the module docstring)."""

    out: Path
    """The experiment's folder."""
    experiment: str
    """Its name, recorded in ``commands.json``."""
    catalog: Path | None = None
    """``--catalog`` for every command (inserted after the program); None: theirs ($RWMU_CATALOG, else the default)."""
    settings: dict = field(default_factory=dict)
    """The experiment's settings, recorded beside the steps."""
    results: list[StepResult] = field(default_factory=list)
    """The steps run so far in this invocation."""

    def __post_init__(self):
        self.out = Path(self.out)
        self._records: dict[str, dict] = {}
        self._planned: list[str] = []
        path = self.out / "commands.json"
        if path.is_file():
            try:
                data = json.loads(path.read_text())
                self._records = {r["name"]: r for r in data.get("steps", [])}
            except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
                raise ReproError(f"{path}: cannot read it as the record of an experiment ({e}); move it away to "
                                 "start the experiment afresh") from None

    @property
    def commands_file(self) -> Path:
        return self.out / "commands.json"

    def argv(self, step: Step) -> tuple[str, ...]:
        """The command line as recorded: ``--catalog`` right after our program, when the runner has one."""
        if self.catalog is not None and step.argv[0] in SCRIPTS:
            return (step.argv[0], "--catalog", str(self.catalog), *step.argv[1:])
        return step.argv

    def run(self, step: Step) -> StepResult:
        """Run ``step`` unless it is done already (see the module docstring).

        Raises:
            ReproError: the command exited non-zero or did not write its outputs; one line naming the step, its
                exit code and its log file.
        """
        if step.name in self._planned:
            raise ReproError(f"step {step.name!r} is planned twice in {self.experiment}: step names must be unique")
        self._planned.append(step.name)
        index = len(self._planned)  # the step's place in the plan, failed ones included: stable across reruns
        argv = self.argv(step)
        command = shlex.join(argv)
        log_path = self.out / "logs" / f"{index:02d}-{step.name}.log"
        record = self._records.get(step.name)
        if record and record.get("status") in ("done", "reused") and record.get("command") == command \
                and self._outputs_exist(step):
            log.info("%02d %s: done before (%.1f s), skipped", index, step.name, float(record["wall_s"]))
            return self._keep(StepResult(step=step, index=index, status="skipped", wall_s=float(record["wall_s"]),
                                         log=log_path, dataset=self._resolve(step.dataset)))
        if step.dataset is not None and self._resolve(step.dataset) is not None:
            ref = self._resolve(step.dataset)
            log.info("%02d %s: %s is in the catalog already, reused", index, step.name, ref)
            self._record(index, step, command, log_path, status="reused", exit_code=None, wall_s=0.0, dataset=ref)
            return self._keep(StepResult(step=step, index=index, status="reused", wall_s=0.0, log=log_path,
                                         dataset=ref))
        resumed = step.resume_from is not None and Path(step.resume_from).is_file()
        if resumed:  # the step's identity stays its command without the flag (the record's ``command``)
            argv = (*argv, "--resume")
        log.info("%02d %s: %s", index, step.name, shlex.join(argv))
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "a" if resumed and log_path.is_file() else "w") as f:
            f.write(f"$ {shlex.join(argv)}\n")
            f.flush()
            t0 = time.perf_counter()
            code = subprocess.run(_executable(argv), check=False, stdout=f, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, env=os.environ | {"PYTHONUNBUFFERED": "1"}).returncode
            wall_s = time.perf_counter() - t0
        missing = [p for p in step.outputs if not Path(p).exists()] if code == 0 else []
        if code == 0 and step.dataset is not None and self._resolve(step.dataset) is None:
            missing.append(f"dataset {step.dataset}")
        if code != 0 or missing:
            self._record(index, step, command, log_path, status="failed", exit_code=code, wall_s=wall_s)
            why = f"exited with code {code}" if code != 0 else f"did not write {missing[0]}"
            last = _last_line(log_path)
            raise ReproError(f"step {index:02d} {step.name} {why} after {wall_s:.1f} s (log: {log_path})"
                             + (f": {last}" if last else "") + "; fix it and rerun the same command to resume")
        ref = self._resolve(step.dataset)
        log.info("%02d %s: done in %.1f s", index, step.name, wall_s)
        self._record(index, step, command, log_path, status="done", exit_code=code, wall_s=wall_s, dataset=ref)
        return self._keep(StepResult(step=step, index=index, status="done", wall_s=wall_s, log=log_path, dataset=ref))

    def _keep(self, result: StepResult) -> StepResult:
        self.results.append(result)
        return result

    def _outputs_exist(self, step: Step) -> bool:
        files = all(Path(p).exists() for p in step.outputs)
        return files and (step.dataset is None or self._resolve(step.dataset) is not None)

    def _resolve(self, name: str | None) -> str | None:
        """``name@vN``, the latest version of ``name`` in the catalog; None if it has none (or no name)."""
        if name is None:
            return None
        from rwmu_data.catalog import Catalog

        catalog = Catalog(self.catalog)
        versions = catalog.versions(name)
        return f"{name}@v{versions[-1]}" if versions else None

    def _record(self, index: int, step: Step, command: str, log_path: Path, *, status: str, exit_code: int | None,
                wall_s: float, dataset: str | None = None) -> None:
        self._records[step.name] = {
            "index": index, "name": step.name, "command": command, "exit_code": exit_code,
            "wall_s": round(wall_s, 3), "log": str(log_path), "outputs": list(step.outputs), "dataset": dataset,
            "status": status, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        write_json(self.commands_file, {
            # where the commands ran, relative to this file's folder (no machine path in a shipped result)
            "format": FORMAT, "experiment": self.experiment,
            "cwd": os.path.relpath(os.getcwd(), self.commands_file.resolve().parent), "settings": self.settings,
            "steps": sorted(self._records.values(), key=lambda r: (r["index"], r["name"]))})


def _executable(argv: tuple[str, ...]) -> list[str]:
    """The process to start for ``argv``: our script beside this Python (its venv), else on PATH, else ``-m``."""
    program, rest = argv[0], list(argv[1:])
    if program not in SCRIPTS:
        return [program, *rest]
    beside = Path(sys.executable).parent / program
    if beside.is_file():
        return [str(beside), *rest]
    found = shutil.which(program)
    return [found, *rest] if found else [sys.executable, "-m", SCRIPTS[program], *rest]


def _last_line(path: Path, limit: int = 300) -> str:
    """The log's last non-empty line (our commands end a failure with one ``error: ...`` line), shortened."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    last = lines[-1] if len(lines) > 1 else ""  # the first line is the command itself
    return last if len(last) <= limit else last[:limit] + "..."


__all__ = ["FORMAT", "SCRIPTS", "Step", "StepResult", "StepRunner"]
