"""The map's experiences (issue 15): stored, bounded, dropped by use, crash-safe, validated."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.store import keyframe
from vtr_cli.errors import MapFormatError
from vtr_cli.store import experiences as ex
from vtr_cli.store.experiences import (
    EXPERIENCES_DIR,
    INDEX_FILE,
    TRIAL_FILE,
    NewExperience,
    update_experiences,
)
from vtr_cli.store.keyframes import block_name
from vtr_cli.store.mapstore import MAP_FILE, MAP_VERSION, load_map
from vtr_cli.store.table import dump_json


@pytest.fixture
def vmap_dir(sim_teach, tmp_path, monkeypatch):
    """A copy of the shared VO-taught map (42 vertices, with keyframes), its experiences in
    blocks of 16 vertices (so that it has several)."""
    monkeypatch.setattr(ex, "BLOCK_SIZE", 16)
    return shutil.copytree(sim_teach / "map", tmp_path / "map")


def pose(dx: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = dx
    return T


def add(vmap_dir, trial, new, matched=None, n=4):
    vmap = load_map(vmap_dir)
    if new:
        vmap.upgrade()
    return update_experiences(vmap.experiences, trial, new, matched or {}, n)


def test_experiences_round_trip_with_their_pose_and_bytes(vmap_dir):
    kfs = {3: keyframe(1, 40), 30: keyframe(2, 60)}  # in two blocks
    up = add(vmap_dir, 1, [NewExperience(v, k, pose(0.1 * v)) for v, k in kfs.items()])
    assert (up.added, up.dropped, up.total) == (2, 0, 2)
    # 61 B a feature (uv 8, descriptor 32, xyz 12, level 1, size 4, response 4) + the pose
    assert up.bytes == (40 + 60) * 61 + 2 * 128
    vmap = load_map(vmap_dir)
    assert vmap.version == MAP_VERSION
    store = vmap.experiences
    for v, k in kfs.items():
        (e,) = store.at(v)
        assert e.trial == 1 and e.features == len(k)
        assert store.keyframe(e.id) == k
        np.testing.assert_array_equal(store.pose(e.id), pose(0.1 * v))
    assert sorted(p.name for p in (vmap_dir / EXPERIENCES_DIR).iterdir()) == \
        [block_name(0), block_name(1), INDEX_FILE, TRIAL_FILE]


def test_a_vertex_keeps_the_newest_and_the_most_recently_matched(vmap_dir):
    first = [NewExperience(5, keyframe(t), pose(0.0)) for t in range(2)]
    add(vmap_dir, 1, first[:1], n=2)
    add(vmap_dir, 2, first[1:], n=2)
    ids = [e.id for e in load_map(vmap_dir).experiences.at(5)]
    # trial 3: the older one localized frames, the newer did not; a new view comes: the one
    # never matched since trial 2 goes, the one matched in trial 3 and the new one stay
    up = add(vmap_dir, 3, [NewExperience(5, keyframe(9), pose(0.0))], {ids[0]: 7}, n=2)
    assert (up.added, up.dropped, up.total) == (1, 1, 2)
    kept = load_map(vmap_dir).experiences.at(5)
    assert [e.id for e in kept] == [ids[0], ids[1] + 1]
    assert kept[0].matched_frames == 7 and kept[0].last_matched_trial == 3
    assert load_map(vmap_dir).experiences.keyframe(kept[1].id) == keyframe(9)


def test_counts_alone_rewrite_only_the_index(vmap_dir):
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    block = vmap_dir / EXPERIENCES_DIR / block_name(0)
    before = block.stat().st_mtime_ns, block.stat().st_ino
    (e,) = load_map(vmap_dir).experiences.at(5)
    add(vmap_dir, 2, [], {e.id: 3})
    assert (block.stat().st_mtime_ns, block.stat().st_ino) == before
    assert load_map(vmap_dir).experiences.at(5)[0].matched_frames == 3


def test_a_version_1_map_reads_without_experiences_and_is_upgraded_when_adding(vmap_dir):
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / MAP_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    doc["source"].pop("log_identity", None)  # a key of version 3
    f.write_text(dump_json({**doc, "version": 1}))  # a map of the previous version
    vmap = load_map(vmap_dir)
    assert vmap.version == 1 and len(vmap.experiences) == 0  # its folder is not read
    shutil.rmtree(vmap_dir / EXPERIENCES_DIR)
    add(vmap_dir, 2, [NewExperience(6, keyframe(1), pose(0.0))])
    vmap = load_map(vmap_dir)
    assert vmap.version == MAP_VERSION
    assert [e.vertex for e in vmap.experiences.entries.values()] == [6]
    assert vmap.info == load_map(vmap_dir).info and len(vmap.vertices) > 0


def test_a_crash_while_adding_leaves_the_experiences_as_they_were(vmap_dir, monkeypatch):
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    folder = vmap_dir / EXPERIENCES_DIR
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def crash(*args, **kwargs):
        raise KeyboardInterrupt  # killed after the first block was staged

    monkeypatch.setattr(ex, "atomic_write_text", crash)
    with pytest.raises(KeyboardInterrupt):
        add(vmap_dir, 2, [NewExperience(5, keyframe(1), pose(0.0)),
                          NewExperience(40, keyframe(2), pose(0.0))])
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert sorted(p.name for p in vmap_dir.iterdir()) == \
        sorted(["experiences", "keyframes", "map.json", "trials", "vertices.csv"])


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["experiences"][0].update(vertex=10**6), "out of range"),
    (lambda d: d["experiences"][0].update(features="many"), "'features'"),
    (lambda d: d["experiences"].append(dict(d["experiences"][0])), "twice"),
    (lambda d: d.update(map_id="another"), "another map"),
    (lambda d: d["experiences"][0].update(features=51), "offsets"),
    # counts past int64's room (a trial of 10**30, 4,000 digits of matched frames) were read
    # and written back, an experience never dropped by its use
    (lambda d: d["experiences"][0].update(trial=10**30), "'trial'"),
    (lambda d: d["experiences"][0].update(last_matched_trial=10**4000), "'last_matched_trial'"),
    (lambda d: d["experiences"][0].update(matched_frames=2**63), "'matched_frames'"),
    (lambda d: d.update(block_size=10**4000), r"block_size 10{39}, this vtr"),  # shown cut
])
def test_a_crafted_index_is_one_error_naming_the_file(vmap_dir, edit, message):
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / EXPERIENCES_DIR / INDEX_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    edit(doc)
    f.write_text(dump_json(doc))
    with pytest.raises(MapFormatError, match=message) as err:
        store = load_map(vmap_dir).experiences
        store.keyframe(next(iter(store.entries)))
    assert EXPERIENCES_DIR in str(err.value)


def test_a_crafted_block_is_refused_before_it_is_read(vmap_dir):
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    block = vmap_dir / EXPERIENCES_DIR / block_name(0)
    big = {k: np.zeros(10**6, np.uint8) for k in ("format", "ids")}  # far beyond 50 features
    with open(block, "wb") as fh:
        np.savez(fh, **big)
    store = load_map(vmap_dir).experiences
    with pytest.raises(MapFormatError, match="larger than"):
        store.keyframe(next(iter(store.entries)))
    (vmap_dir / EXPERIENCES_DIR / INDEX_FILE).unlink()
    (vmap_dir / EXPERIENCES_DIR / INDEX_FILE).symlink_to(block)
    with pytest.raises(MapFormatError, match="symbolic link"):
        load_map(vmap_dir)


def test_the_documented_bounds_are_the_codes():
    from click.testing import CliRunner

    from tests.helpers.paths import REPO
    from vtr_cli.cli import main
    from vtr_cli.vision.reloc import ADD_BELOW_INLIERS, EXPERIENCE_BUDGET

    fmt = (REPO / "docs" / "FORMAT.md").read_text()
    assert f"fewer than\n{ADD_BELOW_INLIERS} PnP inliers" in fmt
    assert f"(default {ex.DEFAULT_PER_VERTEX}; 0: the teach keyframes only" in fmt
    assert f"at most {ex.MAX_PER_VERTEX} a vertex" in fmt
    assert EXPERIENCE_BUDGET == 3 and "at most three keyframes of the predicted vertex" in fmt
    assert f"{ex.FEATURE_BYTES} B a feature" in fmt and f"{ex.POSE_BYTES} B for its pose" in fmt
    help_text = " ".join(CliRunner().invoke(main, ["repeat", "--help"]).output.split())
    assert f"[default: {ex.DEFAULT_PER_VERTEX}; 0<=x<={ex.MAX_PER_VERTEX}]" in help_text


def test_info_map_lists_a_map_without_experiences(small_map, tmp_path):
    from tests.helpers.cli import one_line_error, vtr

    out = json.loads(vtr("info", "--map", small_map, "--json").stdout)
    assert out["experiences_total"] == 0 and out["experiences"] == [] and out["trials"] == []
    assert out["format_version"] == MAP_VERSION and out["keyframes"] == 0 and out["vertices"] > 0
    assert "experiences: 0 at 0 vertices" in vtr("info", "--map", small_map).stdout
    assert vtr("info").returncode == 2  # neither a LOG nor --map
    one_line_error(vtr("info", "--map", tmp_path / "nowhere"), 1, "no such map folder")


def test_a_version_1_maps_stale_folder_is_replaced_not_read_when_adding(vmap_dir):
    """Review: a version-1 map "reads without experiences, whatever its folder holds"; adding
    to it read the folder after the upgrade and failed (the trial's work lost, the map left
    version 2 with a folder it refuses)."""
    f = vmap_dir / MAP_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    doc["source"].pop("log_identity", None)  # a key of version 3
    f.write_text(dump_json({**doc, "version": 1}))
    (vmap_dir / EXPERIENCES_DIR).mkdir()
    (vmap_dir / EXPERIENCES_DIR / INDEX_FILE).write_text("not what vtr wrote")
    up = add(vmap_dir, 1, [NewExperience(6, keyframe(1), pose(0.0))])
    assert (up.added, up.total) == (1, 1)
    vmap = load_map(vmap_dir)
    assert vmap.version == MAP_VERSION
    assert [e.vertex for e in vmap.experiences.entries.values()] == [6]


def _alarm_after(seconds: int):
    import signal

    def hang(*_):
        raise TimeoutError("hung on a block that is not a regular file")
    signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)


@pytest.mark.parametrize("kind", ["fifo", "folder", "missing"])
def test_a_block_that_is_not_a_regular_file_is_refused_without_waiting(vmap_dir, kind):
    """Review: a FIFO as a block hung repeat forever (open() waits for a writer); as an
    untouched block when adding it was a SpecialFileError / FileNotFoundError traceback at the
    end of the trial."""
    import os
    import signal

    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    block = vmap_dir / EXPERIENCES_DIR / block_name(0)
    block.unlink()
    {"fifo": os.mkfifo, "folder": os.mkdir, "missing": lambda p: None}[kind](block)
    try:
        _alarm_after(10)  # a regular file of 50 features loads in milliseconds
        store = load_map(vmap_dir).experiences
        with pytest.raises(MapFormatError, match=block_name(0)):
            store.keyframe(next(iter(store.entries)))
        with pytest.raises(MapFormatError, match=block_name(0)):  # block 0 untouched: copied
            add(vmap_dir, 2, [NewExperience(40, keyframe(2), pose(0.0))])
    finally:
        signal.alarm(0)


def test_an_index_next_id_beyond_int64_is_refused_on_read(vmap_dir):
    """Review: next_id 2**64 read fine, then adding an experience was an OverflowError
    traceback (block ids are int64)."""
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / EXPERIENCES_DIR / INDEX_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    f.write_text(dump_json({**doc, "next_id": 2**64}))
    with pytest.raises(MapFormatError, match="next_id"):
        len(load_map(vmap_dir).experiences)


def test_a_block_of_many_members_is_refused_by_its_size_on_disk(vmap_dir):
    """Review: the bound allowed 4 KiB more a zip member, so a block of a million tiny members
    passed it (after ZipFile had parsed them all); an uncompressed block on disk takes what
    its experiences take, plus its dozen members' headers."""
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    block = vmap_dir / EXPERIENCES_DIR / block_name(0)
    with open(block, "wb") as fh:
        np.savez(fh, **{f"a{i}": np.zeros(1, np.uint8) for i in range(5000)})
    store = load_map(vmap_dir).experiences
    with pytest.raises(MapFormatError, match="larger than"):
        store.keyframe(next(iter(store.entries)))


