"""``vtr convert kitti|euroc``: dataset folders to ROS 2 MCAP stereo logs.

- KITTI odometry (``image_l/`` + ``image_r/`` or ``image_0/`` + ``image_1/``, ``calib.txt``,
  optional ``times.txt`` and ``poses.txt``): rectified images on ``/stereo/{left,right}/image_rect``
  with CameraInfo from the projection matrices, ground truth on ``/ground_truth/pose``.
- KITTI raw drives (``..._sync/`` or ``..._extract/`` with ``image_00/``, ``image_01/``):
  ``vtr_cli.datasets.kitti_raw``.

The conversions are in ``vtr_cli.datasets`` (``kitti``, ``kitti_raw``, ``euroc``).
- EuRoC (``cam0/``, ``cam1/`` with ``data.csv`` and ``sensor.yaml``, optionally below ``mav0/``):
  raw images on ``/cam0/image_raw`` and ``/cam1/image_raw`` with CameraInfo holding K, D and the
  stereo rectification R, P, so readers rectify them; ``/tf_static`` from ``T_BS``.

Ground-truth poses are of ``base_link`` in ``world`` (REP 103 axes). For KITTI ``base_link`` is at
the left camera with x along its optical axis; for EuRoC it is the body frame.
"""

from __future__ import annotations

from pathlib import Path

from vtr_cli.datasets.common import ConvertConfig, ConvertResult
from vtr_cli.datasets.euroc import convert_euroc
from vtr_cli.datasets.kitti import convert_kitti
from vtr_cli.errors import LogError


def convert(cfg: ConvertConfig) -> ConvertResult:
    """Convert a dataset folder to a log."""
    if not Path(cfg.source).is_dir():
        raise LogError(f"{cfg.source}: no such dataset folder")
    return {"kitti": convert_kitti, "euroc": convert_euroc}[cfg.kind](cfg)
