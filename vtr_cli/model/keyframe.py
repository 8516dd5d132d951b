"""A keyframe: one vertex's (or one experience's) features, descriptors and 3D landmarks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

V1_SIZE_PX = 31.0  # ORB's patch size: what a version-1 keyframe's features were described at
# the arrays of a keyframe: dtype and width (0: one value a feature)
FEATURE_ARRAYS = {"uv": (np.float32, 2), "desc": (np.uint8, 32), "xyz": (np.float32, 3),
                  "level": (np.uint8, 0), "size": (np.float32, 0), "response": (np.float32, 0)}


@dataclass(frozen=True)
class Keyframe:
    """One vertex's features: pixel positions in the left image (px), descriptors, landmarks (m),
    ORB pyramid levels, keypoint sizes (px) and corner responses (the last three optional:
    level 0, size 31 px, response 0 when not given)."""

    uv: np.ndarray  # N x 2 float32
    desc: np.ndarray  # N x 32 uint8
    xyz: np.ndarray  # N x 3 float32, in the vertex (base_link) frame
    level: np.ndarray = field(default=None)  # N uint8
    size: np.ndarray = field(default=None)  # N float32, px
    response: np.ndarray = field(default=None)  # N float32

    def __post_init__(self) -> None:
        n = len(self)
        for name, default in (("level", 0), ("size", V1_SIZE_PX), ("response", 0.0)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(n, default, FEATURE_ARRAYS[name][0]))

    @staticmethod
    def from_points(points, xyz_vertex: np.ndarray) -> Keyframe:
        """A keyframe from a frame's StereoPoints and their landmarks in the vertex frame."""
        return Keyframe(points.uv, points.desc, xyz_vertex.astype(np.float32), points.level,
                        points.size, points.response)

    def __len__(self) -> int:
        return int(self.uv.shape[0])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Keyframe) and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in FEATURE_ARRAYS)

    __hash__ = None  # type: ignore[assignment]
