"""The log repeat's loop imports nothing from the simulator (issue 26): a recorded log is a
frame source and plant of its own, not the simulator's with the robot taken out. Read from
the sources' import statements (module- and function-level), followed through vtr_cli."""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "vtr_cli"


def _file(module: str) -> Path | None:
    path = PACKAGE.parent.joinpath(*module.split("."))
    for f in (path.with_suffix(".py"), path / "__init__.py"):
        if f.exists():
            return f
    return None


@cache
def _direct(module: str) -> tuple[str, ...]:
    """The vtr_cli names one module's import statements name (and what they import)."""
    out: list[str] = []
    for node in ast.walk(ast.parse(_file(module).read_text())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.startswith("vtr_cli")]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("vtr_cli"):
            out += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return tuple(out)


def vtr_imports(module: str) -> set[str]:
    """Every vtr_cli module ``module`` imports, directly or through others (and the
    packages on their way, whose ``__init__`` runs first)."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            m = ".".join(parts[:k])
            if m in seen or _file(m) is None:
                continue
            seen.add(m)
            todo += _direct(m)
    return seen


def test_the_log_loop_imports_nothing_from_the_simulator():
    for module in ("vtr_cli.logrepeat", "vtr_cli.loop.logsource"):
        assert not {m for m in vtr_imports(module) if m.startswith("vtr_cli.sim")}, module


def test_the_import_reader_sees_the_simulator_where_it_is_imported():
    assert "vtr_cli.sim.robot" in vtr_imports("vtr_cli.sim.drive")
