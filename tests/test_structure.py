"""The package's layering, read from the source with ``ast``: every import statement counts, at module level or inside
a function (a lazy import still runs, only later), except those under ``if TYPE_CHECKING:``."""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@cache
def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module and package under rwmu_rl/."""
    out = {}
    for f in sorted((ROOT / "rwmu_rl").rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _is_type_checking(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imported_names(tree: ast.AST, package: list[str]) -> set[str]:
    names, todo = set(), [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            todo.extend(node.orelse)  # the TYPE_CHECKING branch never runs
            continue
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)  # ``from pkg import submodule``
        todo.extend(ast.iter_child_nodes(node))
    return names


@cache
def _graph() -> dict[str, frozenset[str]]:
    """Module -> the rwmu_rl modules its import statements load (their parent packages included, but not the
    module's own parents: importing ``a.b`` runs ``a/__init__`` first, which may import ``a.b`` back)."""
    mods = _modules()
    graph = {}
    for name, f in mods.items():
        package = name.split(".") if f.name == "__init__.py" else name.split(".")[:-1]
        deps = set()
        for target in _imported_names(ast.parse(f.read_text(), str(f)), package):
            parts = target.split(".")
            for i in range(1, len(parts) + 1):
                dep = ".".join(parts[:i])
                if dep in mods and dep != name and not name.startswith(dep + "."):
                    deps.add(dep)
        graph[name] = frozenset(deps)
    return graph


def _reach(start: str) -> set[str]:
    graph, seen, todo = _graph(), set(), [start]
    while todo:
        for dep in graph[todo.pop()]:
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


def test_the_graph_reads_the_imports_it_should():
    """Module-level and function-level imports are edges; a TYPE_CHECKING import is not."""
    graph = _graph()
    assert "rwmu_rl.behaviour.policy" in graph["rwmu_rl.behaviour.ppo"]  # module level
    assert "rwmu_rl.tasks.registry" in graph["rwmu_rl.behaviour.policy"]  # inside RandomPolicy.__init__
    assert "rwmu_rl.collect.history" in graph["rwmu_rl.behaviour.ppo"]  # inside train_behaviour
    assert len(graph) > 50


def test_policy_checkpoint_is_the_ground_floor_of_sac_and_ppo():
    """The checkpoint format imports no learner; SAC and PPO's actor import it and never each other, at any depth
    (it was sac -> behaviour.ppo -> behaviour.policy -> sac, through function-level imports)."""
    checkpoint = "rwmu_rl.policy_io"
    assert not any(m.startswith(("rwmu_rl.behaviour", "rwmu_rl.algorithms")) for m in _reach(checkpoint))
    for learner in ("rwmu_rl.algorithms.sac", "rwmu_rl.behaviour.policy"):
        assert checkpoint in _graph()[learner]
    assert "rwmu_rl.behaviour.policy" not in _reach("rwmu_rl.algorithms.sac")
    assert "rwmu_rl.algorithms.sac" not in _reach("rwmu_rl.behaviour.policy")


def test_robots_import_no_task_or_env():
    """A robot owns its poses; tasks and environments import robots, never the reverse."""
    offenders = {m: sorted(d for d in deps if d.startswith(("rwmu_rl.tasks", "rwmu_rl.envs")))
                 for m, deps in _graph().items() if m.startswith("rwmu_rl.robots")}
    assert not any(offenders.values()), offenders


def test_rwmu_rl_has_no_import_cycle():
    """No module reaches itself through imports (package ``__init__`` re-exports of their own submodules aside)."""
    cycles = sorted(m for m in _graph() if m in _reach(m))
    assert not cycles, f"modules on an import cycle: {cycles}"
