"""``vtr repeat``: one repeat trial closed loop, then the ILC memory update of eq. (2)."""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtr_cli.control.ilc import learn, vertex_errors
from vtr_cli.metrics import error_figures
from vtr_cli.sim.drive import drive_repeat
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.store.atomic import remove_stale_temps
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import (
    Memory,
    discard_trials,
    list_trials,
    read_memory,
    trials_to_discard,
    write_trial,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RepeatConfig:
    """One repeat trial: ``speed_mps`` None takes the scenario's speed for this trial;
    ``curvature_ff`` None takes the scenario's setting (on by default)."""

    map_dir: Path
    scenario_path: Path
    trial: int
    speed_mps: float | None = None
    ilc: bool = True
    curvature_ff: bool | None = None
    force: bool = False
    localization: str | None = None  # "truth" or "vision"; None: vision when the map has keyframes


@dataclass(frozen=True)
class RepeatResult:
    """The stored trial's summary (the figures of ``summary.json``)."""

    trial: int
    trial_dir: str
    speed_mps: float
    ilc: bool
    law: str
    interventions: int
    completed: bool
    degraded: bool
    localized_fraction: float
    max_lateral_error_m: float
    rms_lateral_error_m: float
    max_heading_error_deg: float
    rms_heading_error_deg: float
    max_lateral_error_after_ic_m: float
    max_heading_error_after_ic_deg: float
    true_max_lateral_error_m: float
    true_max_heading_error_deg: float
    localization_error_p50_m: float
    localization_error_p99_m: float
    localization_heading_error_p50_deg: float
    localization_heading_error_p99_deg: float
    start_lateral_offset_m: float
    steps: int
    duration_s: float
    wall_time_s: float
    discarded_trials: list[int] = field(default_factory=list)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def repeat(cfg: RepeatConfig) -> RepeatResult:
    """Run trial ``cfg.trial`` on the map, store it with its learned memory, return its figures."""
    t0 = time.perf_counter()
    scenario = load_scenario(cfg.scenario_path)
    with map_lock(cfg.map_dir):
        vmap = load_map(cfg.map_dir)
        remove_stale_temps(vmap.trials_dir)
        discard = trials_to_discard(list_trials(vmap), cfg.trial, cfg.force, Path(cfg.map_dir))
        previous = read_memory(vmap, cfg.trial - 1)
        if vmap.info.source.get("scenario_sha256") not in (None, scenario.sha256):
            log.warning("%s differs from the scenario the map was taught with (%s)",
                        cfg.scenario_path, vmap.info.source.get("scenario_file"))
        speed = cfg.speed_mps if cfg.speed_mps is not None else scenario.speed_for_trial(cfg.trial)
        controller = scenario.controller
        if cfg.curvature_ff is not None:
            controller = dataclasses.replace(controller, curvature_ff=cfg.curvature_ff)
        n = len(vmap.vertices)
        applied_ff = previous.omega_ff_radps if cfg.ilc else np.zeros(n)
        mode = cfg.localization or ("vision" if vmap.info.keyframes else "truth")
        extra = {}
        if mode == "vision":
            from vtr_cli.sim.vision import VisionLocalizer, true_vertices

            extra = {"localizer": VisionLocalizer(scenario, vmap, cfg.trial),
                     "true_vertices": true_vertices(scenario, vmap)}
        run = drive_repeat(scenario, vmap.vertices, cfg.trial, speed, applied_ff, controller,
                           scenario.ilc, **extra)
        steps = run.steps
        e_l = vertex_errors(steps["vertex"], steps["ilc_lateral_error_m"], n)
        e_h = vertex_errors(steps["vertex"], steps["ilc_heading_error_rad"], n)
        learned = (learn(previous.omega_ff_radps, e_l, e_h, scenario.ilc) if cfg.ilc
                   else previous.omega_ff_radps)
        memory = Memory(vmap.info.map_id, cfg.trial, learned, e_l, e_h, "p",
                        dataclasses.asdict(scenario.ilc))
        figures = error_figures(steps, scenario.ilc.k_ic)
        summary = {
            "speed_mps": speed,
            "ilc": cfg.ilc,
            "law": "p",
            "interventions": run.interventions,
            "completed": run.completed,
            "degraded": run.interventions > 0 or not run.completed,
            "localized_fraction": float(np.mean(~steps["status"].isin(["lost", "dead-reckoned"])))
            if len(steps) else 0.0,
            **figures,
            "start_lateral_offset_m": run.start_lateral_offset_m,
            "steps": len(steps),
            "duration_s": float(steps["time_s"].iloc[-1]) if len(steps) else 0.0,
            "localization": mode,
            "scenario": scenario.name,
            "scenario_sha256": scenario.sha256,
            "seed": scenario.seed,
            "controller": dataclasses.asdict(controller),
            "ilc_params": dataclasses.asdict(scenario.ilc),
        }
        if discard:
            log.warning("discarding trials %d-%d (--force)", discard[0], discard[-1])
            discard_trials(vmap, discard)
        folder = write_trial(vmap, cfg.trial, summary, steps, memory)
    fields = {f.name for f in dataclasses.fields(RepeatResult)}
    return RepeatResult(
        trial=cfg.trial, trial_dir=str(folder), wall_time_s=time.perf_counter() - t0,
        discarded_trials=discard, **{k: v for k, v in summary.items() if k in fields},
    )
