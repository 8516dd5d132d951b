"""``vtr export trial`` / ``export map``: the MCAP decodes with mcap-ros2-support (not vtr's
reader), carries every step of the trial with the values of its step table, poses that give back the
table's errors, the landmarks, the recorded images; the message definitions are ROS 2's."""

import json
import os
import shutil
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import corrupt_log
from vtr_cli.commands.export_mcap import EXPORT_MSGDEFS, ExportMcapConfig, export_mcap
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.geometry import planar_errors, yaw_from_quat
from vtr_cli.logs import messages
from vtr_cli.logs.reader import Log
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps


@pytest.fixture(scope="module")
def trial(sim_teach, tmp_path_factory):
    """Trial 1 on a copy of the shared VO-taught map, localized from the simulator's truth (its
    estimate differs from the truth by the scenario's noise) and recorded with --record, named
    relative to the working directory as a user types it."""
    d = tmp_path_factory.mktemp("export")
    shutil.copytree(sim_teach / "map", d / "map")
    here = os.getcwd()
    os.chdir(d)
    try:
        r = repeat(RepeatConfig(map_dir=d / "map", scenario_path=sim_teach / "s.toml", trial=1,
                                localization="truth", record=Path("trial1.mcap")))
    finally:
        os.chdir(here)
    assert r.completed
    return d


def _decode(path):
    """Every message by topic: (log time, decoded message), with mcap-ros2-support alone."""
    out, schemas = defaultdict(list), {}
    with open(path, "rb") as f:
        for schema, channel, message, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out[channel.topic].append((message.log_time, msg))
            schemas[channel.topic] = schema.name
    return out, schemas


def test_exported_trial_carries_every_step(trial, tmp_path):
    d = trial
    res = export_mcap(ExportMcapConfig(d / "map", tmp_path / "t.mcap", 1))
    vmap = load_map(d / "map")
    steps = read_steps(vmap, 1)
    got, schemas = _decode(tmp_path / "t.mcap")
    n = len(steps)
    assert res.steps == n and res.messages == sum(len(v) for v in got.values())
    with open(tmp_path / "t.mcap", "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert meta["vtr_export"] == {"format": "vtr-export-mcap", "version": "1",
                                  "map_id": vmap.info.map_id, "trial": "1"}

    # status and every numeric column, one message per step, in order, the table's values
    assert [s.data for _, s in got["/vtr/localization/status"]] == list(steps["status"])
    for col in ("lateral_error_m", "heading_error_rad", "omega_ff_radps", "omega_cmd_radps",
                "speed_mps", "true_lateral_error_m"):
        values = np.array([x.data for _, x in got[f"/vtr/step/{col}"]])
        np.testing.assert_array_equal(values, steps[col].to_numpy(dtype=float))
        assert schemas[f"/vtr/step/{col}"] == "std_msgs/msg/Float64"
    times = np.array([t for t, _ in got["/vtr/localization/status"]])
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose((times - times[0]) / 1e9, steps["time_s"] - steps["time_s"][0],
                               atol=1e-9)

    # the estimated pose gives back the table's errors against the step's vertex (geometry's
    # own definition), so a sign or frame slip in the export shows; the truth is the table's
    est = got["/vtr/pose/estimated"]
    finite = steps["lateral_error_m"].notna().to_numpy()
    assert len(est) == finite.sum() > 0.9 * n
    v = vmap.vertices
    yaw_v = v.yaw_rad
    for (_, p), (_, row) in zip(est, steps[finite].iterrows(), strict=True):
        q = p.pose.orientation
        i = int(row["vertex"])
        e = planar_errors(p.pose.position.x, p.pose.position.y,
                          float(yaw_from_quat(q.x, q.y, q.z, q.w)), v.x_m[i], v.y_m[i], yaw_v[i])
        assert e.lateral_error_m == pytest.approx(row["lateral_error_m"], abs=1e-9)
        assert e.longitudinal_error_m == pytest.approx(row["longitudinal_error_m"], abs=1e-9)
        assert e.heading_error_rad == pytest.approx(row["heading_error_rad"], abs=1e-9)
    true_xy = np.array([(p.pose.position.x, p.pose.position.y) for _, p in got["/vtr/pose/true"]])
    np.testing.assert_array_equal(true_xy, steps[["true_x_m", "true_y_m"]].to_numpy())
    # /tf carries both robots each step, in the map frame
    frames = {(tr.header.frame_id, tr.child_frame_id) for _, t in got["/tf"] for tr in t.transforms}
    assert frames == {("map", "base_link"), ("map", "base_link_true")}
    assert len(got["/tf"]) == n
    vertex_x = [p.pose.position.x for _, p in got["/vtr/pose/vertex"]]
    np.testing.assert_array_equal(vertex_x, v.x_m[steps["vertex"].to_numpy()])

    # the map: path and vertices, all landmarks, a keyframe cloud per vertex reached
    (_, path), = got["/vtr/map/path"]
    assert schemas["/vtr/map/path"] == "nav_msgs/msg/Path"
    np.testing.assert_array_equal([p.pose.position.x for p in path.poses], v.x_m)
    (_, cloud), = got["/vtr/map/landmarks"]
    total = sum(len(vmap.keyframes[i]) for i in range(len(v)))
    assert cloud.width == total == res.landmarks and len(cloud.data) == 12 * total
    kf = got["/vtr/keyframe/landmarks"]
    assert len(kf) == 1 + np.count_nonzero(np.diff(steps["vertex"].to_numpy()))
    first = int(steps["vertex"].iloc[0])
    xyz = np.frombuffer(bytes(kf[0][1].data), "<f4").reshape(-1, 3)
    T = v.T_map_vertex(first)
    np.testing.assert_allclose(xyz, vmap.keyframes[first].xyz @ T[:3, :3].T + T[:3, 3],
                               atol=1e-5)

    # the images of the --record log, each on its step's time (the last: the pose the last
    # step's command led to)
    log = Log(d / "trial1.mcap")
    grid = set(times.tolist()) | {int(2 * times[-1] - times[-2])}
    image_topics = [t.name for t in log.topics() if t.type == messages.COMPRESSED_IMAGE]
    assert len(image_topics) == 2
    for topic in image_topics:
        assert len(got[topic]) == next(t.count for t in log.topics() if t.name == topic)
        assert {t for t, _ in got[topic]} <= grid
    assert res.images == sum(len(got[t]) for t in image_topics)