@pytest.mark.parametrize("name", ["xyz", "uv", "size"])
def test_an_experience_block_with_nan_is_refused(vmap_dir, name):
    """An experience's arrays are checked finite on read, as a keyframe's (issue 26, defect
    6): a NaN landmark would localize confidently wrong."""
    add(vmap_dir, 1, [NewExperience(3, keyframe(1, 40), pose(0.1))])
    f = vmap_dir / EXPERIENCES_DIR / block_name(0)
    with np.load(f) as z:
        data = {k: z[k] for k in z.files}
    data[name].reshape(len(data[name]), -1)[5, 0] = np.nan
    with open(f, "wb") as fh:
        np.savez(fh, **data)
    store = load_map(vmap_dir).experiences
    with pytest.raises(MapFormatError) as e:
        store.keyframe(store.at(3)[0].id)
    assert str(f) in str(e.value) and f"{name} (row 5) is not finite" in str(e.value)


def test_forgotten_trials_are_not_tried_and_not_written_back(vmap_dir):
    """``repeat --trial 2 --force``: the experiences trials 2.. added are out of the store at
    once (the run must not relocalize against them) and out of the set it writes (issue 26,
    defect 4); trial 1's stay, their blocks read."""
    add(vmap_dir, 1, [NewExperience(3, keyframe(1), pose(0.1))])
    add(vmap_dir, 2, [NewExperience(3, keyframe(2), pose(0.2)),
                      NewExperience(30, keyframe(3), pose(0.3))])
    add(vmap_dir, 3, [NewExperience(4, keyframe(4), pose(0.4))])
    store = load_map(vmap_dir).experiences
    assert store.forget_trials_from(2) == 3
    assert [e.trial for e in store.at(3)] == [1] and not store.at(30) and not store.at(4)
    assert store.keyframe(store.at(3)[0].id) == keyframe(1)  # its block still reads
    up = update_experiences(store, 2, [], {}, 4)
    assert (up.added, up.dropped, up.total) == (0, 3, 1)
    again = load_map(vmap_dir).experiences
    assert [(e.vertex, e.trial) for e in again.entries.values()] == [(3, 1)]
    assert again.keyframe(again.at(3)[0].id) == keyframe(1)


