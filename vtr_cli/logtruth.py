"""The true errors of a repeat on a recorded log, where both passes carry ground truth.

A log from ``vtr sim record`` or ``vtr convert kitti|euroc`` has ``/ground_truth/pose``
(base_link in a world frame). With it in the repeat log and in the teach log the map was taught
from (``map.json`` ``source.log``), each frame's true errors are its true base_link pose expressed
in the true pose of the vertex the estimate used (the teach log's ground truth at that vertex's
``stamp_ns``), projected as the estimated errors are: the same figures as the simulator's
``true_*`` columns, and the localization error is then estimated minus true.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from vtr_cli.errors import LogError
from vtr_cli.geometry import PoseSeries, invert, project_to_vertex, yaw_of
from vtr_cli.logs.poses import read_poses
from vtr_cli.logs.reader import open_log
from vtr_cli.store.mapstore import VtrMap

log = logging.getLogger(__name__)

TRUTH_TOPIC = "/ground_truth/pose"
TRUTH_COLUMNS = ("true_x_m", "true_y_m", "true_yaw_rad", "true_lateral_error_m",
                 "true_heading_error_rad")


def _truth(path: Path) -> PoseSeries | None:
    """The series of T_world_base of a log's ground truth, or None when it has none."""
    lg = open_log(path)
    if lg.topic_type(TRUTH_TOPIC) is None:
        return None
    return read_poses(lg, TRUTH_TOPIC)


def truth_digest(series: PoseSeries | None) -> str | None:
    """SHA-256 of a ground-truth series (its stamps as int64, its poses as float64), None
    for none."""
    if series is None:
        return None
    h = hashlib.sha256(np.asarray(series.stamps_ns, dtype="<i8").tobytes())
    h.update(np.asarray(series.poses, dtype="<f8").tobytes())
    return h.hexdigest()


def log_size(path: Path | str) -> int:
    """The bytes of a log: its file's, or a folder's (a rosbag2 bag) files' together."""
    if os.path.isdir(path):
        return sum(e.stat(follow_symlinks=False).st_size for e in os.scandir(path)
                   if e.is_file(follow_symlinks=False))
    return os.stat(path).st_size


def log_identity(path: Path, first_stamp_ns: int, last_stamp_ns: int) -> dict:
    """map.json's ``source.log_identity`` of the teach log at ``path``: its size, the stamps
    of the first and last frames taught, and the digest of its ground truth."""
    try:
        truth = _truth(path)
    except LogError:  # unreadable now: no true errors will be taken from it either
        truth = None
    return {"size_bytes": log_size(path), "first_stamp_ns": int(first_stamp_ns),
            "last_stamp_ns": int(last_stamp_ns),
            "truth_poses": 0 if truth is None else len(truth),
            "truth_sha256": truth_digest(truth)}


def _changed(vmap: VtrMap, teach_log: str, taught) -> str | None:
    """Why the teach log at ``teach_log`` is not the one the map was taught from (its
    ``source.log_identity``), or None when it is (or the map, taught before vtr kept the
    identity, cannot tell: said on stderr)."""
    ident = vmap.info.source.get("log_identity")
    if ident is None:
        log.info("%s records no identity of its teach log (taught before vtr kept one): the "
                 "true errors are taken from %s as it is now", vmap.path / "map.json", teach_log)
        return None
    size = log_size(teach_log)
    if size != ident["size_bytes"]:
        return f"{size} bytes, the map was taught from {ident['size_bytes']}"
    if truth_digest(taught) != ident["truth_sha256"]:
        return "its ground truth differs from the one the map was taught with"
    return None


