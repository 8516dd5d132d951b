"""Why a run finished degraded (exit 3), in words: the cause and where (steps, frames, vertices).

Every command that exits 3 prints these as one WARNING line on stderr, and a repeat stores them
in its summary (``degraded_causes``), so that an exit code is never the only trace of a problem.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vtr_cli.model.vertices import Vertices
from vtr_cli.store.mapstore import load_map


def ranges(values, limit: int = 6) -> str:
    """``[3, 4, 5, 9]`` as ``"3-5, 9"``; past ``limit`` runs, ``", ... (N in all)"``."""
    v = np.unique(np.asarray(values, dtype=int))
    if v.size == 0:
        return ""
    breaks = np.flatnonzero(np.diff(v) != 1)
    starts, ends = np.r_[v[0], v[breaks + 1]], np.r_[v[breaks], v[-1]]
    runs = [f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, ends, strict=True)]
    more = f", ... ({v.size} in all)" if len(runs) > limit else ""
    return ", ".join(runs[:limit]) + more


def untracked_vertices(vertices: Vertices) -> np.ndarray:
    """Indices of the vertices whose teach frame visual odometry could not track (a gap whose
    pose is the motion prior; ``tracked = 0`` in ``vertices.csv``)."""
    if vertices.tracked is None:
        return np.zeros(0, dtype=int)
    return np.flatnonzero(~np.asarray(vertices.tracked, dtype=bool))


def repeat_causes(summary: dict, steps: pd.DataFrame, vertices: Vertices) -> list[str]:
    """The causes of a degraded repeat trial (empty when it is not degraded)."""
    causes = []
    status = steps["status"].to_numpy() if len(steps) else np.array([], dtype=object)
    hit = np.flatnonzero(status == "intervention")
    if summary.get("interventions", 0) > 0:
        where = (f" at steps {ranges(steps['step'].to_numpy()[hit])} (vertices "
                 f"{ranges(steps['vertex'].to_numpy()[hit])})" if hit.size else "")
        causes.append(f"{summary['interventions']} interventions{where}")
    if not summary.get("completed", True):
        last = int(steps["vertex"].iloc[-1]) if len(steps) else 0
        why = ("the robot was lost" if len(steps) and status[-1] == "lost"
               else "the log ended" if summary.get("log") else "out of time")
        causes.append(f"route not finished ({why}): stopped at vertex {last} of "
                      f"{len(vertices) - 1}, {vertices.distance_m[last]:.1f} of "
                      f"{vertices.distance_m[-1]:.1f} m")
    lost = np.flatnonzero(status == "lost")
    if summary.get("frames_lost", 0) > 0 and lost.size:
        causes.append(f"{lost.size} frames lost (frames {ranges(steps['step'].to_numpy()[lost])}"
                      f", near vertices {ranges(steps['vertex'].to_numpy()[lost])})")
    if summary.get("unpaired_frames", 0) > 0:
        causes.append(f"{summary['unpaired_frames']} frames without a stereo partner")
    if summary.get("skipped_messages", 0) > 0:
        causes.append(f"{summary['skipped_messages']} messages skipped (corrupt, or pairs out "
                      "of stamp order)")
    if summary.get("update_refused"):
        causes.append("the memory update was refused (--safe: spectral radius "
                      f"{summary.get('convergence_spectral_radius', float('nan')):.3f})")
    return causes


def teach_causes(result) -> list[str]:
    """The causes of a degraded teach (a ``TeachResult``; its map names the gaps)."""
    causes = []
    vo_failures, unpaired_frames = result.vo_failures, result.unpaired_frames
    skipped_messages = result.skipped_messages
    if vo_failures:
        gaps = untracked_vertices(load_map(result.map_dir).vertices)
        where = (f"; vertices {ranges(gaps)} are gaps (tracked = 0), a repeat's errors there "
                 "are not to be trusted" if gaps.size else "")
        causes.append(f"visual odometry failed on {vo_failures} frames{where}")
    if unpaired_frames:
        causes.append(f"{unpaired_frames} frames without a stereo partner")
    if skipped_messages:
        causes.append(f"{skipped_messages} corrupt messages skipped")
    return causes


def mark_untracked(steps: pd.DataFrame, vertices: Vertices) -> pd.DataFrame:
    """``steps`` with ``vertex_tracked`` (1, or 0 where the step's vertex is a teach gap) when
    the map records which vertices visual odometry tracked (maps taught from a log)."""
    if vertices.tracked is None:
        return steps
    tracked = np.asarray(vertices.tracked, dtype=bool)
    return steps.assign(vertex_tracked=tracked[steps["vertex"].to_numpy(dtype=int)].astype(int))


def untracked_figures(steps: pd.DataFrame) -> dict:
    """Where a trial's errors came from teach gaps: the steps at untracked vertices, the maximum
    lateral error at tracked ones, and the vertex of the overall maximum when it is a gap."""
    if "vertex_tracked" not in steps:
        return {}
    gap = steps["vertex_tracked"].to_numpy() == 0
    lat = np.abs(steps["lateral_error_m"].to_numpy(dtype=float))
    finite = np.isfinite(lat)
    good = lat[~gap & finite]
    out = {"steps_at_untracked_vertices": int(gap.sum()),
           "max_lateral_error_tracked_m": float(good.max()) if good.size else float("nan")}
    if finite.any():
        k = int(np.nanargmax(np.where(finite, lat, -1.0)))
        if gap[k]:
            out["max_lateral_error_at_untracked_vertex"] = int(steps["vertex"].iloc[k])
    return out
