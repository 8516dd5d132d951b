"""Synthetic landmarks seen by a camera of known motion, and a map of keyframes made of them."""

from dataclasses import replace

import numpy as np

from vtr_cli.geometry import invert
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.store.mapstore import load_map
from vtr_cli.vision.features import StereoPoints

CAL = StereoCalibration(640, 480, 500.0, 500.0, 320.0, 240.0, 0.12, "test")
K = np.array([[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])
RNG = np.random.default_rng(0)
WORLD = np.column_stack([RNG.uniform(-6, 6, 600), RNG.uniform(-2, 2, 600),
                         RNG.uniform(4, 25, 600)])


# every landmark has a twin: the same descriptor, elsewhere in the image (a repeated texture).
# A global ratio test (best vs second best) refuses both; only a search near the landmark's
# projection tells them apart.
BASE = RNG.integers(0, 256, (300, 32), dtype=np.uint8)
DESC = np.concatenate([BASE, BASE])
SINGLES = np.arange(len(WORLD)) < 300  # one of each pair: no twins


def T_world_cam(k: int, step_m: float = 0.5) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = k * step_m  # forward along the optical axis
    return T


def frame(T_wc: np.ndarray, keep=None, offset_px: float = 0.0) -> StereoPoints:
    """The landmarks the camera at ``T_wc`` sees, as stereo points (exact, no noise), their
    depths measured from a disparity ``offset_px`` short of the true one (a rig whose
    calibration puts the right principal point that far off)."""
    cam = WORLD @ invert(T_wc)[:3, :3].T + invert(T_wc)[:3, 3]
    uvw = cam @ K.T
    uv = uvw[:, :2] / uvw[:, 2:]
    ok = (cam[:, 2] > 1) & (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
    ok &= np.tile(ok[:300] & ok[300:], 2)  # a landmark is seen with its twin or not at all
    idx = np.flatnonzero(ok if keep is None else ok & keep)
    n = idx.size
    fb = CAL.fx_px * CAL.baseline_m
    xyz = cam[idx] * (fb / cam[idx, 2:]) / (fb / cam[idx, 2:] - offset_px)
    return StereoPoints(uv[idx].astype(np.float32), DESC[idx], xyz, np.zeros(n, np.uint8),
                        np.full(n, 31, np.float32), np.ones(n, np.float32))


def synthetic_map(tmp_path):
    """A two-vertex map whose first keyframe holds test_vo's synthetic landmarks (no twins),
    seen from the camera at the origin; the camera looks along base_link x (teach's default)."""
    from vtr_cli.commands.teach import DEFAULT_T_BASE_CAMERA
    from vtr_cli.model.keyframe import Keyframe
    from vtr_cli.model.vertices import Vertices
    from vtr_cli.store.mapstore import new_map_info, write_map

    p = frame(T_world_cam(0), SINGLES)
    xyz = p.xyz @ DEFAULT_T_BASE_CAMERA[:3, :3].T + DEFAULT_T_BASE_CAMERA[:3, 3]
    T1 = np.eye(4)
    T1[0, 3] = 0.2
    v = Vertices.from_poses([1, 2], [0.0, 0.2], [np.eye(4), T1])
    write_map(tmp_path / "m", new_map_info({"kind": "test"}, v, 0.2, 3.5), v,
              keyframes=[Keyframe.from_points(p, xyz), Keyframe.from_points(p, xyz)])
    return load_map(tmp_path / "m"), DEFAULT_T_BASE_CAMERA


def in_other_light(pts, share: float):
    """``pts`` with the descriptors of the first ``share`` of the features inverted."""
    desc = pts.desc.copy()
    n = round(share * len(pts))
    desc[:n] = np.bitwise_not(desc[:n])
    return replace(pts, desc=desc)
