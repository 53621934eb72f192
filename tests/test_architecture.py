"""The parts of the package and their one-way arrows (docs/design.md, "Architecture"),
read from the source: which part imports which, no import cycle, and the package's own
imports at module top except where an optional dependency or a command line's
subcommand is loaded lazily."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# module (dotted, as installed) -> source file
MODULES: dict[str, Path] = {}
for _path in sorted((ROOT / "ncbf_gym").rglob("*.py")):
    if "__pycache__" not in _path.parts:
        _name = ".".join(_path.relative_to(ROOT).with_suffix("").parts)
        MODULES[_name.removesuffix(".__init__")] = _path
for _path in sorted((ROOT / "agents").glob("*.py")):
    MODULES[f"ncbf_gym.agents.{_path.stem}".removesuffix(".__init__")] = _path

PARTS = {
    "foundation": (
        "ncbf_gym.params",
        "ncbf_gym.errors",
        "ncbf_gym.actions",
        "ncbf_gym._validate",
        "ncbf_gym._compiled",
        "ncbf_gym._stepinfo",
    ),
    "lead": ("ncbf_gym.lead",),
    "kernel": ("ncbf_gym.core", "ncbf_gym.dynamics", "ncbf_gym.barriers"),
    "record": ("ncbf_gym.filter.record",),
    "filter": ("ncbf_gym.filter",),
    "task": ("ncbf_gym.envs.task",),
    "envs": ("ncbf_gym.envs",),
    "wrappers": ("ncbf_gym.wrappers",),
    "registration": ("ncbf_gym.registration",),
    "sb3": ("ncbf_gym.sb3",),
    "agents": ("ncbf_gym.agents",),
    "experiments": ("ncbf_gym.experiments",),
    "cli": ("ncbf_gym.cli",),
    "package": ("ncbf_gym",),
}
"""Each part by the prefixes of its modules; the longest prefix decides."""

MAY_IMPORT = {
    "foundation": {"foundation"},
    "lead": {"foundation"},
    "kernel": {"foundation", "kernel"},
    "record": {"foundation"},
    "filter": {"foundation", "kernel", "filter"},
    "task": {"foundation", "lead", "kernel"},
    "envs": {"foundation", "lead", "kernel", "task", "envs"},
    "wrappers": {"foundation", "filter", "record"},
    "registration": {"foundation", "envs", "wrappers"},
    "sb3": {"foundation"},
    "agents": {"foundation", "kernel", "filter", "agents"},
}
"""What each part may import (the experiments, the CLI and the package's ``__init__``
sit above every other part)."""

NO_THIRD_PARTY = {
    "kernel": ("gymnasium", "qpsolvers", "proxsuite", "highway_env", "torch"),
    "filter": ("gymnasium", "highway_env", "torch"),
    "record": ("gymnasium",),
    "task": ("qpsolvers", "proxsuite"),
    "envs": ("qpsolvers", "proxsuite", "daqp", "quadprog"),
}
"""Third-party packages a part must not import."""

LAZY_OK = {"ncbf_gym.cli", "ncbf_gym.registration"}
"""Modules that may import the package's modules inside functions: the command line
(one experiment per subcommand) and the registration (highway-env is optional)."""
HEAVY = {
    "ncbf_gym.agents.ppo",
    "ncbf_gym.agents.ppo_lag",
    "ncbf_gym.sb3",
    "ncbf_gym.experiments.plots",
}
"""Modules that import optional or heavy third-party packages at their top (torch and
stable-baselines3; matplotlib): any module may import them inside a function (so that a
command that does not need the ``rl`` extra runs without it)."""


def part_of(module: str) -> str:
    best = ("", "")
    for part, prefixes in PARTS.items():
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > len(best[1]):
                best = (part, prefix)
    assert best[0], module
    return best[0]


def imports(path: Path) -> list[tuple[str, bool]]:
    """``(imported module, at module top)`` of every import in the file; a ``from A import
    b`` where ``A.b`` is a module of the package counts as importing ``A.b``."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    typing_only = {  # imports under ``if TYPE_CHECKING:`` are not run
        id(sub)
        for node in tree.body
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
        for sub in ast.walk(node)
    }
    out = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        at_top = id(node) in top
        if isinstance(node, ast.Import):
            out += [(alias.name, at_top) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names]
            found = [s for s in subs if s in MODULES]
            out += [(s, at_top) for s in found] or [(node.module, at_top)]
    return out


def test_the_map_of_parts_covers_every_module():
    assert "ncbf_gym.core.qp" in MODULES and "ncbf_gym.agents.idm" in MODULES
    assert {part_of(m) for m in MODULES} == set(PARTS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_each_part_imports_only_the_parts_below_it(module):
    part = part_of(module)
    for name, _ in imports(MODULES[module]):
        top = name.split(".")[0]
        if part in NO_THIRD_PARTY:
            assert top not in NO_THIRD_PARTY[part], (module, name)
        if top != "ncbf_gym" or part not in MAY_IMPORT or name == "ncbf_gym":
            continue
        target = part_of(name)
        assert target in MAY_IMPORT[part], f"{module} ({part}) imports {name} ({target})"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_the_package_imports_itself_at_module_top(module):
    if module in LAZY_OK:
        return
    late = [
        n
        for n, at_top in imports(MODULES[module])
        if n.startswith("ncbf_gym") and not at_top and n not in HEAVY
    ]
    assert not late, f"{module} imports {late} inside functions"


def test_no_import_cycle_at_module_top():
    graph = {
        m: {n for n, at_top in imports(p) if at_top and n in MODULES and n != m}
        for m, p in MODULES.items()
    }
    # A package's __init__ re-exports its submodules: the edge submodule -> package is
    # the import machinery's, not a cycle of ideas.
    for m in graph:
        graph[m] = {n for n in graph[m] if not m.startswith(n + ".")}
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                raise AssertionError(" -> ".join([*path, node, nxt]))
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for m in graph:
        if m not in state:
            visit(m, [])