def truth_in_map(vmap: VtrMap, log_path: Path, stamps_ns: np.ndarray
                 ) -> tuple[np.ndarray, list[np.ndarray], bool] | None:
    """The true base_link poses of log ``log_path`` at ``stamps_ns`` (those within its
    ``/ground_truth/pose``; 3-D: z, roll and pitch kept), in the map frame: the world of the
    truth is put on the map through the teach log's truth at the first vertex, so that they
    share the estimate's frame and origin. Returns (stamps, T_map_base, True); when the teach
    log cannot place the truth (absent, or without truth at the first vertex), the poses in
    the truth's own world and False (warned); None when the log has no truth."""
    try:
        rep = _truth(Path(log_path))
    except LogError as exc:
        log.warning("no true trajectory: %s", exc)
        return None
    if rep is None:
        return None
    keep = np.array([rep.inside(int(t)) for t in stamps_ns], dtype=bool)
    stamps = np.asarray(stamps_ns, dtype=np.int64)[keep]
    poses = list(rep.at_all(stamps))
    T_map_world = _map_from_world(vmap)
    if T_map_world is None:
        log.warning("%s: the teach log's %s does not reach the map's first vertex: the true "
                    "trajectory is in its own world frame, not the map's", log_path,
                    TRUTH_TOPIC)
        return stamps, poses, False
    return stamps, [T_map_world @ T for T in poses], True


def _map_from_world(vmap: VtrMap) -> np.ndarray | None:
    """T_map_world: the teach log's ground truth at the first vertex's stamp is the first
    vertex's pose; None without a teach log, its truth, or truth at that stamp."""
    teach_log = vmap.info.source.get("log")
    if not isinstance(teach_log, str) or not Path(teach_log).exists():
        return None
    try:
        taught = _truth(Path(teach_log))
    except LogError:
        return None
    t0 = int(vmap.vertices.stamp_ns[0])
    if taught is None or not taught.inside(t0):
        return None
    return vmap.vertices.T_map_vertex(0) @ invert(taught.at(t0))


def add_log_truth(vmap: VtrMap, repeat_log: Path, steps: pd.DataFrame) -> pd.DataFrame:
    """``steps`` with the ``true_*`` columns when both logs have ground truth (else unchanged,
    saying why on stderr when the repeat log has it and the teach log cannot give it)."""
    try:
        rep = _truth(repeat_log)
        if rep is None:
            return steps
        teach_log = vmap.info.source.get("log")
        if teach_log is not None and not isinstance(teach_log, str):  # a crafted map.json
            log.warning("%s has %s, but map.json's source.log is %r, not a path: no true "
                        "errors", repeat_log, TRUTH_TOPIC, teach_log)
            return steps
        if not teach_log or not Path(teach_log).exists():
            log.warning("%s has %s, but the teach log %s is not there: no true errors (run "
                        "from the folder teach ran in)", repeat_log, TRUTH_TOPIC, teach_log)
            return steps
        taught = _truth(Path(teach_log))
    except LogError as exc:
        log.warning("no true errors: %s", exc)
        return steps
    why = _changed(vmap, teach_log, taught)
    if why is not None:  # re-recorded at its old path: its truth is another pass's
        log.warning("%s: not the log the map was taught from (%s): no true errors for %s; "
                    "give the map's own teach log at that path", teach_log, why, repeat_log)
        return steps
    if taught is None:
        log.warning("%s has no %s: no true errors for %s", teach_log, TRUTH_TOPIC, repeat_log)
        return steps
    stamps = vmap.vertices.stamp_ns
    vertex_truth: dict[int, np.ndarray | None] = {}
    rows = []
    for stamp, vertex in zip(steps["stamp_ns"].to_numpy(dtype=np.int64),
                             steps["vertex"].to_numpy(dtype=int), strict=True):
        if vertex not in vertex_truth:
            t_v = int(stamps[vertex])
            vertex_truth[vertex] = taught.at(t_v) if taught.inside(t_v) else None
        T_v = vertex_truth[vertex]
        if T_v is None or not rep.inside(int(stamp)):
            rows.append((math.nan,) * len(TRUTH_COLUMNS))
            continue
        T = rep.at(int(stamp))
        e = project_to_vertex(T_v, T)
        rows.append((T[0, 3], T[1, 3], yaw_of(T), e.lateral_error_m,
                     e.heading_error_rad))
    return steps.assign(**dict(zip(TRUTH_COLUMNS, np.array(rows, dtype=float).T, strict=True)))
