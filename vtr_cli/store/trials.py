"""Trials and the ILC memory they produce, stored under ``MAP/trials/NNNN/``.

A trial folder holds ``summary.json`` (its figures and settings), ``steps.csv`` (one row per
control step) and ``memory.csv`` (the feedforward learned from it, used by the next trial).
It is written as a staged folder renamed into place: a trial is either complete or absent. The
memory trial N runs with is the one of trial N-1 (all zero for trial 1); nothing else holds state.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtr_cli import validation as sc
from vtr_cli.errors import IlcMemoryError, MapFormatError, TrialError
from vtr_cli.model.memory import Memory
from vtr_cli.params import ControllerParams, IlcParams, PlantBounds, SpeedAuto
from vtr_cli.store.atomic import (
    atomic_write_text,
    fsync_dir,
    remove_dead_temps,
    staged_dir,
)
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.store.regular import open_regular
from vtr_cli.store.table import (
    MAX_HEADER_CHARS,
    MAX_TABLE_BYTES,
    dump_json,
    read_json,
    read_table,
    write_table,
)

SUMMARY_FORMAT = "vtr-trial"
SUMMARY_VERSION = 2  # 2: learned_from (the trial it learned from); version 1 still reads
STEPS_FORMAT = "vtr-steps"
STEPS_VERSION = 2  # 2: plain CSV, metadata and checksum in steps.meta.json; 1 still reads
MEMORY_FORMAT = "vtr-ilc-memory"
MEMORY_VERSION = 2  # 2 added speed_mps; version 1 memories read with it unknown (NaN)
SUMMARY_FILE = "summary.json"
STEPS_FILE = "steps.csv"
MEMORY_FILE = "memory.csv"

STEP_COLUMNS = (
    "step", "time_s", "vertex", "distance_m", "longitudinal_error_m", "lateral_error_m",
    "heading_error_rad", "speed_mps", "omega_fb_radps", "omega_ff_radps", "omega_cmd_radps",
    "status",
)
# written where they apply (docs/FORMAT.md): on a log, with vision, where the truth is known
STEP_OPTIONAL_COLUMNS = (
    "stamp_ns", "vertex_tracked", "inliers", "experience_id", "ilc_lateral_error_m",
    "ilc_heading_error_rad", "speed_cmd_mps", "logged_speed_cmd_mps", "logged_omega_cmd_radps",
    "true_x_m", "true_y_m", "true_yaw_rad", "true_lateral_error_m", "true_heading_error_rad",
)
# steps.meta.json (v2) or the header line (v1) besides format, version and checksum
STEPS_META = {"map_id": sc.text, "trial": sc.count, "rows": sc.count, "table": sc.text,
              "columns": sc.texts, "csv_sha256": sc.text}
log = logging.getLogger(__name__)
# speed_mps is null where no speed was measured (a log repeat that never localized)
SUMMARY_FIELDS = {"map_id": sc.text, "trial": sc.count, "speed_mps": sc.number_or_null}
# every field a summary may hold (docs/FORMAT.md), read by a command or not: a crafted or damaged
# summary is a one-line error naming the field, never a traceback in report or export
# the settings a trial ran with: the parameter dataclasses' fields, with their bounds
_GAINS = sc.fields_of(ControllerParams)
_ILC = sc.fields_of(IlcParams)
_PLANT = sc.fields_of(PlantBounds)
_SPEED_AUTO = sc.fields_of(SpeedAuto)
# the trial whose memory a trial's feedforward came from (0: the empty memory) and the digests
# of that trial's summary and memory (their sha256 checksums; null for trial 0)
LEARNED_FROM_FIELDS = {"trial": sc.count, "summary_sha256": sc.optional(sc.hex_digest(64)),
                       "memory_sha256": sc.optional(sc.hex_digest(64))}
SUMMARY_OPTIONAL = {"learned_from": sc.record(LEARNED_FROM_FIELDS),
                    "ilc": sc.flag, "law": sc.text, "degraded": sc.flag, "steps": sc.count,
                    "completed": sc.flag, "interventions": sc.count,
                    "controller": sc.record(_GAINS), "plant_model": sc.record(_PLANT),
                    "ilc_params": sc.record(_ILC), "speed_auto": sc.record(_SPEED_AUTO),
                    "update_refused": sc.flag, "localization": sc.text, "tuning_file": sc.text,
                    "degraded_causes": sc.texts, "convergence_converges": sc.flag,
                    "convergence_monotonic": sc.flag, "convergence_diverges": sc.flag,
                    "convergence_windows": sc.count, "vertices_kept_while_lost": sc.count,
                    "vertices_kept_after_interventions": sc.count, "vertices_frozen": sc.count,
                    "steps_at_untracked_vertices": sc.count,
                    "max_lateral_error_at_untracked_vertex": sc.count,
                    "record": sc.text, "record_size_bytes": sc.count,
                    "record_mtime_ns": sc.integer, "log": sc.text, "log_size_bytes": sc.count,
                    "log_mtime_ns": sc.integer, "frames": sc.count,
                    "frames_localized": sc.count, "frames_dead_reckoned": sc.count,
                    "frames_lost": sc.count, "unpaired_frames": sc.count,
                    "skipped_messages": sc.count, "speed_source": sc.text,
                    "plant_source": sc.text, "scenario": sc.text, "scenario_sha256": sc.text,
                    "seed": sc.count, "time_of_day_h": sc.number_or_null,
                    "experiences_added": sc.count, "experiences_dropped": sc.count,
                    "experiences_total": sc.count, "experiences_bytes": sc.count,
                    "experiences_set_id": sc.text}
# the figures: a number, or null where it was not measured. Every key a vtr ever wrote in a
# summary is in SUMMARY_FIELDS, SUMMARY_OPTIONAL or here (git history of the writers: none was
# dropped, so none is legacy); any other is refused, a unit suffix no longer lets one through
SUMMARY_FIGURES = {k: sc.number_or_null for k in (
    "max_lateral_error_m", "rms_lateral_error_m", "max_heading_error_deg",
    "rms_heading_error_deg", "max_lateral_error_after_ic_m", "rms_lateral_error_after_ic_m",
    "max_heading_error_after_ic_deg", "true_max_lateral_error_m", "true_max_heading_error_deg",
    "localization_error_p50_m", "localization_error_p99_m",
    "localization_heading_error_p50_deg", "localization_heading_error_p99_deg",
    "localized_fraction", "max_lateral_error_tracked_m", "convergence_spectral_radius",
    "convergence_max_singular_value", "start_lateral_offset_m", "duration_s", "frames_per_s")}
MEMORY_META = {"map_id": sc.text, "trial": sc.count, "law": sc.text, "params": sc.record(_ILC),
               "rows": sc.count}
MEMORY_OPTIONAL_COLUMNS = ("speed_mps",)  # version 2
# a trial set aside by `repeat --force` until its replacement is in place (.tmp-discard-: vtr
# before 16)
DISCARD_PREFIX = ".discard-"
_DISCARDED = re.compile(r"\.(?:tmp-)?discard-(?P<trial>\d{4,})-(?P<pid>\d+)")
MEMORY_COLUMNS = ("vertex_id", "omega_ff_radps", "lateral_error_m", "heading_error_rad")


def trial_dir(vmap: VtrMap, trial: int) -> Path:
    return vmap.trials_dir / f"{trial:04d}"


def list_trials(vmap: VtrMap) -> list[int]:
    """Numbers of the complete trials of a map, ascending; trials a ``repeat --force`` has
    set aside (not yet dropped or restored) are warned of, naming how they come back."""
    if not vmap.trials_dir.is_dir():
        return []
    found = []
    aside: dict[int, list[int]] = {}
    for p in vmap.trials_dir.iterdir():
        if (m := _DISCARDED.fullmatch(p.name)) and p.is_dir():
            aside.setdefault(int(m["pid"]), []).append(int(m["trial"]))
        if p.is_dir() and p.name.isdigit():
            if p.name != trial_dir(vmap, int(p.name)).name:  # "1", "00001": not vtr's
                raise MapFormatError(f"{p}: not a trial folder name (trial {int(p.name)} is "
                                     f"{trial_dir(vmap, int(p.name)).relative_to(vmap.path)}); "
                                     "move it out of trials/")
            # trials are renamed into place whole: a numbered folder without its summary has
            # been damaged since (staged ones carry the temporary prefix and are not listed)
            summary = p / SUMMARY_FILE
            if not summary.is_symlink() and not summary.is_file():  # a link: its reader says
                what = ("not a regular file (a FIFO, device or folder)" if summary.exists()
                        else "missing")
                raise MapFormatError(f"{summary}: {what}; the trial is damaged: move "
                                     f"{p} and the trials after it away, then re-run them")
            found.append(int(p.name))
    for pid, trials in sorted(aside.items()):  # not gone: recover_trials puts them back
        log.warning("%s: %s %s set aside by a `vtr repeat --force` (process %d), running or "
                    "killed: the next `vtr repeat` on this map restores them if it was killed "
                    "before its trial was written", vmap.trials_dir,
                    describe_trials(sorted(trials)), "is" if len(trials) == 1 else "are", pid)
    return sorted(found)


def describe_trials(trials: list[int]) -> str:
    """Trial numbers in words, runs joined: ``trials 1-2 and 4``, ``trial 3``, ``no trials``."""
    runs: list[list[int]] = []
    for t in sorted(trials):
        if runs and t == runs[-1][1] + 1:
            runs[-1][1] = t
        else:
            runs.append([t, t])
    if not runs:
        return "no trials"
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs]
    words = parts[0] if len(parts) == 1 else f"{', '.join(parts[:-1])} and {parts[-1]}"
    return f"trial{'s' if len(trials) > 1 else ''} {words}"


def require_trial(vmap: VtrMap, trial: int) -> None:
    """Refuse a trial the map does not hold, saying which it holds."""
    trials = list_trials(vmap)
    if trial not in trials:
        raise TrialError(f"{vmap.path}: no trial {trial} ("
                         f"{describe_trials(trials) if trials else 'no trials yet'})")


def trials_to_discard(existing: list[int], trial: int, force: bool, map_dir: Path) -> list[int]:
    """Check the numbering rules for a new trial ``trial``; return the trials ``--force`` discards.

    Trial 1 may always run; trial N > 1 needs trials 1 to N-1 (a trial learns from the one
    before it). An existing N, or a missing N with later trials there, is refused unless
    ``force``, which discards N and every later trial.
    """
    if trial < 1:
        raise TrialError(f"{map_dir}: trial numbers start at 1, got {trial}")
    missing = [t for t in range(1, existing[-1]) if t not in existing] if existing else []
    have = describe_trials(existing) if existing else "no trials yet"
    gap = (f"{map_dir}: holds {have}; {describe_trials(missing)} "
           f"{'is' if len(missing) == 1 else 'are'} missing (moved or deleted)")
    if missing and missing[0] < trial:
        raise TrialError(f"{gap}: trial {trial} needs every trial before it; put trial "
                         f"{missing[0]} back, or run --trial {missing[0]} --force (it discards "
                         f"the trials after it)")
    if trial > 1 and trial - 1 not in existing:
        nxt = (existing[-1] + 1) if existing else 1
        raise TrialError(
            f"{map_dir}: trial {trial} needs trial {trial - 1} first ({have}); run --trial {nxt}"
        )
    later = [t for t in existing if t >= trial]
    if later and not force:
        if trial in existing:
            raise TrialError(
                f"{map_dir}: trial {trial} exists; pass --force to discard trials "
                f"{later[0]}-{later[-1]} and run it again, or run --trial {existing[-1] + 1}"
            )
        raise TrialError(f"{gap}: pass --force to discard {describe_trials(later)} and run "
                         f"trial {trial}, or put trial {trial} back")
    return later


def discard_trials(vmap: VtrMap, trials: list[int]) -> list[tuple[Path, Path]]:
    """Move trials aside, newest first, so that what remains is always a gap-free sequence;
    return (aside, original) pairs for :func:`restore_trials` or :func:`drop_trials`.

    Until they are dropped the set-aside trials stay recoverable: a run killed meanwhile has its
    discard completed or undone by the next one (:func:`recover_trials`)."""
    moved = []
    for t in sorted(trials, reverse=True):
        d = trial_dir(vmap, t)
        aside = vmap.trials_dir / f"{DISCARD_PREFIX}{t:04d}-{os.getpid()}"
        os.replace(d, aside)
        moved.append((aside, d))
    if moved:
        fsync_dir(vmap.trials_dir)
    return moved


def restore_trials(moved: list[tuple[Path, Path]]) -> None:
    """Put discarded trials back (the run that discarded them failed), oldest first."""
    for aside, d in reversed(moved):
        os.replace(aside, d)
    if moved:
        fsync_dir(moved[0][1].parent)


def drop_trials(moved: list[tuple[Path, Path]]) -> None:
    """Delete discarded trials for good (their replacement is in place), newest first: the
    lowest one goes last, so an interrupted drop is still recognized as one."""
    for aside, _ in moved:
        shutil.rmtree(aside, ignore_errors=True)


def recover_trials(vmap: VtrMap) -> list[str]:
    """Finish what a killed run left in ``trials/`` (call under the map's lock); return what was
    done, one sentence each (also logged as warnings).

    A killed ``repeat --trial N --force`` leaves its discarded trials N.. aside: if its new
    trial N is in place the discard is completed (the map is in the new state), else they are
    put back (the old state). Staged trial folders of dead processes are deleted.
    """
    done = []
    if not vmap.trials_dir.is_dir():
        return done
    batches: dict[int, list[tuple[int, Path]]] = {}
    for p in vmap.trials_dir.iterdir():
        m = _DISCARDED.fullmatch(p.name)
        if m and p.is_dir() and not p.is_symlink():
            batches.setdefault(int(m["pid"]), []).append((int(m["trial"]), p))
    for pid, batch in sorted(batches.items()):
        batch.sort()
        first, last = batch[0][0], batch[-1][0]
        span = f"{first}-{last}" if last != first else f"{first}"
        if trial_dir(vmap, first).exists():  # the new trial made it: finish the discard
            drop_trials([(p, trial_dir(vmap, t)) for t, p in reversed(batch)])
            done.append(f"completed the discard of trials {span} that an interrupted "
                        f"`repeat --force` (process {pid}) had begun")
        else:
            restore_trials([(p, trial_dir(vmap, t)) for t, p in reversed(batch)])
            done.append(f"restored trials {span} that an interrupted `repeat --force` "
                        f"(process {pid}) had set aside")
    for p in remove_dead_temps(vmap.trials_dir):
        done.append(f"removed {p.name}, a trial an interrupted run had not finished writing")
    for line in done:
        log.warning("%s: %s", vmap.trials_dir, line)
    return done


def write_trial(
    vmap: VtrMap, trial: int, summary: dict[str, Any], steps: pd.DataFrame, memory: Memory
) -> Path:
    """Write a complete trial folder atomically and return its path."""
    final = trial_dir(vmap, trial)
    if vmap.trials_dir.is_symlink():
        raise MapFormatError(f"{vmap.trials_dir}: is a symbolic link; vtr writes trials only "
                             "inside the map: make it a real folder")
    vmap.trials_dir.mkdir(exist_ok=True)
    meta = {"map_id": vmap.info.map_id, "trial": trial}
    doc = {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, **meta, **summary,
           "learned_from": predecessor(vmap, trial)}
    mem_meta = {**meta, "law": memory.law, "params": memory.params,
                "rows": int(memory.omega_ff_radps.size)}
    mem_frame = pd.DataFrame({
        "vertex_id": np.arange(memory.omega_ff_radps.size),
        "omega_ff_radps": memory.omega_ff_radps,
        "lateral_error_m": memory.lateral_error_m,
        "heading_error_rad": memory.heading_error_rad,
        "speed_mps": memory.speed_mps,
    })
    try:
        with staged_dir(final) as tmp:
            write_table(tmp / STEPS_FILE, STEPS_FORMAT, STEPS_VERSION,
                        {**meta, "rows": len(steps)}, steps, sidecar=True)
            write_table(tmp / MEMORY_FILE, MEMORY_FORMAT, MEMORY_VERSION, mem_meta, mem_frame)
            atomic_write_text(tmp / SUMMARY_FILE, dump_json(doc))
            _read_back(vmap, trial, tmp)
    except OSError as exc:
        raise TrialError(f"{final}: cannot write the trial ({exc.strerror or exc}); check free "
                         "space and permissions: the map and its earlier trials are unchanged"
                         ) from None
    return final


def _read_back(vmap: VtrMap, trial: int, folder: Path) -> None:
    """Read a staged trial folder with the readers every command uses: a trial they would
    refuse is never put in place (a TrialError naming what, the map unchanged), so no run
    leaves a map its own commands refuse."""
    try:
        _summary_at(vmap, trial, folder / SUMMARY_FILE)
        _steps_at(vmap, trial, folder / STEPS_FILE)
        _memory_at(vmap, trial, folder / MEMORY_FILE)
    except (MapFormatError, IlcMemoryError) as exc:
        raise TrialError(f"{trial_dir(vmap, trial)}: not written, its readers would refuse it "
                         f"({exc}); the map and its earlier trials are unchanged") from None


def _check_number(f: Path, inside: Any, trial: int, error: type[Exception]) -> None:
    """A trial's documents name its number: a folder copied or renamed under another number
    (its memory learned from another trial) is refused, naming both."""
    if sc.count(inside) and inside == trial:
        return
    if not sc.count(inside):
        raise error(f"{f}: damaged ('trial' is {inside!r:.40}, not {trial}); re-run trial "
                    f"{trial} with --force")
    raise error(f"{f}: says trial {inside}, but lies in trials/{trial:04d}: a trial folder "
                f"copied or renamed; move it back to trials/{inside:04d} or re-run trial "
                f"{trial} with --force")


def read_summary(vmap: VtrMap, trial: int) -> dict[str, Any]:
    """The summary of a stored trial, checked against the map's identity."""
    return _summary_at(vmap, trial, trial_dir(vmap, trial) / SUMMARY_FILE)


def _summary_at(vmap: VtrMap, trial: int, f: Path) -> dict[str, Any]:
    """The summary of trial ``trial`` in file ``f`` (:func:`read_summary`)."""
    fix = f"re-run trial {trial} with --force"
    doc = read_json(f, SUMMARY_FORMAT, SUMMARY_VERSION, MapFormatError, fix)
    sc.check_document(doc, SUMMARY_FIELDS, {**SUMMARY_OPTIONAL, **SUMMARY_FIGURES}, str(f),
                      MapFormatError, fix)
    if doc.get("map_id") != vmap.info.map_id:
        raise MapFormatError(f"{f}: belongs to another map (map_id differs)")
    _check_number(f, doc["trial"], trial, MapFormatError)
    if doc["version"] < 2 and "learned_from" in doc:  # a key of version 2
        raise MapFormatError(f"{f}: version {doc['version']} has no learned_from (a key of "
                             f"version 2); {fix}")
    if doc["version"] >= 2:
        if "learned_from" not in doc:
            raise MapFormatError(f"{f}: damaged (no 'learned_from'); {fix}")
        _check_lineage(vmap, trial, f, doc["learned_from"])
    # JSON has no NaN: a figure that could not be measured is written as null
    return {k: math.nan if v is None else v for k, v in doc.items()}


def predecessor(vmap: VtrMap, trial: int) -> dict[str, Any]:
    """What trial ``trial`` learns from, as its summary records it (``learned_from``): trial
    ``trial - 1``, with the checksums of its summary and its memory as they are on disk now
    (null for trial 0, the empty memory; a predecessor written before checksums: null)."""
    before = trial - 1
    if before == 0:
        return {"trial": 0, "summary_sha256": None, "memory_sha256": None}
    d = trial_dir(vmap, before)
    fix = f"re-run trial {before} with --force"
    doc = read_json(d / SUMMARY_FILE, SUMMARY_FORMAT, SUMMARY_VERSION, MapFormatError, fix)
    with open_regular(d / MEMORY_FILE, "table", MAX_TABLE_BYTES, MapFormatError,
                      missing=f"missing; {fix}") as fh:  # its header line only
        first = fh.readline(MAX_HEADER_CHARS + 1)
    try:
        memory = json.loads(first[2:]).get("sha256") if first.startswith(b"# ") else None
    except (ValueError, RecursionError, AttributeError):
        memory = None  # a damaged memory: no digest, which no recorded one matches
    return {"trial": before, "summary_sha256": doc.get("sha256"),
            "memory_sha256": memory if isinstance(memory, str) else None}


def _check_lineage(vmap: VtrMap, trial: int, f: Path, recorded: dict[str, Any]) -> None:
    """Refuse a summary whose recorded predecessor (``learned_from``) is not the map's trial
    before it as it is now: a trial copied from another copy of the map (one map_id), or its
    predecessor replaced since, learned from a feedforward this map does not hold."""
    if recorded.get("trial") != trial - 1:
        raise MapFormatError(f"{f}: damaged (learned_from names trial "
                             f"{recorded.get('trial')!r:.40}, "
                             f"not {trial - 1}); re-run trial {trial} with --force")
    now = predecessor(vmap, trial)
    differ = [k.removesuffix("_sha256") for k in ("summary_sha256", "memory_sha256")
              if recorded.get(k) != now[k]]
    if differ:
        raise MapFormatError(
            f"{f}: trial {trial} learned from a trial {trial - 1} that is not this map's trial "
            f"{trial - 1} (its {' and '.join(differ)} differ{'s' if len(differ) == 1 else ''} "
            f"from what trial {trial} recorded): a trial copied from another copy of the map, "
            f"or trial {trial - 1} replaced since; put back the trial {trial - 1} it learned "
            f"from, or re-run trial {trial} with --force")


def read_steps(vmap: VtrMap, trial: int) -> pd.DataFrame:
    """The per-step table of a stored trial."""
    return _steps_at(vmap, trial, trial_dir(vmap, trial) / STEPS_FILE)


def _steps_at(vmap: VtrMap, trial: int, f: Path) -> pd.DataFrame:
    """The step table of trial ``trial`` in file ``f`` (:func:`read_steps`)."""
    meta, frame = read_table(f, STEPS_FORMAT, STEPS_VERSION, STEP_COLUMNS, MapFormatError,
                             STEP_OPTIONAL_COLUMNS, STEPS_META)
    if meta.get("map_id") != vmap.info.map_id:
        raise MapFormatError(f"{f}: belongs to another map (map_id differs)")
    _check_number(f, meta.get("trial"), trial, MapFormatError)
    _check_steps(f, frame, len(vmap.vertices), f"re-run trial {trial} with --force")
    return frame


def _check_steps(f: Path, frame: pd.DataFrame, n_vertices: int, fix: str) -> None:
    """The columns every reader uses hold what they should: numbers (NaN where not measured),
    whole numbers for ``vertex`` (one of the map's) and ``stamp_ns``; a table whose checksums
    were made anew is checked all the same, never an IndexError in export or report."""
    integers = ("vertex", "stamp_ns")
    for c in (*STEP_COLUMNS, "stamp_ns"):
        if c == "status" or c not in frame.columns:
            continue
        col = frame[c]
        ok = (pd.api.types.is_integer_dtype(col) if c in integers
              else pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col))
        if not ok:
            num = pd.to_numeric(col, errors="coerce")
            bad = col[num.isna() | (num != num.round()) if c in integers
                      else num.isna() & col.notna()]
            shown = bad.iloc[0] if len(bad) else col.iloc[0]
            raise MapFormatError(f"{f}: damaged ({c!r} holds {shown!r:.40}, not "
                                 f"{'whole numbers' if c in integers else 'numbers'}); {fix}")
    for c in frame.columns:  # a figure past any quantity's (report's axes overflowed)
        col = frame[c]
        if pd.api.types.is_float_dtype(col) and (col.abs() > sc.MAX_NUMBER).any():
            i = int(np.argmax(col.abs().to_numpy() > sc.MAX_NUMBER))
            raise MapFormatError(f"{f}: damaged (row {i + 1}: {c} {float(col.iloc[i]):g} is "
                                 f"beyond +-{sc.MAX_NUMBER:g}, what any figure takes); {fix}")
    for c, scale in (("stamp_ns", 1), ("time_s", 1e-9)):  # stamps a log can hold, no NaN
        t = frame[c].to_numpy(dtype=float) if c in frame.columns else np.zeros(0)
        bad = np.flatnonzero(~((t >= 0) & (t <= sc.MAX_STAMP_NS * scale)))
        if bad.size:
            i = int(bad[0])
            raise MapFormatError(f"{f}: damaged (row {i + 1}: {c} {float(t[i]):g} is outside 0 to "
                                 f"{sc.MAX_STAMP_NS * scale:g}, what a log holds); {fix}")
    v = frame["vertex"].to_numpy()
    outside = np.flatnonzero((v < 0) | (v >= n_vertices))
    if outside.size:
        i = int(outside[0])
        raise MapFormatError(f"{f}: damaged (row {i + 1}: vertex {v[i]} is not one of the "
                             f"map's {n_vertices} vertices); {fix}")


