"""`vtr info`: the calibration's sources as the user gave them (issue 28: with --baseline the
output still named the CameraInfo as where the baseline came from)."""

import json

from tests.helpers.cli import vtr
from tests.helpers.logs import write_log


def _stereo_line(p) -> str:
    assert p.returncode == 0, p.stderr
    return next(ln for ln in p.stdout.splitlines() if ln.strip().startswith("fx "))


def test_a_baseline_option_is_named_as_the_baseline_s_source(tmp_path):
    log = write_log(tmp_path / "a.mcap", baseline=0.12)
    line = _stereo_line(vtr("info", log, "--baseline", 0.5))
    topics = "/camera_info"  # the CameraInfo topic(s) the intrinsics came from
    # the intrinsics still come from the CameraInfo; the baseline from the option alone
    assert "baseline 0.5000 m, from --baseline" in line, line
    assert topics in line and line.index(topics) < line.index("baseline"), line
    doc = json.loads(vtr("info", log, "--baseline", 0.5, "--json").stdout)["stereo"]
    assert (doc["baseline_m"], doc["baseline_source"]) == (0.5, "--baseline")
    assert topics in doc["source"]


def test_without_the_option_the_baseline_comes_from_the_camera_info(tmp_path):
    log = write_log(tmp_path / "a.mcap", baseline=0.12)
    line = _stereo_line(vtr("info", log))
    assert "baseline 0.1200 m, from /stereo/" in line, line
    doc = json.loads(vtr("info", log, "--json").stdout)["stereo"]
    assert doc["baseline_source"] == doc["source"]
