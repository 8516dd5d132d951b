"""``vtr convert kitti`` on an odometry sequence: the calibration ``--calib`` gives is the one
used (it was silently ignored for this layout), and KITTI's own folder names are read."""

import pytest

from tests.helpers.kitti import P0, odometry
from vtr_cli.commands.convert import ConvertConfig, convert

FX = 718.856  # KITTI 05's P0 focal length [px]


def test_calib_replaces_the_sequence_s_calib_txt(tmp_path):
    """A calib.txt of a 0.25 m baseline given with --calib over the folder's 0.537 m one."""
    seq = odometry(tmp_path / "seq")
    own = convert(ConvertConfig("kitti", seq, tmp_path / "own.mcap"))
    other = tmp_path / "calib-0.25.txt"
    p1 = f"{FX:e} 0 6.071928e+02 {-FX * 0.25:e} 0 {FX:e} 1.852157e+02 0 0 0 1 0"
    other.write_text(f"P0: {P0}\nP1: {p1}\nP2: {P0}\nP3: {p1}\n")
    given = convert(ConvertConfig("kitti", seq, tmp_path / "given.mcap", calib=other))
    assert own.baseline_m == pytest.approx(0.537, abs=1e-3)  # the folder's: KITTI 05's rig
    assert given.baseline_m == pytest.approx(0.25, rel=1e-6)


def test_kitti_s_own_image_0_image_1_layout_converts_with_its_poses(tmp_path):
    """KITTI's download names the folders image_0/ and image_1/ (the docs say so)."""
    seq = odometry(tmp_path / "seq")
    res = convert(ConvertConfig("kitti", seq, tmp_path / "k.mcap"))
    assert res.pairs == len(list((seq / "image_0").iterdir())) == res.ground_truth_poses
