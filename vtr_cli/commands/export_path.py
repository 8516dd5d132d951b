"""``vtr export path``: a map's taught path, or one trial's trajectory, in the formats of evo.

- ``tum``: one line per pose, ``stamp_s tx ty tz qx qy qz qw``;
- ``kitti``: one line per pose, the 3x4 pose matrix row-major (no stamps: KITTI keeps them in
  a separate ``times.txt``, written beside the file as ``<name>.times.txt``);
- ``csv``: EuRoC's ASL layout (``state_groundtruth_estimate0/data.csv``): a ``#``-commented
  header row, then ``stamp_ns, x, y, z, qw, qx, qy, qz``; pandas, spreadsheets and evo read it.

Without ``trial``: the vertex poses with their teach stamps. With ``trial`` N: the base_link pose
of every step of trial N that had an estimate (lost steps have none), as the controller saw it
(the step's vertex pose moved by its longitudinal, lateral and heading errors), stamped with the
log's ``stamp_ns`` (simulator: ``time_s`` from the trial's start). Where the truth is known the
true trajectory goes beside it as ``<stem>.true<suffix>``, in the estimate's frame and origin:
the simulator's (its world is the map frame), or the repeat log's ``/ground_truth/pose`` (3-D),
put in the map frame through the teach log's truth at the first vertex (a teach log without
truth: in the truth's own world, with a warning). The taught path's truth goes beside it
likewise when the teach log has ``/ground_truth/pose``.

``--frame base_link`` gives base_link in the map frame (the first teach pose); ``--frame camera``
the left camera's poses relative to the taught first camera pose, as KITTI's ``poses.txt`` does
(needs a map taught from a log, which records the extrinsic).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtr_cli.errors import OutputExistsError, VtrError
from vtr_cli.geometry import T_planar, invert, quat_from_matrix
from vtr_cli.logs.identity import trial_log
from vtr_cli.logtruth import truth_in_map
from vtr_cli.store.atomic import atomic_write_text
from vtr_cli.store.mapstore import VtrMap, load_map, refuse_inside_map
from vtr_cli.store.trials import read_steps, read_summary, require_trial

log = logging.getLogger(__name__)

FORMATS = ("tum", "kitti", "csv")
CSV_HEADER = ("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
              "q_RS_y [],q_RS_z []")


@dataclass(frozen=True)
class ExportConfig:
    map_dir: Path
    fmt: str
    frame: str | None  # None: base_link (with a hint when the map knows its camera)
    out: Path
    force: bool = False
    trial: int | None = None  # None: the taught path


@dataclass(frozen=True)
class ExportResult:
    out: str
    poses: int
    format: str
    frame: str
    trial: int | None = None
    true_out: str | None = None  # the true trajectory beside it (a trial that has the truth)
    true_poses: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def _trial_poses(vmap: VtrMap, trial: int) -> tuple[np.ndarray, list, np.ndarray, list, bool]:
    """(stamps ns, estimated T_map_base) and (stamps ns, true T_base) of a trial's steps, and
    whether the truth is in the map frame (the estimate's frame and origin).

    On a log the truth is the log's ``/ground_truth/pose`` at each step's stamp (3-D: z, roll
    and pitch kept), put in the map frame through the teach log's truth at the first vertex
    (:func:`vtr_cli.logtruth.truth_in_map`); in the simulator the steps' planar ``true_*``
    columns, whose world is the map frame."""
    require_trial(vmap, trial)
    s = read_steps(vmap, trial)
    stamps = (s["stamp_ns"].to_numpy(dtype=np.int64) if "stamp_ns" in s
              else np.round(s["time_s"].to_numpy(dtype=float) * 1e9).astype(np.int64))
    err = s[["longitudinal_error_m", "lateral_error_m", "heading_error_rad"]].to_numpy(float)
    known = np.all(np.isfinite(err), axis=1)
    est = [vmap.vertices.T_map_vertex(int(i)) @ T_planar(e)
           for i, e in zip(s["vertex"].to_numpy()[known], err[known], strict=True)]
    summary = read_summary(vmap, trial)
    log_path = trial_log(summary, trial) if summary.get("log") else None
    if log_path is not None and (found := truth_in_map(vmap, log_path, stamps)) is not None:
        return stamps[known], est, *found
    true_stamps, truth = np.zeros(0, dtype=np.int64), []
    if "true_x_m" in s and not summary.get("log"):
        xyz = s[["true_x_m", "true_y_m", "true_yaw_rad"]].to_numpy(dtype=float)
        ok = np.all(np.isfinite(xyz), axis=1)
        true_stamps, truth = stamps[ok], [T_planar(p) for p in xyz[ok]]
    return stamps[known], est, true_stamps, truth, True


def _lines(fmt: str, stamps_ns: np.ndarray, poses: list[np.ndarray]) -> str:
    rows = []
    for t, T in zip(stamps_ns, poses, strict=True):
        q = quat_from_matrix(T[:3, :3])
        if fmt == "tum":
            rows.append(f"{int(t) // 1_000_000_000}.{int(t) % 1_000_000_000:09d} "
                        + " ".join(f"{x:.9g}" for x in (*T[:3, 3], *q)))
        elif fmt == "kitti":
            rows.append(" ".join(f"{x:.9e}" for x in T[:3, :].ravel()))
        else:
            rows.append(f"{int(t)}," + ",".join(f"{x:.9g}" for x in (*T[:3, 3], q[3], *q[:3])))
    head = CSV_HEADER + "\n" if fmt == "csv" else ""
    return head + "\n".join(rows) + "\n"


def _write(fmt: str, out: Path, stamps_ns: np.ndarray, poses: list[np.ndarray]) -> None:
    if fmt == "kitti":
        atomic_write_text(_times(out), "".join(
            f"{int(t) // 1_000_000_000}.{int(t) % 1_000_000_000:09d}\n" for t in stamps_ns))
    atomic_write_text(out, _lines(fmt, stamps_ns, poses))


def _times(out: Path) -> Path:
    return out.with_name(out.stem + ".times.txt")


def _true_path(out: Path) -> Path:
    return out.with_name(out.stem + ".true" + out.suffix)


def export_path(cfg: ExportConfig) -> ExportResult:
    """Write the taught path (or trial ``cfg.trial``'s trajectory) to ``cfg.out``."""
    if cfg.fmt not in FORMATS:
        raise VtrError(f"unknown format {cfg.fmt!r}; use one of {', '.join(FORMATS)}")
    vmap = load_map(cfg.map_dir)
    out = Path(cfg.out)
    refuse_inside_map(out)
    frame = cfg.frame or "base_link"
    if cfg.trial is None:
        v = vmap.vertices
        stamps, poses = v.stamp_ns, [v.T_map_vertex(i) for i in range(len(v))]
        true_stamps, truth, in_map = np.zeros(0, dtype=np.int64), [], True
        teach_log = vmap.info.source.get("log")
        if isinstance(teach_log, str) and Path(teach_log).exists():  # the taught path's truth
            found = truth_in_map(vmap, Path(teach_log), stamps)
            if found is not None:
                true_stamps, truth, in_map = found
    else:
        stamps, poses, true_stamps, truth, in_map = _trial_poses(vmap, cfg.trial)
        if not poses:
            raise VtrError(f"{vmap.path}: trial {cfg.trial} has no localized step to export")
    targets = [out] + ([_true_path(out)] if truth else [])
    targets += [_times(t) for t in targets] if cfg.fmt == "kitti" else []
    for t in targets:
        if t.exists() and not cfg.force:
            raise OutputExistsError(f"{t}: exists; pass --force to overwrite it")
    if frame == "camera":
        cam = vmap.info.camera
        if not cam:
            raise VtrError(f"{cfg.map_dir}: map has no camera extrinsic (taught in the "
                           "simulator); use --frame base_link")
        T_bc = np.asarray(cam["T_base_camera"], dtype=float).reshape(4, 4)
        first_inv = invert(vmap.vertices.T_map_vertex(0) @ T_bc)
        poses = [first_inv @ T @ T_bc for T in poses]
        if truth and in_map:  # the same frame and origin as the estimate
            truth = [first_inv @ T @ T_bc for T in truth]
        elif truth:  # a truth the map cannot place: the camera relative to its first pose
            t_first = invert(truth[0] @ T_bc)
            truth = [t_first @ T @ T_bc for T in truth]
    elif cfg.frame is None and vmap.info.camera:
        log.info("poses of base_link (x forward, z up); KITTI's poses.txt and TUM's "
                 "groundtruth.txt hold camera poses (z forward): to compare with them, export "
                 "with --frame camera")
    _write(cfg.fmt, out, stamps, poses)
    if truth:
        _write(cfg.fmt, _true_path(out), true_stamps, truth)
    return ExportResult(str(out), len(poses), cfg.fmt, frame, cfg.trial,
                        str(_true_path(out)) if truth else None, len(truth))