def read_memory(vmap: VtrMap, trial: int) -> Memory:
    """The memory learned from ``trial`` (trial 0: the empty memory)."""
    if trial == 0:
        return Memory.empty(vmap.info.map_id, len(vmap.vertices))
    return _memory_at(vmap, trial, trial_dir(vmap, trial) / MEMORY_FILE)


def _memory_at(vmap: VtrMap, trial: int, f: Path) -> Memory:
    """The memory learned from trial ``trial``, in file ``f`` (:func:`read_memory`)."""
    meta, frame = read_table(f, MEMORY_FORMAT, MEMORY_VERSION, MEMORY_COLUMNS, IlcMemoryError,
                             MEMORY_OPTIONAL_COLUMNS)
    # its header: every key there, none unknown (the nearest known one named), of its type
    sc.check_document(meta, MEMORY_META, {}, str(f), IlcMemoryError, f"re-run trial {trial}")
    if meta.get("map_id") != vmap.info.map_id:
        raise IlcMemoryError(
            f"{f}: ILC memory of another map (map_id {meta.get('map_id')!r}, this map is "
            f"{vmap.info.map_id!r}); re-run the trial on this map"
        )
    _check_number(f, meta["trial"], trial, IlcMemoryError)
    n = len(vmap.vertices)
    if len(frame) != n:
        raise IlcMemoryError(f"{f}: {len(frame)} vertices, the map has {n}; re-run trial {trial}")
    try:
        omega = frame["omega_ff_radps"].to_numpy(dtype=float)
        e_l = frame["lateral_error_m"].to_numpy(dtype=float)
        e_h = frame["heading_error_rad"].to_numpy(dtype=float)
        speed = (frame["speed_mps"].to_numpy(dtype=float) if "speed_mps" in frame.columns
                 else np.full(n, np.nan))
    except (ValueError, TypeError):
        raise IlcMemoryError(f"{f}: damaged (non-numeric values); re-run trial {trial}") from None
    if not np.all(np.isfinite(omega)):
        raise IlcMemoryError(f"{f}: damaged (feedforward not finite); re-run trial {trial}")
    return Memory(vmap.info.map_id, trial, omega, e_l, e_h, speed, meta["law"],
                  dict(meta["params"]))
