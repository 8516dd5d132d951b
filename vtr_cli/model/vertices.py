"""The taught path: its vertices' poses and the distance travelled to each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from vtr_cli.geometry import (
    heading_rate_per_m,
    pose_from,
    quat_from_matrix,
    yaw_from_quat,
)

# teach cuts a vertex at the first frame vertex_spacing_m (or 3.5 deg) past the last, so two
# vertices lie at most that plus one frame's travel apart: 30 m is a road vehicle at 108 km/h
# logged at 1 Hz. A longer gap no teach makes; the lifted model would step the closed loop
# through it control step by control step (1e7 m: minutes)
MAX_FRAME_TRAVEL_M = 30.0

VERTEX_COLUMNS = (
    "vertex_id", "stamp_ns", "distance_m", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw",
)


@dataclass(frozen=True)
class Vertices:
    """The taught path: vertex ``i`` has pose ``T_map_vertex`` (position + unit quaternion).

    ``distance_m`` is the distance travelled along the teach pass up to the vertex.
    """

    stamp_ns: np.ndarray
    distance_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    qx: np.ndarray
    qy: np.ndarray
    qz: np.ndarray
    qw: np.ndarray
    tracked: np.ndarray | None = None  # teach from a log: False where VO failed (a gap)

    def __len__(self) -> int:
        return int(self.x_m.size)

    @property
    def yaw_rad(self) -> np.ndarray:
        """Vertex yaws (rad)."""
        return yaw_from_quat(self.qx, self.qy, self.qz, self.qw)

    @property
    def curvature_per_m(self) -> np.ndarray:
        """Curvature of the taught path at each vertex (1/m, + = left)."""
        return heading_rate_per_m(self.distance_m, self.yaw_rad)

    @classmethod
    def planar(cls, stamp_ns, distance_m, x_m, y_m, yaw_rad) -> Vertices:
        """Vertices on the ground plane z = 0 from 2D poses."""
        yaw = np.asarray(yaw_rad, dtype=float)
        zeros = np.zeros_like(yaw)
        return cls(
            np.asarray(stamp_ns, dtype=np.int64), np.asarray(distance_m, dtype=float),
            np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float), zeros,
            zeros.copy(), zeros.copy(), np.sin(yaw / 2.0), np.cos(yaw / 2.0),
        )

    @classmethod
    def from_poses(cls, stamp_ns, distance_m, T_map_vertex: list[np.ndarray],
                   tracked=None) -> Vertices:
        """Vertices from 4x4 poses ``T_map_vertex``."""
        q = np.array([quat_from_matrix(T[:3, :3]) for T in T_map_vertex]).reshape(-1, 4)
        p = np.array([T[:3, 3] for T in T_map_vertex]).reshape(-1, 3)
        return cls(np.asarray(stamp_ns, dtype=np.int64), np.asarray(distance_m, dtype=float),
                   p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy(), q[:, 0].copy(),
                   q[:, 1].copy(), q[:, 2].copy(), q[:, 3].copy(),
                   None if tracked is None else np.asarray(tracked, dtype=bool))

    def T_map_vertex(self, i: int) -> np.ndarray:
        """4x4 pose of vertex ``i``."""
        return pose_from((self.x_m[i], self.y_m[i], self.z_m[i]),
                         (self.qx[i], self.qy[i], self.qz[i], self.qw[i]))

    def frame(self) -> pd.DataFrame:
        cols = {"vertex_id": np.arange(len(self)), **{c: getattr(self, c)
                                                       for c in VERTEX_COLUMNS[1:]}}
        if self.tracked is not None:
            cols["tracked"] = self.tracked.astype(int)
        return pd.DataFrame(cols)
