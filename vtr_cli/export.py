"""``vtr export path``: a map's vertex poses in the trajectory formats of evo and KITTI.

- ``tum``: one line per vertex, ``stamp_s tx ty tz qx qy qz qw``;
- ``kitti``: one line per vertex, the 3x4 pose matrix row-major (no stamps: KITTI keeps them in
  a separate ``times.txt``, written beside the file as ``<name>.times.txt``).

``--frame base_link`` gives base_link in the map frame (the first teach pose); ``--frame camera``
the left camera's poses relative to its first pose, as KITTI's ``poses.txt`` does (needs a map
taught from a log, which records the extrinsic).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtr_cli.errors import OutputExistsError, VtrError
from vtr_cli.geometry import quat_from_matrix
from vtr_cli.store.atomic import atomic_write_text
from vtr_cli.store.mapstore import load_map


@dataclass(frozen=True)
class ExportConfig:
    map_dir: Path
    fmt: str
    frame: str
    out: Path
    force: bool = False


@dataclass(frozen=True)
class ExportResult:
    out: str
    poses: int
    format: str
    frame: str

    def to_dict(self) -> dict:
        return asdict(self)


def export_path(cfg: ExportConfig) -> ExportResult:
    vmap = load_map(cfg.map_dir)
    out = Path(cfg.out)
    times = out.with_name(out.stem + ".times.txt")
    targets = [out] + ([times] if cfg.fmt == "kitti" else [])
    for t in targets:
        if t.exists() and not cfg.force:
            raise OutputExistsError(f"{t}: exists; pass --force to overwrite it")
    v = vmap.vertices
    poses = [v.T_map_vertex(i) for i in range(len(v))]
    if cfg.frame == "camera":
        cam = vmap.info.camera
        if not cam:
            raise VtrError(f"{cfg.map_dir}: map has no camera extrinsic (taught in the "
                           "simulator); use --frame base_link")
        T_bc = np.asarray(cam["T_base_camera"], dtype=float).reshape(4, 4)
        cams = [T @ T_bc for T in poses]
        first_inv = np.linalg.inv(cams[0])
        poses = [first_inv @ T for T in cams]
    stamps_s = v.stamp_ns / 1e9
    if cfg.fmt == "tum":
        lines = [f"{t:.9f} " + " ".join(f"{x:.9g}" for x in
                                        (*T[:3, 3], *quat_from_matrix(T[:3, :3])))
                 for t, T in zip(stamps_s, poses, strict=True)]
    else:
        lines = [" ".join(f"{x:.9e}" for x in T[:3, :].ravel()) for T in poses]
        atomic_write_text(times, "".join(f"{t:.9f}\n" for t in stamps_s))
    atomic_write_text(out, "\n".join(lines) + "\n")
    return ExportResult(str(out), len(poses), cfg.fmt, cfg.frame)
