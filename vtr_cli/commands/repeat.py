"""``vtr repeat``: one repeat trial (closed loop in the simulator, or over a recorded stereo log),
then the ILC memory update of eq. (2); both are stored alike."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from vtr_cli.control.learning import update
from vtr_cli.control.lifted import PlantModel
from vtr_cli.degraded import mark_untracked, repeat_causes, untracked_figures
from vtr_cli.errors import LogError, ScenarioError, VtrError
from vtr_cli.logs.identity import log_identity
from vtr_cli.logs.stereo import StereoOptions
from vtr_cli.logs.writer import LogWriter
from vtr_cli.logtruth import add_log_truth
from vtr_cli.loop.core import completed as completed_route
from vtr_cli.metrics import error_figures
from vtr_cli.model.memory import Memory
from vtr_cli.params import PLANT_LIMITS, ControllerParams, IlcParams, SpeedAuto
from vtr_cli.sim.drive import drive_repeat
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.recorder import Recorder, sim_metadata
from vtr_cli.sim.scenario import (
    DEFAULT_PLANT_MAX_YAW_RATE_DPS,
    Scenario,
    check_pass_budget,
    load_scenario,
    load_tuning,
    plant_of,
    robot_from_table,
)
from vtr_cli.store.experiences import (
    DEFAULT_PER_VERTEX,
    MAX_PER_VERTEX,
    recover_experiences,
    staged_experiences,
)
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import VtrMap, load_map, read_map_info
from vtr_cli.store.regular import read_regular
from vtr_cli.store.trials import (
    discard_trials,
    drop_trials,
    list_trials,
    read_memory,
    read_summary,
    recover_trials,
    restore_trials,
    trials_to_discard,
    write_trial,
)
from vtr_cli.tuning import tuned_ilc

if TYPE_CHECKING:
    from vtr_cli.vision.reloc import ExperienceCollector

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RepeatConfig:
    """One repeat trial, in the simulator (``scenario_path``) or on a recorded stereo ``log``.

    Simulator: ``speed_mps`` None takes the scenario's speed for this trial; ``curvature_ff``
    None the scenario's setting; ``localization`` None means vision when the map has keyframes;
    ``record`` writes the trial's sensor log. Log: ``params_path`` gives [controller] and [ilc]
    (a scenario file will do; default: the built-in gains).
    """

    map_dir: Path
    trial: int
    scenario_path: Path | None = None
    log: Path | None = None
    stereo: StereoOptions = field(default_factory=StereoOptions)
    params_path: Path | None = None
    speed_mps: float | None = None
    speed_auto: SpeedAuto | None = None  # --speed auto (the simulator)
    ilc: bool = True
    curvature_ff: bool | None = None
    force: bool = False
    localization: str | None = None  # "truth" or "vision"
    record: Path | None = None
    record_compressed: str | None = "jpeg"  # images of the recorded log: None (raw), png, jpeg
    safe: bool = False  # refuse (keep the old memory) an update the convergence check rejects
    wait_s: float = 0.0  # wait this long for a map another vtr process is using
    law: str | None = None  # the learning law; None: the scenario's / --params' [ilc] law
    odometry_topic: str | None = "/odom"  # log: measured speed, and dead reckoning past VO
    odometry_required: bool = False  # the topic was asked for: a log without it is an error
    # vision: keep at most this many experiences a vertex (0: the teach keyframes only)
    experiences: int = DEFAULT_PER_VERTEX
    progress: Callable[[int, int], None] | None = None
    time_of_day_h: float | None = None  # simulator: the trial's solar hour (None: [light])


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
    start_lateral_offset_m: float
    steps: int
    duration_s: float
    wall_time_s: float
    localization: str
    # simulator truth beside the estimate (NaN on a recorded log, or with truth localization)
    true_max_lateral_error_m: float = math.nan
    true_max_heading_error_deg: float = math.nan
    time_of_day_h: float = math.nan  # simulator: the trial's solar hour (its light)
    localization_error_p50_m: float = math.nan
    localization_error_p99_m: float = math.nan
    localization_heading_error_p50_deg: float = math.nan
    localization_heading_error_p99_deg: float = math.nan
    rms_lateral_error_after_ic_m: float = math.nan
    # the update's convergence check, and what was kept from learning
    convergence_spectral_radius: float = math.nan
    convergence_max_singular_value: float = math.nan
    update_refused: bool = False
    vertices_frozen: int = 0
    vertices_kept_after_interventions: int = 0
    # on a recorded log
    frames_lost: int = 0
    skipped_messages: int = 0
    frames_per_s: float = math.nan  # on a recorded log only
    discarded_trials: list[int] = field(default_factory=list)
    degraded_causes: list[str] = field(default_factory=list)  # why it exits 3, and where
    ilc_params: dict = field(default_factory=dict)  # the [ilc] settings applied
    tuning_file: str | None = None  # the map's tuning.json, when it set them
    # maps taught from a log: steps at vertices VO did not track at teach, the max elsewhere
    steps_at_untracked_vertices: int = 0
    max_lateral_error_tracked_m: float = math.nan
    # vision: experiences this trial added to the map and dropped, then all it holds (B)
    experiences_added: int = 0
    experiences_dropped: int = 0
    experiences_total: int = 0
    experiences_bytes: int = 0
    # the trial whose memory the feedforward came from, and its digests (summary.json's)
    learned_from: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class _Run:
    """What a trial produced, whichever way it was driven."""

    steps: pd.DataFrame
    summary: dict
    controller: ControllerParams
    ilc: IlcParams
    plant: PlantModel
    collector: ExperienceCollector | None = None  # vision with experiences: what it saw
    tuning_file: str | None = None  # the map's tuning.json, when it set the [ilc] settings


def repeat(cfg: RepeatConfig) -> RepeatResult:
    """Run trial ``cfg.trial`` on the map, store it with its learned memory, return its figures."""
    t0 = time.perf_counter()
    if (cfg.log is None) == (cfg.scenario_path is None):
        raise VtrError("repeat needs a LOG or --sim SCENARIO (one of them)")
    scenario = load_scenario(cfg.scenario_path) if cfg.scenario_path is not None else None
    if scenario is not None:  # the trial's hour lies in daylight, or it is refused now
        scenario.light.hour_for_trial(cfg.trial, cfg.time_of_day_h, scenario.source)
    elif cfg.time_of_day_h is not None:
        raise VtrError("--time-of-day sets the simulator's light: it needs --sim SCENARIO")
    info = read_map_info(cfg.map_dir)  # a missing or foreign folder is named before its lock
    if scenario is not None:
        _check_taught_scenario(info.source, scenario, Path(cfg.map_dir))
    with map_lock(cfg.map_dir, cfg.wait_s, wait_option="--wait"):
        vmap = load_map(cfg.map_dir)
        recover_trials(vmap)  # what a killed run left: restored or completed, and said so
        _recover_experiences(vmap)
        discard = trials_to_discard(list_trials(vmap), cfg.trial, cfg.force, Path(cfg.map_dir))
        # the views the discarded trials added go with them: not tried now, not written back
        forgotten = vmap.experiences.forget_trials_from(discard[0]) if discard else 0
        previous = read_memory(vmap, cfg.trial - 1)
        applied = Memory.empty(vmap.info.map_id, len(vmap.vertices)) if not cfg.ilc else previous
        if scenario is not None:
            run = _run_sim(cfg, scenario, vmap, applied)
        else:
            run = _run_log(cfg, vmap, applied)
        steps = mark_untracked(run.steps, vmap.vertices)
        earlier = [t for t in (cfg.trial - 2, cfg.trial - 1) if t >= 1]
        if cfg.ilc and not run.summary["completed"]:
            log.warning("trial %d did not %s: it learns nothing (its memory is trial %d's)",
                        cfg.trial, "localize once" if not _localized(steps).any()
                        else "reach the route's end", cfg.trial - 1)
        result = update(previous, cfg.trial, steps, vmap.vertices, run.controller, run.ilc,
                        run.plant, learn=cfg.ilc and run.summary["completed"], safe=cfg.safe,
                        history_m=[read_memory(vmap, t).lateral_error_m for t in earlier],
                        speeds_mps=[read_summary(vmap, t)["speed_mps"] for t in earlier]
                        + [run.summary["speed_mps"]])
        if cfg.ilc and result.check.diverges:
            _warn_divergent(result.check, run.plant, cfg.safe)
        summary = {
            "ilc": cfg.ilc,
            "law": run.ilc.law,
            **run.summary,
            # interventions are localized steps too (the operator moved a localized robot)
            "localized_fraction": float(np.mean(~steps["status"].isin(["lost", "dead-reckoned"])))
            if len(steps) else 0.0,
            **error_figures(steps, run.ilc.k_ic),
            **untracked_figures(steps),
            "steps": len(steps),
            "duration_s": float(steps["time_s"].iloc[-1]) if len(steps) else 0.0,
            **result.figures(),
            "plant_model": dataclasses.asdict(run.plant),
            "controller": dataclasses.asdict(run.controller),
            "ilc_params": dataclasses.asdict(run.ilc),
            **({"tuning_file": run.tuning_file} if run.tuning_file else {}),
        }
        summary["degraded"] = summary["degraded"] or result.refused
        if "max_lateral_error_at_untracked_vertex" in summary:
            log.warning("the largest lateral error, %.3f m, is at vertex %d, which visual "
                        "odometry did not track at teach (a gap, tracked = 0): at tracked "
                        "vertices it is %.3f m", summary["max_lateral_error_m"],
                        summary["max_lateral_error_at_untracked_vertex"],
                        summary["max_lateral_error_tracked_m"])
        summary["degraded_causes"] = (repeat_causes(summary, steps, vmap.vertices)
                                      if summary["degraded"] else [])
        with contextlib.ExitStack() as stack:  # the experiences swapped in after the trial
            if run.collector is not None or forgotten:
                summary.update(stack.enter_context(_add_experiences(vmap, cfg, run.collector)))
            if discard:
                log.warning("discarding trials %d-%d (--force)", discard[0], discard[-1])
            moved = discard_trials(vmap, discard)
            try:
                folder = write_trial(vmap, cfg.trial, summary, steps, result.memory)
            except BaseException:
                restore_trials(moved)  # a failed write (disk full, ...) loses nothing
                raise
            drop_trials(moved)
    return result_of(read_summary(vmap, cfg.trial), folder, time.perf_counter() - t0, discard)


# what a RepeatResult holds besides its summary's fields: of the run, not of the stored trial
RUN_FIELDS = ("trial_dir", "wall_time_s", "discarded_trials")


def result_of(summary: dict, folder: Path, wall_time_s: float,
              discarded: list[int]) -> RepeatResult:
    """The result of a repeat: the summary as the trial store read it back (the one summary
    type written, read and returned), with what the run knows besides."""
    fields = {f.name for f in dataclasses.fields(RepeatResult)} - set(RUN_FIELDS)
    return RepeatResult(trial_dir=str(folder), wall_time_s=wall_time_s,
                        discarded_trials=discarded,
                        **{k: v for k, v in summary.items() if k in fields})


@contextlib.contextmanager
def _add_experiences(vmap: VtrMap, cfg: RepeatConfig, collector: ExperienceCollector | None
                     ) -> Iterator[dict]:
    """Stage what the trial saw as experiences (``collector``; None: nothing, the set only
    loses what discarded trials added), yield the summary's experience figures (the body
    writes the trial), then swap them in: a crash leaves the map's old experiences, or, once
    the trial is written, a staged set the next repeat puts in place."""
    new = collector.new_experiences() if collector is not None else []
    if new:
        vmap.upgrade()
    matched = dict(collector.matched) if collector is not None else {}
    with staged_experiences(vmap.experiences, cfg.trial, new, matched,
                            cfg.experiences or MAX_PER_VERTEX) as up:
        if up.added or up.dropped:
            log.info("experiences: %d added, %d dropped; the map holds %d (%.1f MiB)",
                     up.added, up.dropped, up.total, up.bytes / 2**20)
        yield {"experiences_added": up.added, "experiences_dropped": up.dropped,
               "experiences_total": up.total, "experiences_bytes": up.bytes,
               **({"experiences_set_id": up.set_id} if up.set_id else {})}


def _recover_experiences(vmap: VtrMap) -> None:
    """Put in place the experiences a killed repeat staged for the trial it wrote (see
    :func:`vtr_cli.store.experiences.recover_experiences`), or delete what it staged."""
    def newest() -> tuple[int | None, str | None]:
        trials = list_trials(vmap)
        if not trials:
            return None, None
        return trials[-1], read_summary(vmap, trials[-1]).get("experiences_set_id")

    for line in recover_experiences(vmap.path, newest):
        log.warning("%s", line)
        vmap.__dict__.pop("experiences", None)  # read again: the set in place changed


def _warn_divergent(check, plant: PlantModel, safe: bool) -> None:
    """Say that the update would not converge, what was done, and what to try."""
    unmodelled = plant.delay_s == 0.0 and plant.lag_s == 0.0
    log.warning("the update would not converge (spectral radius %.3f of the linearized "
                "trial-to-trial map)%s%s", check.spectral_radius,
                "; refused (--safe): the memory stays as it was" if safe else
                "; lower gamma_l / gamma_h or gamma_u, try --law q-filtered or "
                "norm-optimal, or run with --safe",
                " (the check assumed a robot without actuator delay or lag, against "
                "which the lookahead overreaches: give the robot's in --params [plant])"
                if unmodelled else "")


def _ff_schedule(ilc: IlcParams, memory: Memory) -> np.ndarray | None:
    """The learning speeds the controller schedules the feedforward from (None: it does not)."""
    return memory.speed_mps if ilc.speed_schedule else None


def _check_taught_scenario(source: dict, scenario: Scenario, map_dir: Path) -> None:
    """Refuse (ScenarioError) a simulator repeat with another scenario than the map's (its
    ``name`` is not map.json's ``source.scenario``): its trial would be stored in the history
    of another route. The map's scenario edited since the teach (another SHA-256, the same
    name: a trial setting such as ``[repeat]``, say) is run, with a warning. A map taught from
    a log names no scenario and is not checked."""
    taught = source.get("scenario")
    if taught is None or source.get("scenario_sha256") in (None, scenario.sha256):
        return
    file = source.get("scenario_file", "?")
    if taught == scenario.name:
        log.warning("%s differs from the scenario file the map was taught with (%s): edited "
                    "since the teach; its route must be the taught one", scenario.source, file)
        return
    raise ScenarioError(
        f"{scenario.source}: scenario {scenario.name!r} is not the one map {map_dir} was "
        f"taught with ({taught!r}, {file}); repeat with --sim {file}, or teach a new map with "
        f"--sim {scenario.source}")


def _run_sim(cfg: RepeatConfig, scenario: Scenario, vmap: VtrMap, applied: Memory) -> _Run:
    """The closed loop in the simulator (truth + noise, or vision), optionally recorded."""
    if cfg.speed_auto is not None:
        start = cfg.speed_auto.start_mps or vmap.info.source.get("teach_speed_mps") \
            or scenario.teach_speed_mps
        last = read_summary(vmap, cfg.trial - 1) if cfg.trial > 1 else None
        speed = cfg.speed_auto.next_speed(last, float(start))
    else:
        speed = cfg.speed_mps if cfg.speed_mps is not None else \
            scenario.speed_for_trial(cfg.trial)
    check_pass_budget(scenario, speed, "--speed" if cfg.speed_mps is not None or cfg.speed_auto
                      else "[repeat] speed_mps")  # --speed 1e-9 never finished
    controller = scenario.controller
    if cfg.curvature_ff is not None:
        controller = dataclasses.replace(controller, curvature_ff=cfg.curvature_ff)
    ilc, tuning_file = _ilc_for(cfg, scenario.ilc)
    r = scenario.robot  # the tool's model of the robot is the simulated one
    plant = PlantModel(r.control_rate_hz, r.delay_s, r.lag_s, r.yaw_gain, r.understeer)
    mode = cfg.localization or ("vision" if vmap.info.keyframes else "truth")
    camera = PassCamera(scenario, cfg.trial, cfg.time_of_day_h) \
        if mode == "vision" or cfg.record else None
    extra: dict = {}
    if mode == "vision":
        from vtr_cli.sim.vision import VisionLocalizer, true_vertices
        from vtr_cli.vision.features import placement_warning

        if note := placement_warning(vmap.info.keyframes, vmap.path / "map.json"):
            log.warning("%s", note)
        extra = {"localizer": VisionLocalizer(vmap, camera, cfg.experiences),
                 "true_vertices": true_vertices(scenario, vmap)}
    with contextlib.ExitStack() as stack:
        if cfg.record is not None:
            writer = stack.enter_context(LogWriter(cfg.record, force=cfg.force))
            writer.metadata("vtr_sim", sim_metadata(scenario, "repeat", cfg.trial,
                                                    camera.time_of_day_h))
            extra["observer"] = Recorder(scenario, writer, cfg.trial, cfg.record_compressed,
                                         scenario.camera.rate_hz, camera)
        progress = None
        if cfg.progress is not None and mode == "vision":  # about 30 steps/s: minutes long
            progress = extra["observer"] = _ProgressObserver(
                cfg.progress, r.control_rate_hz, float(vmap.vertices.distance_m[-1]) / speed,
                extra.get("observer"))
        run = drive_repeat(scenario, vmap.vertices, cfg.trial, speed, applied.omega_ff_radps,
                           controller, ilc, ff_speed_mps=_ff_schedule(ilc, applied),
                           understeer_s2pm2=plant.understeer, **extra)
        if progress is not None:
            progress.finish(len(run.steps))
    steps, collector = run.steps, None
    if mode == "vision":  # which keyframe localized each step (the drive loop keeps inliers)
        steps = steps.assign(experience_id=extra["localizer"].experience_at(steps["time_s"]))
        collector = extra["localizer"].collector
    summary = {
        "speed_mps": speed,
        "interventions": run.interventions,
        "completed": run.completed,
        "degraded": run.interventions > 0 or not run.completed,
        "start_lateral_offset_m": run.start_lateral_offset_m,
        "localization": mode,
        "time_of_day_h": scenario.light.hour_for_trial(cfg.trial, cfg.time_of_day_h),
        **({"speed_auto": dataclasses.asdict(cfg.speed_auto)} if cfg.speed_auto else {}),
        "scenario": scenario.name,
        "scenario_sha256": scenario.sha256,
        "seed": scenario.seed,
        **(log_identity("record", cfg.record) if cfg.record else {}),
    }
    return _Run(steps, summary, controller, ilc, plant, collector, tuning_file)


class _ProgressObserver:
    """A drive observer that reports control steps done, then passes the step on (to the
    --record recorder, if any).

    The total is an estimate while the trial runs (the route's length at the trial's speed:
    starting, slowing and waiting for a fix add steps), raised to one past the steps done when
    they pass it, so no step before the last reads as 100 %; :meth:`finish` reports the trial's
    real step count as done and total."""

    def __init__(self, progress: Callable[[int, int], None], rate_hz: float, nominal_s: float,
                 inner: Callable | None = None):
        self.progress, self.rate_hz, self.inner = progress, rate_hz, inner
        self.total = max(1, round(nominal_s * rate_hz))

    def __call__(self, t_s: float, *state) -> None:
        if self.inner is not None:
            self.inner(t_s, *state)
        done = round(t_s * self.rate_hz)
        self.total = max(self.total, done + 1)
        self.progress(done, self.total)

    def finish(self, steps: int) -> None:
        """The trial is over: ``steps`` control steps, the real total."""
        self.progress(steps, steps)


def _run_log(cfg: RepeatConfig, vmap: VtrMap, applied: Memory) -> _Run:
    """Relocalize every frame of a recorded repeat log and compute the commands."""
    from vtr_cli.loop.logsource import drive_log

    if cfg.params_path is not None:
        controller, ilc, plant = load_tuning(cfg.params_path)
        plant_source = str(cfg.params_path)
    else:
        controller, ilc = ControllerParams(), IlcParams()
        plant, plant_source = _recorded_plant(cfg.log)
    plant = dict(plant)
    max_yaw_dps = plant.pop("max_yaw_rate_dps", DEFAULT_PLANT_MAX_YAW_RATE_DPS)
    if cfg.curvature_ff is not None:
        controller = dataclasses.replace(controller, curvature_ff=cfg.curvature_ff)
    ilc, tuning_file = _ilc_for(cfg, ilc)
    if cfg.odometry_required and cfg.odometry_topic:
        _require_topic(cfg.log, cfg.odometry_topic)
    run = drive_log(vmap, cfg.log, cfg.stereo, applied.omega_ff_radps, controller, ilc,
                    odometry_topic=cfg.odometry_topic, progress=cfg.progress,
                    ff_speed_mps=_ff_schedule(ilc, applied),
                    understeer_s2pm2=plant.get("understeer", 0.0),
                    max_yaw_rate_radps=math.radians(max_yaw_dps), experiences=cfg.experiences,
                    control_rate_hz=plant.get("control_rate_hz"))
    if run.skipped_messages:
        log.warning("%s: skipped %d corrupt messages or image pairs (--strict stops at the "
                    "first)", cfg.log, run.skipped_messages)
    _same_log_notice(cfg, vmap)
    speed = run.steps["speed_mps"].to_numpy(dtype=float)
    speed = speed[np.isfinite(speed)]
    completed = completed_route(run.steps["status"], run.steps["distance_m"],
                                vmap.vertices.distance_m)
    summary = {
        "speed_mps": float(np.median(speed)) if speed.size else math.nan,
        "interventions": 0,
        "completed": completed,
        "degraded": run.lost > 0 or run.unpaired_frames > 0 or run.skipped_messages > 0
        or not completed,
        "start_lateral_offset_m": _first_finite(run.steps["lateral_error_m"]),
        "localization": "vision",
        **log_identity("log", cfg.log),
        "frames": run.frames,
        "frames_localized": run.localized,
        "frames_dead_reckoned": run.dead_reckoned,
        "frames_lost": run.lost,
        "unpaired_frames": run.unpaired_frames,
        "skipped_messages": run.skipped_messages,
        "speed_source": run.speed_source,
        "plant_source": plant_source,
        "frames_per_s": run.frames / run.loop_s if run.loop_s > 0 else 0.0,
    }
    # the robot's control rate: --params' when given, else what the log shows (its commands)
    rate = plant.pop("control_rate_hz", 0.0) or run.control_rate_hz
    if not 0.0 < rate <= PLANT_LIMITS["control_rate_hz"][1]:  # the check's band grows with it
        raise LogError(f"{cfg.log}: its commands or frames come at {rate:g} Hz, beyond any "
                       f"robot's control loop ({PLANT_LIMITS['control_rate_hz'][1]:g} Hz); "
                       "give the robot's rate with --params ([plant] control_rate_hz)")
    return _Run(add_log_truth(vmap, cfg.log, run.steps), summary, controller, ilc,
                PlantModel(rate, **plant), run.collector, tuning_file)


def _localized(steps: pd.DataFrame) -> np.ndarray:
    """Mask of the steps whose pose was estimated (by a fix, or dead-reckoned from one)."""
    return steps["status"].isin(["localized", "dead-reckoned"]).to_numpy()


def _require_topic(path: Path, topic: str) -> None:
    from vtr_cli.logs.reader import open_log

    lg = open_log(path)
    if lg.topic_type(topic) is None:
        raise LogError(f"{path}: no topic {topic} (--odometry); topics there: "
                       f"{', '.join(sorted(t.name for t in lg.topics()))}; or --odometry none")


def _same_log_notice(cfg: RepeatConfig, vmap: VtrMap) -> None:
    """Say once (at the first repetition) that repeating one recorded pass learns nothing new."""
    logs = [str(Path(s).resolve()) if (s := read_summary(vmap, t).get("log")) else None
            for t in (cfg.trial - 1, cfg.trial - 2) if t >= 1]
    if logs and logs[0] == str(Path(cfg.log).resolve()) and (len(logs) == 1 or logs[1] != logs[0]):
        log.warning("%s is the log trial %d was repeated on: a recorded pass does not respond "
                    "to the feedforward, so its errors repeat unchanged while the memory is "
                    "updated as if the robot had driven it again; record a new pass per trial "
                    "to see learning", cfg.log, cfg.trial - 1)


def _recorded_plant(log_path: Path) -> tuple[dict, str]:
    """The robot a log recorded by ``vtr sim record`` was driven by: its ``vtr_sim`` record's
    ``robot`` (JSON), or, for logs recorded before it carried one, the scenario file beside the
    log whose SHA-256 is the record's ``scenario_sha256``. Else no plant (``{}``: no delay, no
    lag, the built-in saturation), and the divergence warning says so."""
    from vtr_cli.logs.reader import open_log

    sim = open_log(log_path).metadata().get("vtr_sim", {})
    if "robot" in sim:
        try:
            table = json.loads(sim["robot"])
        except (ValueError, RecursionError) as exc:  # RecursionError: nested past the parser
            raise VtrError(f"{log_path}: its vtr_sim metadata's robot is not JSON ({exc}); "
                           "give the robot with --params") from None
        sc_robot = robot_from_table(table, f"{log_path} (vtr_sim robot)")
        log.info("%s: the robot model is the one the log was recorded with", log_path)
        return plant_of(sc_robot), f"{log_path} (vtr_sim robot)"
    sha = sim.get("scenario_sha256")
    folder = Path(log_path).parent
    if sha:
        for path in sorted(folder.glob("*.toml")):
            if path.is_symlink() or not path.is_file() or path.stat().st_size > 1_000_000:
                continue
            if hashlib.sha256(read_regular(path, "scenario file", 1_000_000,
                                           ScenarioError)).hexdigest() == sha:
                log.info("%s: the robot model is %s's [robot], the scenario the log was "
                         "recorded from (same SHA-256)", log_path, path)
                return plant_of(load_scenario(path).robot), str(path)
    return {}, "none"


def _ilc_for(cfg: RepeatConfig, ilc: IlcParams) -> tuple[IlcParams, str | None]:
    """The ILC settings of this trial: the scenario's (or --params'), then what `vtr ilc tune`
    stored in the map (and its tuning.json, or None), then --law."""
    ilc, path = tuned_ilc(ilc, cfg.map_dir)
    return (dataclasses.replace(ilc, law=cfg.law) if cfg.law else ilc), path


def _first_finite(values: pd.Series) -> float:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(v[0]) if v.size else math.nan
