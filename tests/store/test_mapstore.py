import errno
import json
import math
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vtr_cli.errors import MapFormatError, OutputExistsError, VtrError
from vtr_cli.model.vertices import Vertices
from vtr_cli.store.mapstore import (
    MAP_FILE,
    VERTICES_FILE,
    load_map,
    new_map_info,
    staged_map,
    write_map,
)


def make_vertices(n: int = 25) -> Vertices:
    rng = np.random.default_rng(3)
    s = np.cumsum(np.r_[0.0, rng.uniform(0.1, 0.25, n - 1)])
    return Vertices.planar((s * 1e9).astype(np.int64), s, np.cos(s) * s, np.sin(s) * s,
                           rng.uniform(-3, 3, n))


def write(tmp_path, n=25):
    v = make_vertices(n)
    info = new_map_info({"kind": "test"}, v, 0.2, 3.5)
    write_map(tmp_path / "m", info, v)
    return tmp_path / "m", info, v


def test_round_trip_is_exact(tmp_path):
    path, info, v = write(tmp_path)
    m = load_map(path)
    assert m.info == info
    for name in ("stamp_ns", "distance_m", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"):
        np.testing.assert_array_equal(getattr(m.vertices, name), getattr(v, name))


def test_refuses_to_overwrite_without_force(tmp_path):
    path, info, v = write(tmp_path)
    with pytest.raises(OutputExistsError, match="--force"):
        write_map(path, new_map_info({}, v, 0.2, 3.5), v)
    other = new_map_info({}, v, 0.2, 3.5)
    write_map(path, other, v, force=True)
    assert load_map(path).info.map_id == other.map_id
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="not a vtr map"):
        write_map(tmp_path / "notes", other, v, force=True)
    assert (tmp_path / "notes" / "a.txt").read_text() == "mine"


def test_not_a_map_and_missing(tmp_path):
    with pytest.raises(MapFormatError, match="no such map folder"):
        load_map(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MapFormatError, match="not a vtr map"):
        load_map(tmp_path / "empty")


def test_newer_version_is_refused(tmp_path):
    path, _, _ = write(tmp_path)
    doc = json.loads((path / MAP_FILE).read_text())
    doc["version"] = 99
    (path / MAP_FILE).write_text(json.dumps(doc))
    with pytest.raises(MapFormatError, match="version 99 is newer.*upgrade vtr"):
        load_map(path)


@pytest.mark.parametrize("damage", ["truncate", "garble", "delete", "header", "nan", "other-id"])
def test_damaged_vertices_are_refused(tmp_path, damage):
    path, _, _ = write(tmp_path)
    f = path / VERTICES_FILE
    text = f.read_text()
    lines = text.splitlines(keepends=True)
    if damage == "truncate":
        f.write_text("".join(lines[:10]))
    elif damage == "garble":
        f.write_text(text.replace("0.", "x.", 5))
    elif damage == "delete":
        f.unlink()
    elif damage == "header":
        f.write_text("".join(lines[1:]))
    elif damage == "nan":
        parts = lines[5].split(",")
        parts[3] = "nan"
        lines[5] = ",".join(parts)
        f.write_text("".join(lines))
    else:
        f.write_text(text.replace('"map_id": "', '"map_id": "x', 1))
    with pytest.raises(MapFormatError) as err:
        load_map(path)
    assert str(f) in str(err.value) or str(path) in str(err.value)


def test_damaged_map_json(tmp_path):
    path, _, _ = write(tmp_path)
    (path / MAP_FILE).write_text('{"format": "vtr-map", "version": 1, "map_id": ')
    with pytest.raises(MapFormatError, match="damaged"):
        load_map(path)


CAMERA = {"calibration": {"width": 40, "height": 30, "fx_px": 50.0, "fy_px": 50.0,
                          "cx_px": 20.0, "cy_px": 15.0, "baseline_m": 0.12},
          "T_base_camera": np.eye(4).ravel().tolist()}


