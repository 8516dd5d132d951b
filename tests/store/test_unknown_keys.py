"""An unknown key in a file vtr reads is refused, naming the file, the key and the nearest known
key (team rule; issue 15's left-alone defect: map.json's reader ignored keys it did not know, so a
misspelt key read as if it were absent). Within a format version a key vtr does not know was
never written by any vtr; a newer version is refused as written by a newer vtr first."""

import json
import re
import shutil

import numpy as np
import pytest

from tests.helpers.docs import NAME, documented, summary_records
from vtr_cli.errors import IlcMemoryError, MapFormatError, ScenarioError
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.store.experiences import (
    EXPERIENCES_DIR,
    INDEX_FILE,
    TRIAL_FILE,
    NewExperience,
    recover_experiences,
    update_experiences,
)
from vtr_cli.store.keyframes import DESCRIPTION_FIELDS, block_name
from vtr_cli.store.mapstore import (
    CALIBRATION_FIELDS,
    CALIBRATION_OPTIONAL,
    CAMERA_FIELDS,
    CAMERA_OPTIONAL,
    GRAVITY_FIELDS,
    LOG_IDENTITY_FIELDS,
    MAP_FILE,
    MAP_VERSION,
    RECORDED_BY_FIELDS,
    SOURCE_FIELDS,
    load_map,
)
from vtr_cli.store.table import _sha256, dump_json
from vtr_cli.store.trials import (
    SUMMARY_FIELDS,
    SUMMARY_FIGURES,
    SUMMARY_OPTIONAL,
    read_memory,
    read_steps,
    read_summary,
    trial_dir,
)
from vtr_cli.tuning import read_tuning, write_tuning


def unknown(key: str, near: str) -> str:
    return re.escape(f"unknown key '{key}' (did you mean '{near}'?)")


def edit_json(f, edit) -> None:
    """Rewrite a JSON document with ``edit`` applied and its checksum made anew (a crafted
    document has a valid one)."""
    doc = json.loads(f.read_text())
    doc.pop("sha256", None)
    edit(doc)
    f.write_text(dump_json(doc))


def edit_header(f, edit) -> None:
    """Rewrite a header-line table's header (the body, and so its checksum, unchanged)."""
    first, _, body = f.read_text().partition("\n")
    meta = json.loads(first[2:])
    edit(meta)
    f.write_text("# " + json.dumps(meta) + "\n" + body)


def add_column(f, name: str, header: bool) -> None:
    """Add a column to a table, its checksum (header line, or the sidecar's) made anew."""
    text = f.read_text()
    first, body = text.partition("\n")[::2] if header else ("", text)
    lines = body.splitlines()
    body = "\n".join([lines[0] + f",{name}"] + [ln + ",0" for ln in lines[1:]]) + "\n"
    if header:
        meta = json.loads(first[2:])
        meta["sha256"] = _sha256(body)
        f.write_text("# " + json.dumps(meta) + "\n" + body)
    else:
        f.write_text(body)
        edit_json(f.with_name(f.stem + ".meta.json"), lambda d: d.update(csv_sha256=_sha256(body)))


def edit_block(f, **arrays) -> None:
    """Rewrite an .npz block with ``arrays`` set (added or replaced)."""
    with np.load(f) as z:
        data = {k: z[k] for k in z.files}
    data.update(arrays)
    with open(f, "wb") as fh:
        np.savez(fh, **data)


@pytest.fixture
def log_map(sim_teach, tmp_path):
    """A copy of the VO-taught map (camera, gravity, keyframes)."""
    return shutil.copytree(sim_teach / "map", tmp_path / "map")


@pytest.fixture(scope="module")
def trial_map(sim_trial, tmp_path_factory):
    """A simulator map with trial 1 and a tuning.json (not to be edited: tests copy it)."""
    m = shutil.copytree(sim_trial / "map", tmp_path_factory.mktemp("trial-map") / "map")
    write_tuning(m, {"law": "p", "lookahead": 3})
    return m


