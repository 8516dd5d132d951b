"""A map's tuned [ilc] settings (``tuning.json``, written by ``vtr ilc tune --map``), which
``vtr repeat`` applies over the scenario's or ``--params``' (validated like them)."""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

from vtr_cli import validation as sc
from vtr_cli.errors import ScenarioError
from vtr_cli.params import IlcParams
from vtr_cli.sim.scenario import validated_ilc
from vtr_cli.store.atomic import atomic_write_text
from vtr_cli.store.table import dump_json, read_json

log = logging.getLogger(__name__)

TUNING_FILE = "tuning.json"
TUNING_FORMAT = "vtr-tuning"
TUNING_VERSION = 1
TUNING_FIELDS = {"ilc": sc.mapping}  # its [ilc] keys are checked as a scenario's (validated_ilc)


def write_tuning(map_dir: Path, settings: dict) -> Path:
    """Store [ilc] settings in a map, for ``vtr repeat`` to use on it."""
    path = Path(map_dir) / TUNING_FILE
    fields = [f.name for f in dataclasses.fields(IlcParams)]
    for key in settings:
        if key not in fields:
            raise ScenarioError(f"{path}: unknown [ilc] setting {key!r} (did you mean "
                                f"{sc.nearest(key, fields)!r}?); nothing was written")
    atomic_write_text(path, dump_json({"format": TUNING_FORMAT, "version": TUNING_VERSION,
                                       "ilc": settings}))
    return path


def read_tuning(map_dir: Path) -> dict | None:
    """The [ilc] settings stored in a map by ``vtr ilc tune``, or None."""
    path = Path(map_dir) / TUNING_FILE
    if not os.path.lexists(path):  # a dangling link is refused by read_json, not ignored
        return None
    fix = "run `vtr ilc tune --map` again or delete it"
    doc = read_json(path, TUNING_FORMAT, TUNING_VERSION, ScenarioError, fix)
    sc.check_document(doc, {}, TUNING_FIELDS, str(path), ScenarioError, fix)
    return doc.get("ilc", {})


def apply_tuning(ilc: IlcParams, map_dir: Path) -> IlcParams:
    """The map's tuned settings over the scenario's (said on stderr, with what they change)."""
    return tuned_ilc(ilc, map_dir)[0]


def tuned_ilc(ilc: IlcParams, map_dir: Path) -> tuple[IlcParams, str | None]:
    """``apply_tuning``, and the tuning.json that set the settings (None: there is none),
    from one read of the file."""
    tuned = read_tuning(map_dir)
    if not tuned:
        return ilc, None
    path = str(Path(map_dir) / TUNING_FILE)
    applied = validated_ilc(ilc, tuned, path)
    changed = [f"{k} {getattr(ilc, k)} -> {getattr(applied, k)}" for k in tuned
               if getattr(ilc, k) != getattr(applied, k)]
    log.info("applying %s (vtr ilc tune): %s", path,
             ", ".join(changed) or "the same settings as given")
    return applied, path