def _large_block(vmap_dir, per: int = 64, features: int = 400):
    """Block 0 (16 vertices here) holding ``per`` experiences at each vertex."""
    vmap = load_map(vmap_dir)
    vmap.upgrade()
    new = [NewExperience(v, keyframe(v * per + j, features), pose(0.01 * j))
           for v in range(16) for j in range(per)]
    update_experiences(vmap.experiences, 1, new, {}, per)
    return per, features


def test_one_experience_of_a_large_block_is_read_without_the_block(vmap_dir):
    """Issue 29: a block within every stated bound (64 experiences of 4,000 features at each of
    its vertices: 1 GB, a few MB on disk deflated) was loaded whole, 1.27 GB in repeat. An
    experience is read by its rows: what it takes is its own features and the block's small
    arrays (ids, vertices, offsets, poses), whatever the block holds besides."""
    import tracemalloc

    from vtr_cli.store.keyframes import FEATURE_BYTES

    per, features = _large_block(vmap_dir)  # 1,024 experiences, 25 MB of features
    store = load_map(vmap_dir).experiences
    e = store.at(7)[3]
    tracemalloc.start()
    kf = store.keyframe(e.id)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert kf == keyframe(7 * per + 3, features)
    np.testing.assert_array_equal(store.pose(e.id), pose(0.03))
    k = 16 * per
    own = features * FEATURE_BYTES + k * (ex.POSE_BYTES + 3 * 8)  # the small arrays: k rows
    assert peak < 4 * own < (k * features * FEATURE_BYTES) / 20


