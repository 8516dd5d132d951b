"""What vtr_cli's modules import of each other, read from their import statements (module- and
function-level, ``if TYPE_CHECKING`` blocks included: they name a dependency all the same)."""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

from tests.helpers.paths import REPO

PACKAGE = REPO / "vtr_cli"


def module_file(module: str) -> Path | None:
    """The file of a dotted module name (a package's ``__init__.py``), or None: not a module."""
    path = REPO.joinpath(*module.split("."))
    for f in (path.with_suffix(".py"), path / "__init__.py"):
        if f.exists():
            return f
    return None


def all_modules() -> list[str]:
    """Every module of vtr_cli, dotted."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = f.relative_to(REPO).with_suffix("").parts
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


@cache
def direct_imports(module: str) -> tuple[str, ...]:
    """The vtr_cli modules one module's import statements name (``from a.b import c`` names
    ``a.b``, and ``a.b.c`` when c is a module)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(module_file(module).read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("vtr_cli")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("vtr_cli"):
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names
                    if module_file(f"{node.module}.{a.name}") is not None}
    return tuple(sorted(m for m in out if module_file(m) is not None))


def reached(module: str) -> set[str]:
    """Every vtr_cli module ``module`` imports, directly or through others (and the packages on
    their way, whose ``__init__`` runs first); ``module`` itself included."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            m = ".".join(parts[:k])
            if m in seen or module_file(m) is None:
                continue
            seen.add(m)
            todo += direct_imports(m)
    return seen


def cycles() -> list[list[str]]:
    """The groups of modules that import each other in a loop (strongly connected components of
    more than one module, or a module importing itself), by Tarjan's algorithm."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in direct_imports(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in direct_imports(v):
                out.append(sorted(group))

    for m in all_modules():
        if m not in index:
            visit(m)
    return out