@pytest.mark.parametrize("field,value,names", [
    ("length_m", "x", "'length_m' is 'x'"),
    ("source", [1], "'source' is [1]"),
    ("num_vertices", "25", "'num_vertices' is '25'"),
    ("num_vertices", True, "'num_vertices' is True"),
    ("vertex_spacing_m", -0.2, "'vertex_spacing_m' is -0.2"),
    ("map_id", None, "'map_id' is None"),
    ("camera", {**CAMERA, "T_base_camera": [1, 2, 3]}, "camera: damaged ('T_base_camera'"),
    ("camera", {**CAMERA, "calibration": {**CAMERA["calibration"], "fx_px": "50"}},
     "camera.calibration: damaged ('fx_px'"),
    # review: width 0 was read, then a log repeat's rectification check divided by it
    ("camera", {**CAMERA, "calibration": {**CAMERA["calibration"], "width": 0}},
     "camera.calibration: damaged ('width' is 0, not a positive integer"),
])
def test_map_json_of_wrong_types_is_refused(tmp_path, field, value, names):
    # issue 16 item 3: well-formed JSON, the right format and version, no checksum (allowed)
    m, _, _ = write(tmp_path)
    doc = json.loads((m / MAP_FILE).read_text())
    doc.pop("sha256")
    doc[field] = value
    (m / MAP_FILE).write_text(json.dumps(doc))
    with pytest.raises(MapFormatError, match=re.escape(names)):
        load_map(m)


def test_a_well_typed_camera_reads(tmp_path):
    m, _, _ = write(tmp_path)
    doc = json.loads((m / MAP_FILE).read_text())
    doc.pop("sha256")
    doc["camera"] = CAMERA
    (m / MAP_FILE).write_text(json.dumps(doc))
    assert load_map(m).info.camera == CAMERA


@pytest.mark.parametrize("code, fix", [(errno.ENOSPC, "free space"),
                                       (errno.EACCES, "permission"),
                                       (errno.EROFS, "read-only")])
def test_a_failed_write_says_what_failed_and_where(tmp_path, code, fix):
    """Review (stop 19): every OSError inside a staged map was 'cannot write the map', whatever
    and wherever it was: the error names the errno, the file and what to do about it."""
    with pytest.raises(MapFormatError) as e:
        with staged_map(tmp_path / "m") as tmp:
            raise OSError(code, os.strerror(code), str(tmp / VERTICES_FILE))
    msg = str(e.value)
    assert errno.errorcode[code] in msg and VERTICES_FILE in msg and fix in msg, msg
    assert msg.startswith(f"{tmp_path / 'm'}: cannot write the map")
    assert not (tmp_path / "m").exists() and not list(tmp_path.glob(".tmp-*"))


def test_a_failed_write_without_a_file_names_the_staged_map(tmp_path):
    """ENOSPC from write() names no file: the error names the folder being written."""
    with pytest.raises(MapFormatError, match=r"ENOSPC .*\.tmp-m-"):
        with staged_map(tmp_path / "m"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_failed_read_during_teach_is_not_called_a_write(tmp_path):
    """An OSError reading the teach log (outside the map) names that file, not the map."""
    log = tmp_path / "teach.mcap"
    with pytest.raises(VtrError) as e:
        with staged_map(tmp_path / "m"):
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(log))
    msg = str(e.value)
    assert "cannot write" not in msg and "EIO" in msg and str(log) in msg, msg


def test_map_json_names_its_sources_by_absolute_paths(sim_teach, tmp_path, monkeypatch):
    """Review (stop 19): ``source.log`` (and ``scenario_file``) were stored as given, relative
    to the folder teach ran in, so a repeat run elsewhere lost the teach log's ground truth.
    conftest's map is taught from ``teach.mcap`` inside its folder."""
    from tests.helpers.scenarios import SMALL_SCENARIO
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.store.mapstore import read_map_info

    log = read_map_info(sim_teach / "map").source["log"]
    assert os.path.isabs(log) and os.path.samefile(log, sim_teach / "teach.mcap"), log
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=Path("m"), scenario_path=Path("s.toml")))
    scenario = read_map_info(tmp_path / "m").source["scenario_file"]
    assert os.path.isabs(scenario) and os.path.samefile(scenario, tmp_path / "s.toml"), scenario


