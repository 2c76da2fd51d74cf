"""The results manifest: ``results/<task>/results.json``, one entry per file kept in ``results/<task>/``.

A program finds "the MOPO-PPO row" by keys, never by parsing titles: every entry has a ``role`` (what the file is),
policies an ``algo`` from :data:`ALGOS`, a ``recipe`` (a name of ``rwmu_rl.recipes`` or None), ``departure`` (True
when the settings are in neither rwm-u.tex nor the authors' code) and ``headline`` (the row the README's table shows
for its algo and recipe). ``file`` and ``sha256`` tie an entry to its bytes, so that a test can tell when a file
changed without its entry. ``results/README.md`` is generated from the manifests (:func:`render_readme`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from rwmu_data.errors import RwmuError

SCHEMA = "rwmu-results/1"
ROLES = ("policy", "world_model", "gate", "sweep", "world_model_eval", "experiment")
"""policy: a checkpoint scored on the task's "real" robot; world_model: a world-model checkpoint; gate: an
``rwmu-eval imagination`` report; sweep: an ``rwmu-train sweep`` report or figure; world_model_eval: an
``rwmu-eval world-model`` report or figure; experiment: a file of a ``docs/experiments/`` page."""
ALGOS = ("expert", "bc", "iql", "cql", "mopo-ppo", "mbpo-ppo", "mopo", "mbpo")
"""Policy algo keys: ``expert`` is the collecting behaviour policy (online PPO), the rest ``rwmu-train policy
--algo``'s."""
FAILURE_RULES = ("paper", "thigh")
"""The failure rule a score was measured under (``rwmu-eval policy --failure-rule``); the arm has no falls."""
ENTRY_KEYS = ("id", "role", "title", "file", "sha256", "algo", "recipe", "departure", "headline", "world_model",
              "dataset", "config_hash", "command", "train_wall_s", "scores", "docs", "notes")
SCORE_KEYS = ("domain", "episodes", "eval_seed", "eval_seeds", "failure_rule", "normalized_return_mean",
              "normalized_return_std", "normalized_return_sem", "seed_means", "failure_rate", "tracking_error_mps",
              "final_position_error_m", "final_orientation_error_rad")
"""A score's keys. Over several evaluation seeds (``eval_seeds``) the means are over the seeds' means, ``seed_means``
lists them and ``normalized_return_sem`` is their standard error; ``eval_seed`` is the first seed."""