def test_a_block_rewritten_holds_one_experience_at_a_time(vmap_dir):
    """Adding an experience to a large block streams the block's others from the old file
    into the new one (the written block reads back whole)."""
    import tracemalloc

    per, features = _large_block(vmap_dir)
    store = load_map(vmap_dir).experiences
    tracemalloc.start()
    update_experiences(store, 2, [NewExperience(2, keyframe(999, features), pose(0.5))], {}, per)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    from vtr_cli.store.keyframes import FEATURE_BYTES

    # the block's feature data is 25 MB (the old rewrite held all of it); streamed, what is
    # held is one experience (24 KB) and the index of its 1,025 entries (parsed, written as
    # JSON: a few KB an entry), a fifth of the block's data at most
    assert peak < (16 * per * features * FEATURE_BYTES) / 5
    again = load_map(vmap_dir).experiences
    assert again.keyframe(again.at(2)[-1].id) == keyframe(999, features)
    kept = again.at(9)[5]
    assert again.keyframe(kept.id) == keyframe(9 * per + 5, features)


def test_a_block_stored_compressed_is_refused_before_it_is_read(vmap_dir):
    """A deflated block (a few MB that may declare a GB) cannot be read by rows: vtr writes
    its blocks uncompressed and refuses one that is not."""
    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / EXPERIENCES_DIR / block_name(0)
    with np.load(f) as z:
        data = {k: z[k] for k in z.files}
    with open(f, "wb") as fh:
        np.savez_compressed(fh, **data)
    store = load_map(vmap_dir).experiences
    with pytest.raises(MapFormatError, match=f"{block_name(0)}: format is stored compressed"):
        store.keyframe(next(iter(store.entries)))


