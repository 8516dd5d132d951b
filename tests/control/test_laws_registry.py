"""One law registry (issue 26): the law names and each law's parameters live in
control.laws.REGISTRY, and every command takes them from there."""

import dataclasses
import re

import pytest

from tests.helpers.paths import REPO
from vtr_cli.control.laws import LAWS, REGISTRY, law_named
from vtr_cli.params import IlcParams


def test_law_names_are_written_only_in_the_registry():
    """Adding a law touches one module: no other module of vtr spells a law's name (they
    were compared as strings in eight files)."""
    names = [n for n in LAWS if n != "p"]  # "p" is also a CameraInfo field's name
    pattern = re.compile("|".join(rf"[\"']{re.escape(n)}[\"']" for n in names))
    spelled = sorted(str(f.relative_to(REPO)) for f in (REPO / "vtr_cli").rglob("*.py")
                     if pattern.search(f.read_text()) and f.name != "laws.py")
    assert not spelled, f"law names spelled outside control/laws.py: {spelled}"


def test_each_laws_parameters_are_ilc_settings_and_its_grid_holds_the_defaults():
    fields = {f.name for f in dataclasses.fields(IlcParams)}
    defaults = IlcParams()
    for law in REGISTRY.values():
        assert set(law.gains) <= fields and set(law.grid) <= fields, law.name
        for key, values in law.grid.items():  # a sweep that cannot return the default
            assert getattr(defaults, key) in values, (law.name, key)  # cannot say it wins


def test_the_commands_take_the_registry():
    from vtr_cli.cli import main
    from vtr_cli.commands.ilc_tune import GRIDS
    from vtr_cli.commands.report import LAW_GAINS

    assert LAW_GAINS == {n: law.gains for n, law in REGISTRY.items()}
    assert GRIDS == {n: law.grid for n, law in REGISTRY.items()}
    for path in (("repeat",), ("ilc", "tune")):
        cmd = main
        for name in path:
            cmd = cmd.commands[name]
        (opt,) = [p for p in cmd.params if p.name == "law"]
        assert tuple(opt.type.choices) == LAWS


def test_an_unknown_law_names_the_known_ones():
    with pytest.raises(ValueError, match="use p, q-filtered, norm-optimal"):
        law_named("pd")
