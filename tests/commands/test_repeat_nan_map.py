"""A map whose keyframe block holds NaN landmarks (right dtype and shape) is refused in one
line by repeat, not localized against (issue 26, defect 6)."""

import shutil

import numpy as np

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.paths import SAMPLE, shared
from vtr_cli.store.keyframes import block_name


def _nan_landmarks(m):
    """Every fourth landmark of the first block NaN, as the issue's crafted map."""
    f = m / "keyframes" / block_name(0)
    with np.load(f) as z:
        data = {k: z[k] for k in z.files}
    data["xyz"][::4] = np.nan
    with open(f, "wb") as fh:
        np.savez(fh, **data)
    return f


def test_repeat_on_a_map_with_nan_landmarks_is_one_line(sample_teach, tmp_path):
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    f = _nan_landmarks(m)
    p = vtr("repeat", SAMPLE / "exp1-repeat.mcap", "--map", m, "--trial", 1)
    one_line_error(p, 1, str(f), "xyz (row 0) is not finite")
    assert not (m / "trials" / "0001").exists()  # nothing learned from it


def test_repeat_on_a_kitti_map_with_nan_landmarks_is_one_line(kitti_even_map, tmp_path):
    from vtr_cli.commands.convert import ConvertConfig, convert

    log = tmp_path / "odd.mcap"
    convert(ConvertConfig("kitti", shared("kitti-straight"), log, first=1, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "m")
    f = _nan_landmarks(m)
    p = vtr("repeat", log, "--map", m, "--trial", 1)
    one_line_error(p, 1, str(f), "xyz (row 0) is not finite")