def _rewrite_block(f, member: str, data: bytes | None = None, twice: bool = False) -> None:
    """Block ``f`` written again with member ``member``'s bytes replaced by ``data`` (kept when
    None), stored ``twice`` if asked (the zip's central directory then lists it twice)."""
    import zipfile

    with zipfile.ZipFile(f) as z:
        members = [(i.filename, z.read(i.filename)) for i in z.infolist()]
    with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED) as z:
        for name, raw in members:
            if name == member:
                raw = raw if data is None else data
                if twice:
                    z.writestr(name, raw)
            z.writestr(name, raw)


def _npy_header(header: str) -> bytes:
    """A version 1.0 .npy file of ``header`` (a dict's text) and no data."""
    text = header.encode("latin1")
    text += b" " * (64 - (10 + len(text) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text


@pytest.mark.parametrize("shape", ["(18446744073709551616, 2)", "(4294967296, 4294967296)"])
def test_a_block_member_whose_header_claims_an_impossible_shape_is_refused(vmap_dir, shape):
    """A .npy header may state any Python int as a dimension: one past int64 (what np.prod
    took it in) was an OverflowError traceback, and dimensions whose product wraps int64 to 0
    passed as filling an empty member."""
    import warnings

    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / EXPERIENCES_DIR / block_name(0)
    _rewrite_block(f, "uv.npy", _npy_header(
        f"{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}"))
    store = load_map(vmap_dir).experiences
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MapFormatError, match=f"{block_name(0)}: uv is not a C-ordered "
                           "array of numbers filling its member"):
            store.keyframe(next(iter(store.entries)))


def test_a_block_listing_a_member_twice_is_refused(vmap_dir):
    """Two members of one name: which one a reader takes is the zip library's choice (the
    check and the read could see different arrays); vtr writes each once."""
    import warnings

    add(vmap_dir, 1, [NewExperience(5, keyframe(0), pose(0.0))])
    f = vmap_dir / EXPERIENCES_DIR / block_name(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns of the name it writes twice
        _rewrite_block(f, "version.npy", twice=True)
    store = load_map(vmap_dir).experiences
    with pytest.raises(MapFormatError, match=f"{block_name(0)}: damaged .the member version "
                       "is listed twice"):
        store.keyframe(next(iter(store.entries)))