@pytest.mark.parametrize("edit, key, near", [
    (lambda d: d.update(lenght_m=1.0), "lenght_m", "length_m"),
    (lambda d: d["source"].update(odometri="x"), "source.odometri", "odometry"),
    (lambda d: d["source"]["gravity"].update(tilt=1.0), "source.gravity.tilt", "tilt_deg"),
    (lambda d: d["camera"].update(extrinsic_sorce="x"), "extrinsic_sorce", "extrinsic_source"),
    (lambda d: d["camera"]["calibration"].update(fx=1.0), "fx", "fx_px"),
    (lambda d: d["keyframes"].update(block_sise=64), "block_sise", "block_size"),
    (lambda d: d["source"]["recorded_by"].update(scenario_sha265="x"),
     "source.recorded_by.scenario_sha265", "scenario_sha256"),
    (lambda d: d["source"]["recorded_by"].update(time_of_day=11), "source.recorded_by.time_of_day",
     "time_of_day_h"),
])
def test_a_misspelt_key_in_map_json_is_refused(log_map, edit, key, near):
    edit_json(log_map / MAP_FILE, edit)
    with pytest.raises(MapFormatError, match=unknown(key, near)) as err:
        load_map(log_map)
    assert str(err.value).startswith(str(log_map / MAP_FILE)) and "\n" not in str(err.value)


@pytest.mark.parametrize("key, value, says", [
    ("trial", 1, "a string of an integer"),  # MCAP metadata holds strings: teach copies them
    ("trial", "1.5", "a string of an integer"),
    ("stamp_origin_ns", "--5", "a string of an integer"),
    ("time_of_day_h", "nan", "a string of a number"),
    ("pass", "teech", "'teach' or 'repeat'"),
    ("scenario_sha256", "ABC", "64 hexadecimal digits"),
    ("robot", "[1, 2]", "a string of a JSON object"),
    # nested past the JSON parser's recursion limit: RecursionError, a traceback, before review 5
    ("robot", "[" * 100_000, "a string of a JSON object"),
    ("scenario", None, "a string"),
])
def test_a_wrongly_typed_recorded_by_value_is_refused(log_map, key, value, says):
    """map.json source.recorded_by (teach's copy of the log's vtr_sim record) was any object:
    its values are checked as `vtr sim record` writes them."""
    f = log_map / MAP_FILE
    assert key in json.loads(f.read_text())["source"]["recorded_by"]  # the edit replaces one
    edit_json(f, lambda d: d["source"]["recorded_by"].update({key: value}))
    with pytest.raises(MapFormatError, match=re.escape(f"'source.recorded_by.{key}' is ")) as e:
        load_map(log_map)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_a_map_json_nested_past_the_parser_is_refused_as_damaged(log_map):
    """A crafted map.json nested deeper than json's recursion limit is a damaged file naming
    it (review 5: RecursionError escaped read_json, a traceback)."""
    f = log_map / MAP_FILE
    f.write_text('{"format": ' + "[" * 100_000)
    with pytest.raises(MapFormatError, match="damaged") as e:
        load_map(log_map)
    assert str(e.value).startswith(str(f)) and "\n" not in str(e.value)


def test_a_newer_map_version_is_refused_as_such_before_its_keys(log_map):
    f = log_map / MAP_FILE
    good = f.read_text()
    edit_json(f, lambda d: d.update(version=MAP_VERSION + 1, lenght_m=1.0))
    with pytest.raises(MapFormatError, match=f"version {MAP_VERSION + 1} is newer.*written by"):
        load_map(log_map)
    f.write_text(good)
    edit_json(f, lambda d: d["keyframes"].update(version=3, block_sise=64))
    with pytest.raises(MapFormatError, match="version 3 is newer.*written by a newer vtr"):
        load_map(log_map)


def test_a_misspelt_key_in_the_vertex_table_is_refused(log_map):
    f = log_map / "vertices.csv"
    edit_header(f, lambda m: m.update(rowz=1))
    with pytest.raises(MapFormatError, match=unknown("rowz", "rows")):
        load_map(log_map)


def test_an_unknown_vertex_column_is_refused(log_map):
    add_column(log_map / "vertices.csv", "trackd", header=True)
    with pytest.raises(MapFormatError, match="vertices.csv: unknown column 'trackd' "
                       r"\(did you mean 'tracked'\?\)"):
        load_map(log_map)


