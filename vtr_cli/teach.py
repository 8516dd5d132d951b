"""``vtr teach``: build a map from a teach pass (here: the simulator's operator drive)."""

from __future__ import annotations

import contextlib
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from vtr_cli.sim.drive import drive_teach
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import is_map_dir, new_map_info, write_map


@dataclass(frozen=True)
class TeachConfig:
    """What to teach from and where the map goes."""

    map_dir: Path
    scenario_path: Path
    force: bool = False


@dataclass(frozen=True)
class TeachResult:
    """The map that was written."""

    map_dir: str
    map_id: str
    vertices: int
    distance_m: float
    duration_s: float
    wall_time_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def teach(cfg: TeachConfig) -> TeachResult:
    """Drive the scenario's route once and store the taught path as a new map."""
    t0 = time.perf_counter()
    scenario = load_scenario(cfg.scenario_path)
    taught = drive_teach(scenario)
    source = {
        "kind": "sim",
        "scenario": scenario.name,
        "scenario_file": str(cfg.scenario_path),
        "scenario_sha256": scenario.sha256,
        "teach_speed_mps": scenario.teach_speed_mps,
    }
    info = new_map_info(source, taught.vertices, scenario.teach.vertex_spacing_m,
                        scenario.teach.vertex_rotation_deg)
    # a map being replaced may be in use by a repeat: refuse while it is locked
    replacing = cfg.force and is_map_dir(cfg.map_dir)
    with map_lock(cfg.map_dir) if replacing else contextlib.nullcontext():
        write_map(cfg.map_dir, info, taught.vertices, force=cfg.force)
    return TeachResult(str(cfg.map_dir), info.map_id, len(taught.vertices), info.length_m,
                       taught.duration_s, time.perf_counter() - t0)