def test_export_map_alone_and_bad_arguments(trial, tmp_path):
    p = vtr("export", "map", "--map", trial / "map", "--out", tmp_path / "m.mcap", "--json")
    assert p.returncode == 0, p.stderr
    got, _ = _decode(tmp_path / "m.mcap")
    assert set(got) == {"/vtr/map/path", "/vtr/map/vertices", "/vtr/map/landmarks", "/tf_static"}
    assert json.loads(p.stdout)["landmarks"] > 0
    one_line_error(vtr("export", "map", "--map", trial / "map", "--out", tmp_path / "m.mcap"),
                   1, "exists; pass --force")
    one_line_error(vtr("export", "trial", "--map", trial / "map", "--trial", 7, "--out",
                       tmp_path / "t.mcap"), 1, "no trial 7 (trial 1)")
    assert not (tmp_path / "t.mcap").exists()


def test_export_without_the_trial_log_says_so(trial, tmp_path):
    """The trial's --record log moved away: exported without images, with a warning."""
    d = tmp_path / "moved"
    shutil.copytree(trial / "map", d)
    summary = d / "trials" / "0001" / "summary.json"
    assert json.loads(summary.read_text())["record"] == str(trial / "trial1.mcap")
    shutil.move(trial / "trial1.mcap", tmp_path / "elsewhere.mcap")
    try:
        p = vtr("export", "trial", "--map", d, "--trial", 1, "--out", tmp_path / "t.mcap",
                "--json")
    finally:
        shutil.move(tmp_path / "elsewhere.mcap", trial / "trial1.mcap")
    assert p.returncode == 0 and "exported without images" in p.stderr
    assert json.loads(p.stdout)["images"] == 0


def _summary_file(map_dir):
    return map_dir / "trials" / "0001" / "summary.json"