def test_an_unknown_member_of_a_keyframe_block_is_refused(log_map):
    f = log_map / "keyframes" / block_name(0)
    with np.load(f) as z:
        copy = z["uv"]
    edit_block(f, uvv=copy)
    with pytest.raises(MapFormatError, match=re.escape(f"{f}: unknown array 'uvv' (did you "
                                                       "mean 'uv'?)")):
        load_map(log_map).keyframes[0]


def test_a_newer_keyframe_block_is_refused_as_written_by_a_newer_vtr(log_map):
    f = log_map / "keyframes" / block_name(0)
    edit_block(f, version=np.array(3))
    with pytest.raises(MapFormatError, match="version 3.*written by a newer vtr"):
        load_map(log_map).keyframes[0]


@pytest.fixture
def trials(trial_map, tmp_path):
    return load_map(shutil.copytree(trial_map, tmp_path / "m"))


@pytest.mark.parametrize("edit, key, near", [
    # a figure's unit suffix let any *_m key through
    (lambda d: d.update(max_lateral_eror_m=0.1), "max_lateral_eror_m", "max_lateral_error_m"),
    (lambda d: d["controller"].update(gama1=1.0), "controller.gama1", "gamma1"),
    (lambda d: d["ilc_params"].update(lookahed=3), "ilc_params.lookahed", "lookahead"),
])
def test_a_misspelt_key_in_a_summary_is_refused(trials, edit, key, near):
    edit_json(trial_dir(trials, 1) / "summary.json", edit)
    with pytest.raises(MapFormatError, match=unknown(key, near)):
        read_summary(trials, 1)


def test_misspelt_keys_and_columns_of_the_memory_and_steps_are_refused(trials):
    d = trial_dir(trials, 1)
    good = {p.name: p.read_bytes() for p in d.iterdir()}
    cases = [
        (lambda: edit_header(d / "memory.csv", lambda m: m.update(lawe="p")), read_memory,
         IlcMemoryError, unknown("lawe", "law")),
        (lambda: edit_header(d / "memory.csv", lambda m: m["params"].update(gamma_uu=1.0)),
         read_memory, IlcMemoryError, unknown("params.gamma_uu", "gamma_u")),
        (lambda: add_column(d / "memory.csv", "speed_mpss", header=True), read_memory,
         IlcMemoryError, "unknown column 'speed_mpss'"),
        (lambda: edit_json(d / "steps.meta.json", lambda m: m.update(tabel="x")), read_steps,
         MapFormatError, unknown("tabel", "table")),
        (lambda: add_column(d / "steps.csv", "inlier", header=False), read_steps,
         MapFormatError, r"unknown column 'inlier' \(did you mean 'inliers'\?\)"),
    ]
    for craft, read, error, message in cases:
        craft()
        with pytest.raises(error, match=message):
            read(trials, 1)
        for name, data in good.items():
            (d / name).write_bytes(data)
        read(trials, 1)  # restored: reads


def test_a_misspelt_key_in_tuning_json_is_refused(trials):
    f = trials.path / "tuning.json"
    edit_json(f, lambda d: d.update(ilcc={}))
    with pytest.raises(ScenarioError, match=unknown("ilcc", "ilc")):
        read_tuning(trials.path)


def keyframe(seed: int, n: int = 30) -> Keyframe:
    rng = np.random.default_rng(seed)
    return Keyframe(rng.uniform(0, 300, (n, 2)).astype(np.float32),
                    rng.integers(0, 256, (n, 32), dtype=np.uint8),
                    rng.uniform(-5, 5, (n, 3)).astype(np.float32))


@pytest.fixture
def with_experiences(log_map):
    vmap = load_map(log_map)
    vmap.upgrade()
    update_experiences(vmap.experiences, 1, [NewExperience(3, keyframe(0), np.eye(4))], {}, 4)
    return log_map