class ResultsError(RwmuError):
    """A results manifest that does not match its folder or its schema."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def config_hash(meta: dict) -> str:
    """A policy's training settings as one hash: its checkpoint's metadata without lineage and iteration, so that
    two policies trained alike share it whatever data or stopping point they had."""
    settings = {k: v for k, v in meta.items() if k not in ("lineage", "iteration")}
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def load_manifest(folder: Path) -> dict:
    """``folder/results.json``, its schema checked (not its files: :func:`check_manifest`)."""
    path = Path(folder) / "results.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ResultsError(f"{path}: cannot read the results manifest ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("schema") != SCHEMA:
        raise ResultsError(f"{path}: `schema` must be {SCHEMA!r}; rewrite it with scripts/results_table.py")
    ids = set()
    for e in manifest.get("entries", []):
        where = f"{path}: entry {e.get('id')!r}"
        if set(e) != set(ENTRY_KEYS):
            raise ResultsError(f"{where}: keys must be {', '.join(ENTRY_KEYS)}; has {', '.join(sorted(e))}")
        if e["id"] in ids:
            raise ResultsError(f"{where}: the id is used twice")
        ids.add(e["id"])
        if e["role"] not in ROLES:
            raise ResultsError(f"{where}: `role` must be one of {', '.join(ROLES)}, got {e['role']!r}")
        if e["role"] == "policy":
            if e["algo"] not in ALGOS:
                raise ResultsError(f"{where}: `algo` must be one of {', '.join(ALGOS)}, got {e['algo']!r}")
            bad = set(e["scores"]) - set(SCORE_KEYS)
            if bad:
                raise ResultsError(f"{where}: unknown score keys {', '.join(sorted(bad))}")
            if e["scores"].get("failure_rule") not in FAILURE_RULES + (None,):
                raise ResultsError(f"{where}: `failure_rule` must be one of {', '.join(FAILURE_RULES)} or null")
    for e in manifest.get("entries", []):
        if e["world_model"] is not None and e["world_model"] not in ids:
            raise ResultsError(f"{path}: entry {e['id']!r}: world_model {e['world_model']!r} is no entry's id")
    return manifest


def check_manifest(folder: Path) -> list[str]:
    """What does not match between ``folder``'s manifest and its files: a missing file, a changed sha256, a file no
    entry lists. Empty when they match."""
    folder = Path(folder)
    manifest = load_manifest(folder)
    problems = []
    listed = set()
    for e in manifest["entries"]:
        path = folder / e["file"]
        listed.add(path.resolve())
        if not path.is_file():
            problems.append(f"{e['id']}: {path} is missing")
        elif sha256_file(path) != e["sha256"]:
            problems.append(f"{e['id']}: {path} changed (its sha256 is not the manifest's)")
    for path in sorted(folder.rglob("*")):
        if path.is_file() and path.name != "results.json" and path.resolve() not in listed:
            problems.append(f"{path} is in no entry of {folder / 'results.json'}")
    return problems


def find(manifest: dict, *, role: str | None = None, algo: str | None = None, recipe: str | None = None,
         headline: bool | None = None, departure: bool | None = None) -> list[dict]:
    """The entries that match every filter given."""
    want = {"role": role, "algo": algo, "recipe": recipe, "headline": headline, "departure": departure}
    return [e for e in manifest["entries"] if all(v is None or e[k] == v for k, v in want.items())]


def add_file(folder: Path, file: str, *, id: str, role: str, title: str, docs: str | None = None,
             command: str | None = None, notes: str | None = None) -> dict:
    """Add (or refresh, same id) the entry of a report, figure or model file kept in ``folder``, and write the
    manifest. Policies go through ``scripts/results_table.py``, which scores them.

    Raises:
        ResultsError: no such file, a policy role, or an id that names another file.
    """
    folder = Path(folder)
    if role not in ROLES or role == "policy":
        raise ResultsError(f"`role` must be one of {', '.join(r for r in ROLES if r != 'policy')}, got {role!r} "
                           "(policies: scripts/results_table.py)")
    if not (folder / file).is_file():
        raise ResultsError(f"{folder / file}: no such file to list")
    manifest = load_manifest(folder)
    entry = dict.fromkeys(ENTRY_KEYS) | {"id": id, "role": role, "title": title, "file": file,
                                         "sha256": sha256_file(folder / file), "departure": False,
                                         "headline": False, "scores": {}, "docs": docs, "command": command,
                                         "notes": notes}
    entries = manifest["entries"]
    old = next((i for i, e in enumerate(entries) if e["id"] == id), None)
    if old is not None and entries[old]["file"] != file:
        raise ResultsError(f"id {id!r} already names {entries[old]['file']}; choose another id")
    if old is None:
        entries.append(entry)
    else:
        entries[old] = entry
    write_manifest(folder, manifest)
    return entry


def write_manifest(folder: Path, manifest: dict) -> None:
    """``folder/results.json`` in its one layout (indent 1, key order kept), written atomically."""
    from rwmu_data.files import atomic_write

    text = json.dumps(manifest, indent=1) + "\n"
    atomic_write(Path(folder) / "results.json", lambda tmp: tmp.write_text(text))


def _score_cell(s: dict) -> str:
    if not s:
        return ""
    cell = f"{s['normalized_return_mean']:.3f}"
    if s.get("normalized_return_sem") is not None:
        cell += f" +- {s['normalized_return_sem']:.3f} ({len(s['eval_seeds'])} seeds)"
    if s.get("failure_rule"):
        cell += f", {100 * s['failure_rate']:.1f}% falls ({s['failure_rule']} rule)"
    return cell


def render_readme(results: Path) -> str:
    """``results/README.md``: every task's policies (headline rows first), world models and reports, from the
    manifests under ``results``."""
    lines = ["# Results", "",
             "Generated from `results/<task>/results.json` by `rwmu-eval results --write-readme`; do not edit by hand.",
             ("Scores: normalized return on the task's \"real\" MuJoCo robot (1 = perfect tracking), the share of "
              "episodes that fall and the failure rule it was measured under. `headline` rows are the README's table. "
              "Commands and context: the `docs` link of each row."), ""]
    for folder in sorted(p for p in Path(results).iterdir() if (p / "results.json").is_file()):
        m = load_manifest(folder)
        ev = m.get("eval", {})
        lines += [f"## {m['task']}", "", ev.get("summary", ""), "",
                  "| id | algo | recipe | headline | departure | score on real | world model | docs |",
                  "|---|---|---|---|---|---|---|---|"]
        policies = sorted(find(m, role="policy"), key=lambda e: (not e["headline"], e["departure"], e["algo"], e["id"]))
        for e in policies:
            lines.append(f"| [`{e['id']}`]({folder.name}/{e['file']}) | {e['algo']} | {e['recipe'] or ''} | "
                         f"{'yes' if e['headline'] else ''} | {'yes' if e['departure'] else ''} | "
                         f"{_score_cell(e['scores'])} | {e['world_model'] or ''} | "
                         + (f"[docs](../{e['docs']})" if e["docs"] else "") + " |")
        lines += ["", "| id | role | file | docs |", "|---|---|---|---|"]
        for e in sorted((e for e in m["entries"] if e["role"] != "policy"), key=lambda e: (e["role"], e["id"])):
            lines.append(f"| `{e['id']}` | {e['role']} | [{e['file']}]({folder.name}/{e['file']}) | "
                         + (f"[docs](../{e['docs']})" if e["docs"] else "") + " |")
        lines.append("")
    return "\n".join(lines)


__all__ = [
    "ALGOS",
    "ENTRY_KEYS",
    "FAILURE_RULES",
    "ROLES",
    "SCHEMA",
    "SCORE_KEYS",
    "ResultsError",
    "add_file",
    "check_manifest",
    "config_hash",
    "find",
    "load_manifest",
    "render_readme",
    "sha256_file",
    "write_manifest",
]