def test_export_from_elsewhere_takes_the_trial_log_not_a_namesake(trial, sim_teach, tmp_path):
    """The review's finding: the summary named its --record log relative to where repeat ran,
    so an export run from a folder holding another trial1.mcap took that log's images. The
    summary holds the log's absolute path, size and modification time."""
    doc = json.loads(_summary_file(trial / "map").read_text())
    rec = trial / "trial1.mcap"
    assert doc["record"] == str(rec.resolve())
    assert doc["record_size_bytes"] == rec.stat().st_size
    assert doc["record_mtime_ns"] == rec.stat().st_mtime_ns
    (tmp_path / "trial1.mcap").write_bytes((sim_teach / "teach.mcap").read_bytes())
    p = vtr("export", "trial", "--map", trial / "map", "--trial", 1, "--out", "t.mcap", "--json",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["images_from"] == str(rec.resolve())
    assert res["images"] == sum(t.count for t in Log(rec).topics()
                                if t.type == messages.COMPRESSED_IMAGE)


def test_export_refuses_a_log_that_changed_since_the_trial(trial, sim_teach, tmp_path):
    """Another log written over the trial's (size differs), or the same bytes written again
    (modified since): export names the file and what changed, writes nothing, and exports
    without images when asked to."""
    d = tmp_path / "copy"
    shutil.copytree(trial, d)
    summary = _summary_file(d / "map")
    doc = json.loads(summary.read_text())
    doc.pop("sha256")
    rec = d / "trial1.mcap"
    doc["record"] = str(rec)
    summary.write_text(json.dumps(doc))
    shutil.copy(sim_teach / "teach.mcap", rec)
    p = vtr("export", "trial", "--map", d / "map", "--trial", 1, "--out", tmp_path / "t.mcap")
    one_line_error(p, 1, str(rec), "not the log trial 1 recorded",
                   f"{rec.stat().st_size} bytes", f"{doc['record_size_bytes']} bytes",
                   "--no-images")
    assert not (tmp_path / "t.mcap").exists()
    shutil.copy(trial / "trial1.mcap", rec)  # the very bytes, but written since
    os.utime(rec, ns=(rec.stat().st_atime_ns, doc["record_mtime_ns"] + 10**9))
    p = vtr("export", "trial", "--map", d / "map", "--trial", 1, "--out", tmp_path / "t.mcap")
    one_line_error(p, 1, str(rec), "modified", "--no-images")
    p = vtr("export", "trial", "--map", d / "map", "--trial", 1, "--out", tmp_path / "t.mcap",
            "--no-images", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["images"] == 0, p.stderr


def test_corrupt_images_are_left_out_and_counted_or_stop_a_strict_export(trial, tmp_path):
    """Like `convert log`: a corrupt image message of the trial's log is left out, counted, and
    the export finishes degraded (exit 3); with --strict it is a one-line error (exit 1)."""
    d = tmp_path / "copy"
    shutil.copytree(trial / "map", d)
    rec = corrupt_log(tmp_path / "c.mcap")  # 6 pairs, 2 of their 12 images corrupt
    summary = _summary_file(d)
    doc = json.loads(summary.read_text())
    doc.pop("sha256")
    doc.update(record=str(rec), record_size_bytes=rec.stat().st_size,
               record_mtime_ns=rec.stat().st_mtime_ns)
    summary.write_text(json.dumps(doc))
    p = vtr("export", "trial", "--map", d, "--trial", 1, "--out", tmp_path / "t.mcap", "--json")
    assert p.returncode == 3, p.stderr
    res = json.loads(p.stdout)
    assert (res["images"], res["skipped_messages"]) == (10, 2)
    assert "2 corrupt messages skipped" in p.stderr
    one_line_error(vtr("export", "trial", "--map", d, "--trial", 1, "--out",
                       tmp_path / "s.mcap", "--strict"), 1, str(rec), "--strict")
    assert not (tmp_path / "s.mcap").exists()


def test_export_never_writes_over_the_trial_log_it_reads(trial):
    """--out the trial's own --record log with --force (crafted-input review): the export
    replaced the log it took the images from. Refused, the log unchanged."""
    rec = trial / "trial1.mcap"
    before = rec.stat()
    one_line_error(vtr("export", "trial", "--map", trial / "map", "--trial", 1, "--out", rec,
                       "--force"), 1, str(rec), "is the log of trial 1", "another --out")
    after = rec.stat()
    assert (after.st_size, after.st_mtime_ns) == (before.st_size, before.st_mtime_ns)


def test_summary_written_before_the_log_check_still_exports(trial, tmp_path):
    """A summary of before (a relative path, no size or time): read as it was, the path taken
    from the working directory, with a warning that it cannot be checked."""
    d = tmp_path / "old"
    shutil.copytree(trial, d)
    summary = _summary_file(d / "map")
    doc = json.loads(summary.read_text())
    for key in ("sha256", "record_size_bytes", "record_mtime_ns"):
        doc.pop(key)
    doc["record"] = "trial1.mcap"
    summary.write_text(json.dumps(doc))
    p = vtr("export", "trial", "--map", d / "map", "--trial", 1, "--out", "t.mcap", "--json",
            cwd=d)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["images"] > 0
    assert "cannot be checked" in p.stderr and "trial1.mcap" in p.stderr


def test_message_definitions_are_ros2_humbles():
    """Every definition the export writes parses (rosbags) to the fields of ROS 2 Humble's own
    interface of that name, and of each type it depends on."""
    typesys = pytest.importorskip("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    for name, text in {**EXPORT_MSGDEFS, **messages.MSGDEFS}.items():
        parsed = typesys.get_types_from_msg(text.split("=" * 80)[0], name)
        deps = [part.split("\n", 1) for part in text.split("=" * 80 + "\n")[1:]]
        for dep, body in deps:
            dep_name = dep.removeprefix("MSG: ").replace("/", "/msg/", 1)
            parsed |= typesys.get_types_from_msg(body, dep_name)
        for t, (consts, fields) in parsed.items():
            assert fields == list(store.fielddefs[t][1]), t
            assert sorted(consts) == sorted(store.fielddefs[t][0]), t


def test_foxglove_layout_shows_what_the_export_writes(trial, tmp_path):
    """docs/foxglove-layout.json: every panel of the mosaic configured, every topic and plotted
    field one the export writes."""
    from tests.helpers.paths import REPO

    layout = json.loads((REPO / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    assert {p.split("!")[0] for p in panels} >= {"3D", "Plot", "Image"}
    export_mcap(ExportMcapConfig(trial / "map", tmp_path / "t.mcap", 1))
    got, _ = _decode(tmp_path / "t.mcap")
    for pid, cfg in panels.items():
        for path in cfg.get("paths", []):
            topic, field = path["value"].split(".", 1)
            assert topic in got, (pid, topic)
            assert hasattr(got[topic][0][1], field.split(".")[0]), (pid, path["value"])
        for topic in cfg.get("topics", {}):
            assert topic in got, (pid, topic)
        image = cfg.get("imageMode", {}).get("imageTopic")
        if image:
            assert image in got, (pid, image)