def test_a_vertex_gap_no_teach_makes_is_refused(tmp_path):
    """Issue 14 (review): a crafted map with 1e7 m between two vertices made the lifted model
    step the closed loop through the gap (the band took 9 s, the start response 20 s). Teach
    cuts a vertex at the first frame ``vertex_spacing_m`` (or 3.5 deg) past the last, so two
    vertices lie at most that plus one frame's travel apart (``MAX_FRAME_TRAVEL_M``): a gap
    beyond it is refused at read, naming the file, the vertices and the bound."""
    from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M

    for gap, refused in ((1e7, True), (0.2 + MAX_FRAME_TRAVEL_M + 0.5, True),
                         (0.2 + MAX_FRAME_TRAVEL_M - 0.5, False)):
        s = np.r_[np.arange(10) * 0.2, 1.8 + gap + np.arange(10) * 0.2]
        v = Vertices.planar((np.arange(20) * 1e9).astype(np.int64), s, s, np.zeros(20),
                            np.zeros(20))
        path = tmp_path / f"m{gap:g}"
        write_map(path, new_map_info({"kind": "test"}, v, 0.2, 3.5), v)
        if not refused:
            assert len(load_map(path).vertices) == 20
            continue
        with pytest.raises(MapFormatError) as err:
            load_map(path)
        msg = str(err.value)
        assert str(path / VERTICES_FILE) in msg and "vertices 9 and 10" in msg
        assert f"{0.2 + MAX_FRAME_TRAVEL_M:g} m" in msg


def with_camera(tmp_path, camera):
    """A written map whose map.json holds ``camera`` (no checksum: the format allows none)."""
    m, _, _ = write(tmp_path)
    doc = json.loads((m / MAP_FILE).read_text())
    doc.pop("sha256")
    doc["camera"] = camera
    (m / MAP_FILE).write_text(json.dumps(doc))
    return m


def test_the_disparity_offset_reads_back_and_a_map_without_it_reads_as_zero(tmp_path):
    """Issue 12: teach records the VO's disparity offset; maps taught before it have none,
    and their depths were made at 0 px."""
    assert load_map(with_camera(tmp_path / "a", {**CAMERA, "disparity_offset_px": -0.37})
                    ).info.disparity_offset_px == -0.37
    assert load_map(with_camera(tmp_path / "b", CAMERA)).info.disparity_offset_px == 0.0
    assert load_map(write(tmp_path / "c")[0]).info.disparity_offset_px == 0.0  # no camera


@pytest.mark.parametrize("value, names", [
    ("0.3", "'disparity_offset_px' is '0.3'"), (True, "'disparity_offset_px' is True"),
    (math.nan, "'disparity_offset_px' is nan"),
    # the VO keeps its estimate within MAX_OFFSET_PX (1 px): 5 px is a wrong calibration
    (5.0, "'disparity_offset_px' is 5.0, not a number within +-1 px"),
    (-1.5, "'disparity_offset_px' is -1.5")])
def test_a_crafted_disparity_offset_is_refused_naming_the_file(tmp_path, value, names):
    m = with_camera(tmp_path, {**CAMERA, "disparity_offset_px": value})
    where = f"{m / MAP_FILE}: camera: damaged ("
    with pytest.raises(MapFormatError, match=re.escape(where + names)):
        load_map(m)


@pytest.mark.parametrize("where, value, names", [
    ("keyframes", "0", "'disparity_offset_px' is '0'"),
    ("keyframes", 2.0, "'disparity_offset_px' is 2.0, not a number within +-1 px"),
    ("calibration", "600", "'cx_right_px' is '600'")])
def test_crafted_keyframe_offsets_and_right_principal_points_are_refused(tmp_path, where, value,
                                                                        names):
    """The keys this change adds, checked like the rest: keyframes.disparity_offset_px (the
    offset the stored depths were made at: the VO's bound holds for it too) and
    camera.calibration.cx_right_px, each refused naming map.json."""
    from vtr_cli.model.keyframe import Keyframe

    v = make_vertices(2)
    kf = Keyframe(np.zeros((1, 2), np.float32), np.zeros((1, 32), np.uint8),
                  np.ones((1, 3), np.float32))
    write_map(tmp_path / "m", replace(new_map_info({"kind": "test"}, v, 0.2, 3.5),
                                      camera=CAMERA), v, keyframes=[kf, kf])
    f = tmp_path / "m" / MAP_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    node = doc["keyframes"] if where == "keyframes" else doc["camera"]["calibration"]
    node["disparity_offset_px" if where == "keyframes" else "cx_right_px"] = value
    f.write_text(json.dumps(doc))
    with pytest.raises(MapFormatError, match=re.escape(names)) as err:
        load_map(tmp_path / "m")
    assert str(f) in str(err.value)
