"""The layers of vtr_cli, read from the sources' import statements (module- and function-level,
followed through vtr_cli): the domain types at the bottom, storage and the readers on them, vision
and control on those, the loop and the simulator above, the commands on top, and no module that
imports itself through others. A rule broken names the modules that break it."""

from __future__ import annotations

import pytest

from tests.helpers.imports import all_modules, cycles, reached

BOTTOM = ("vtr_cli.errors", "vtr_cli.params", "vtr_cli.geometry", "vtr_cli.model")


def _in(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _modules(package: str) -> list[str]:
    return [m for m in all_modules() if _in(m, package)]


def _breaking(package: str, *forbidden: str) -> dict[str, set[str]]:
    """The modules of ``package`` that reach one of ``forbidden``, with what they reach."""
    out = {}
    for m in _modules(package):
        if bad := {r for r in reached(m) if _in(r, *forbidden)}:
            out[m] = bad
    return out


def test_no_module_imports_itself_through_others():
    assert cycles() == []


def test_the_domain_model_imports_only_the_bottom_layer():
    assert _modules("vtr_cli.model")
    for m in _modules("vtr_cli.model"):
        assert {r for r in reached(m) if r != "vtr_cli"} <= {
            r for r in reached(m) if _in(r, *BOTTOM)}, m


@pytest.mark.parametrize(("package", "forbidden"), [
    ("vtr_cli.store", ("vtr_cli.vision", "vtr_cli.logs", "vtr_cli.control", "vtr_cli.sim",
                       "vtr_cli.loop", "vtr_cli.commands")),
    ("vtr_cli.logs", ("vtr_cli.vision", "vtr_cli.control", "vtr_cli.sim", "vtr_cli.loop",
                      "vtr_cli.commands")),
    ("vtr_cli.vision", ("vtr_cli.logs", "vtr_cli.control", "vtr_cli.sim", "vtr_cli.loop",
                        "vtr_cli.commands")),
    ("vtr_cli.control", ("vtr_cli.store", "vtr_cli.vision", "vtr_cli.logs", "vtr_cli.sim",
                         "vtr_cli.loop", "vtr_cli.commands")),
    ("vtr_cli.sim", ("vtr_cli.commands", "vtr_cli.cli")),
    ("vtr_cli.datasets", ("vtr_cli.commands", "vtr_cli.cli")),
    ("vtr_cli.loop.logsource", ("vtr_cli.sim",)),
])
def test_a_layer_imports_nothing_above_it(package, forbidden):
    assert _breaking(package, *forbidden) == {}


def test_nothing_below_the_commands_imports_one():
    """The core is usable without the commands: a command module imports the core (and a command
    may run another: ``ilc tune`` runs teach and repeat), never the other way round."""
    top = ("vtr_cli.commands", "vtr_cli.cli", "vtr_cli.__main__")
    assert _modules("vtr_cli.commands")
    for m in all_modules():
        if not _in(m, *top):
            assert not {r for r in reached(m) if _in(r, "vtr_cli.commands")}, m


def test_the_log_repeat_imports_nothing_from_the_simulator():
    """A recorded log is a frame source and plant of its own, not the simulator's with the
    robot taken out."""
    assert not {m for m in reached("vtr_cli.loop.logsource") if _in(m, "vtr_cli.sim")}


def test_only_the_click_layer_and_the_entry_point_import_the_click_layer():
    for m in all_modules():
        if m not in ("vtr_cli.cli", "vtr_cli.__main__"):
            assert "vtr_cli.cli" not in reached(m), m


def test_the_import_reader_sees_what_is_imported():
    """The rules above hold because they are read, not because nothing is seen: the simulator's
    drive imports its robot, a command its core."""
    assert "vtr_cli.sim.robot" in reached("vtr_cli.sim.drive")
    assert "vtr_cli.store.mapstore" in reached("vtr_cli.commands.teach")
