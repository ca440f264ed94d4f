"""The package's imports run one way, in the order the data flows (ARCHITECTURE.md):
shared pieces, data, envs, collect, novelty, skills, rl, then experiments / analysis / cli.

Every ``import`` statement of every module counts, the ones inside functions included: a
module may import only from its own stage or an earlier one, and no chain of imports between
files comes back to where it started. Imports under ``if TYPE_CHECKING:`` (annotations only,
never executed) obey the direction too, but do not make a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "nbdi"

STAGES = ("shared", "data", "envs", "collect", "novelty", "skills", "rl", "top")
# the first package below nbdi -> its stage; a module directly in nbdi/ is shared unless listed
SUBPACKAGE_STAGE = {"data": "data", "envs": "envs", "collect": "collect", "novelty": "novelty",
                    "baselines": "novelty", "skills": "skills", "rl": "rl", "experiments": "top",
                    "analysis": "top"}
TOP_MODULES = {"nbdi.cli", "nbdi.cli_args", "nbdi.demo", "nbdi.__main__"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def stage(module: str) -> str:
    """The stage of a module: a stage's ``cli`` module (its commands) belongs to the command line."""
    parts = module.split(".")
    if module in TOP_MODULES or parts[-1] == "cli":
        return "top"
    if len(parts) >= 3 or (len(parts) == 2 and parts[1] in SUBPACKAGE_STAGE):
        return SUBPACKAGE_STAGE[parts[1]]
    return "shared"


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """The ids of the nodes inside ``if TYPE_CHECKING:`` blocks."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", "")) == "TYPE_CHECKING":
            inside.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return inside


def imports_of(module: str, path: Path, known: set[str], type_checking: bool = True) -> set[str]:
    """The nbdi modules that ``module`` imports (``from pkg import name`` counts as importing the
    submodule ``pkg.name`` where that is a module, else ``pkg`` itself); ``type_checking``: also
    those imported for annotations only."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text(), str(path))
    skip = set() if type_checking else _type_checking_nodes(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "COMMAND_MODULES" for t in node.targets):
            found.update(ast.literal_eval(node.value))  # the command groups nbdi.cli imports by name
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.split(".")[0] == "nbdi")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "nbdi":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in known else target)
    found.discard(module)
    return {m for m in found if m in known}


def import_graph(type_checking: bool = True) -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports_of(m, p, known, type_checking) for m, p in mods.items()}


def test_the_walk_sees_relative_and_local_imports():
    graph = import_graph()
    assert "nbdi.data.errors" in graph["nbdi.data.validation"]  # from .errors import ...
    assert "nbdi.rl.sac" in graph["nbdi.rl.train"]
    assert "nbdi.rl.cli" in graph["nbdi.cli"]  # COMMAND_MODULES
    assert stage("nbdi.novelty.cli") == "top" and stage("nbdi.rl.sac") == "rl" and stage("nbdi.io") == "shared"
    assert stage("nbdi.baselines.bpe") == "novelty" and stage("nbdi.data") == "data"


def test_no_import_from_a_later_stage():
    order = {name: i for i, name in enumerate(STAGES)}
    upward = [f"{m} ({stage(m)}) imports {t} ({stage(t)})"
              for m, targets in import_graph().items() for t in sorted(targets)
              if order[stage(t)] > order[stage(m)]]
    assert not upward, "imports against the data flow:\n" + "\n".join(upward)


def test_no_import_cycle():
    graph = import_graph(type_checking=False)
    cycles, state = [], {}

    def visit(m: str, trail: list[str]) -> None:
        state[m] = "open"
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                cycles.append(" -> ".join(trail[trail.index(t):] + [t]))
            elif t not in state:
                visit(t, trail + [t])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize("module", ["nbdi.rl.sac", "nbdi.skills.model", "nbdi.novelty.labels"])
def test_a_stage_module_imports_alone(module):
    """A library module imports in a fresh interpreter without the command line or later stages."""
    import subprocess
    import sys

    code = (f"import sys, {module}; bad = sorted(m for m in sys.modules if m.startswith(('nbdi.experiments', "
            "'nbdi.analysis', 'nbdi.cli'))); assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