@pytest.mark.parametrize("edit, key, near", [
    (lambda d: d.update(next_idd=5), "next_idd", "next_id"),
    (lambda d: d["experiences"][0].update(vertx=3), "vertx", "vertex"),
])
def test_a_misspelt_key_in_the_experience_index_is_refused(with_experiences, edit, key, near):
    edit_json(with_experiences / EXPERIENCES_DIR / INDEX_FILE, edit)
    with pytest.raises(MapFormatError, match=unknown(key, near)):
        len(load_map(with_experiences).experiences)


def test_an_unknown_member_of_an_experience_block_is_refused(with_experiences):
    f = with_experiences / EXPERIENCES_DIR / block_name(0)
    with np.load(f) as z:
        copy = z["T_vertex_keyframe"]
    edit_block(f, T_vertex_keyframes=copy)
    store = load_map(with_experiences).experiences
    with pytest.raises(MapFormatError, match=re.escape("unknown array 'T_vertex_keyframes' "
                                                       "(did you mean 'T_vertex_keyframe'?)")):
        store.keyframe(0)


def test_a_newer_experience_block_is_refused_as_written_by_a_newer_vtr(with_experiences):
    f = with_experiences / EXPERIENCES_DIR / block_name(0)
    edit_block(f, version=np.array(2))
    with pytest.raises(MapFormatError, match="version 2.*written by a newer vtr"):
        load_map(with_experiences).experiences.keyframe(0)


def test_a_staged_set_whose_trial_json_has_an_unknown_key_is_refused(with_experiences):
    staged = with_experiences / f".tmp-{EXPERIENCES_DIR}-999999999-abcdefgh"
    shutil.copytree(with_experiences / EXPERIENCES_DIR, staged)
    edit_json(staged / TRIAL_FILE, lambda d: d.update(set_idd="x"))
    with pytest.raises(MapFormatError, match=unknown("set_idd", "set_id")):
        recover_experiences(with_experiences, lambda: (1, "x"))


def test_the_documented_keys_are_the_readers_known_keys():
    """docs/FORMAT.md's keys (tests/test_docs.py: exactly those the writers produce) are what
    the readers know: none documented is refused, none known is undocumented."""
    from vtr_cli.model.vertices import VERTEX_COLUMNS
    from vtr_cli.store.mapstore import MAP_FIELDS, MAP_OPTIONAL, VERTEX_OPTIONAL
    from vtr_cli.store.trials import (
        MEMORY_COLUMNS,
        MEMORY_OPTIONAL_COLUMNS,
        STEP_COLUMNS,
        STEP_OPTIONAL_COLUMNS,
        STEPS_META,
    )
    from vtr_cli.tuning import TUNING_FIELDS

    identity = {"format", "version", "sha256"}
    rows = documented("map.json")
    assert set(rows) - identity == {*MAP_FIELDS, *MAP_OPTIONAL}
    for key, known in (("source", {**SOURCE_FIELDS, **GRAVITY_FIELDS, **RECORDED_BY_FIELDS,
                                   **LOG_IDENTITY_FIELDS}),
                       ("camera", {**CAMERA_FIELDS, **CAMERA_OPTIONAL, **CALIBRATION_FIELDS,
                                   **CALIBRATION_OPTIONAL}),
                       ("keyframes", DESCRIPTION_FIELDS)):
        assert set(known) - identity <= set(NAME.findall(rows[key])), key
    summary = documented("trials/NNNN/summary.json")
    assert set(summary) - identity == {*SUMMARY_FIELDS, *SUMMARY_OPTIONAL, *SUMMARY_FIGURES}
    for key, fields in summary_records().items():
        assert set(NAME.findall(summary[key])) == set(fields), key
    assert set(documented("trials/NNNN/steps.meta.json")) - identity == set(STEPS_META)
    assert set(documented("tuning.json")) - identity == set(TUNING_FIELDS)
    for title, known in (("vertices.csv", (*VERTEX_COLUMNS, *VERTEX_OPTIONAL)),
                         ("trials/NNNN/steps.csv", (*STEP_COLUMNS, *STEP_OPTIONAL_COLUMNS)),
                         ("trials/NNNN/memory.csv", (*MEMORY_COLUMNS, *MEMORY_OPTIONAL_COLUMNS))):
        assert set(documented(title)) == set(known), title
