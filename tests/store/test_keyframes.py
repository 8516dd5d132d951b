"""The keyframe store: version 2 fields round-trip, version 1 blocks still read, and a crafted
index (issue 16 item 3) is a one-line MapFormatError naming the file, never a traceback."""

import json

import numpy as np
import pytest

from vtr_cli.errors import MapFormatError
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import Vertices
from vtr_cli.store.keyframes import KEYFRAMES_FORMAT, block_name
from vtr_cli.store.mapstore import load_map, new_map_info, write_map


def keyframe(n: int, seed: int) -> Keyframe:
    rng = np.random.default_rng(seed)
    return Keyframe(rng.uniform(0, 600, (n, 2)).astype(np.float32),
                    rng.integers(0, 256, (n, 32), dtype=np.uint8),
                    rng.normal(0, 5, (n, 3)).astype(np.float32),
                    rng.integers(0, 4, n).astype(np.uint8),
                    rng.uniform(31, 64, n).astype(np.float32),
                    rng.uniform(0, 1e-3, n).astype(np.float32))


@pytest.fixture
def kf_map(tmp_path):
    """A map of 70 vertices (two blocks of 64) with keyframes of 5-74 features."""
    n = 70
    poses = []
    for i in range(n):
        T = np.eye(4)
        T[0, 3] = 0.2 * i
        poses.append(T)
    v = Vertices.from_poses(list(range(1, n + 1)), [0.2 * i for i in range(n)], poses)
    kfs = [keyframe(5 + i, i) for i in range(n)]
    write_map(tmp_path / "m", new_map_info({"kind": "test"}, v, 0.2, 3.5), v, keyframes=kfs)
    return tmp_path / "m", kfs


def test_level_size_and_response_round_trip_and_blocks_load_lazily(kf_map):
    path, kfs = kf_map
    store = load_map(path).keyframes
    assert store[3] == kfs[3] and store.cached_blocks == 1  # only the first block loaded
    assert store[69] == kfs[69] and store.cached_blocks == 2
    assert store[69].level.dtype == np.uint8 and store[69].size.dtype == np.float32


def test_version_1_blocks_still_read(kf_map):
    path, kfs = kf_map
    for b in (0, 1):
        f = path / "keyframes" / block_name(b)
        with np.load(f) as z:
            data = {k: z[k] for k in z.files if k not in ("level", "size", "response")}
        data["version"] = np.array(1)
        with open(f, "wb") as fh:
            np.savez(fh, **data)
    meta = json.loads((path / "map.json").read_text())
    meta.pop("sha256", None)  # optional in the format: a hand-edited map drops it
    meta["keyframes"]["version"] = 1
    (path / "map.json").write_text(json.dumps(meta))
    kf = load_map(path).keyframes[40]
    np.testing.assert_array_equal(kf.uv, kfs[40].uv)
    assert np.all(kf.level == 0) and np.all(kf.size == 31.0) and np.all(kf.response == 0)


def _edit_block(path, **arrays):
    f = path / "keyframes" / block_name(0)
    with np.load(f) as z:
        data = {k: z[k] for k in z.files}
    data.update(arrays)
    with open(f, "wb") as fh:
        np.savez(fh, **data)
    return f


def _edit_meta(path, **fields):
    meta = json.loads((path / "map.json").read_text())
    meta.pop("sha256", None)  # optional: a well-formed document with wrong types has none
    meta["keyframes"].update(fields)
    (path / "map.json").write_text(json.dumps(meta))


@pytest.mark.parametrize("fields", [{"block_size": 0}, {"block_size": -3}, {"block_size": "64"},
                                    {"block_size": 1.5}, {"version": "2"},
                                    {"format": "other"}])
def test_a_crafted_description_is_a_one_line_error(kf_map, fields):
    path, _ = kf_map
    _edit_meta(path, **fields)
    with pytest.raises(MapFormatError) as e:
        load_map(path).keyframes[0]
    assert "map.json" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("arrays", [
    {"offsets": np.array([0, 5])},  # short: 65 needed
    {"offsets": np.arange(65)[::-1].copy()},  # decreasing
    {"offsets": np.arange(65, dtype=np.float64)},  # not integers
    {"uv": np.zeros((3, 2), np.float32)},  # fewer rows than the offsets say
    {"desc": np.zeros((10, 16), np.uint8)},
    {"first_vertex": np.array(64)},
    {"version": np.array("2")},
    {"level": np.zeros(3, np.uint8)},
])
def test_a_crafted_block_is_a_one_line_error_naming_it(kf_map, arrays):
    path, _ = kf_map
    f = _edit_block(path, **arrays)
    with pytest.raises(MapFormatError) as e:
        load_map(path).keyframes[10]
    assert str(f) in str(e.value) and "\n" not in str(e.value)


def test_the_format_name_is_checked(kf_map):
    path, _ = kf_map
    _edit_block(path, format=np.array("not-" + KEYFRAMES_FORMAT))
    with pytest.raises(MapFormatError, match="not a vtr-keyframes"):
        load_map(path).keyframes[0]


def test_a_block_that_is_a_fifo_is_refused_without_waiting(kf_map):
    """Review: a FIFO as a keyframe block hung repeat forever (open() waits for a writer)."""
    import os
    import signal

    path, _ = kf_map
    block = path / "keyframes" / block_name(1)
    block.unlink()
    os.mkfifo(block)

    def hang(*_):
        raise TimeoutError("hung on a FIFO")
    signal.signal(signal.SIGALRM, hang)
    signal.alarm(10)  # a regular block of 64 keyframes loads in milliseconds
    try:
        with pytest.raises(MapFormatError, match="not a regular file"):
            load_map(path).keyframes[69]
    finally:
        signal.alarm(0)


def test_a_block_larger_than_its_keyframes_can_be_is_refused_before_it_is_read(kf_map):
    """Review (stop 19): keyframe blocks were np.load-ed unbounded. A block of 6 vertices holds at
    most 6 keyframes of MAX_FEATURES features; a crafted one whose deflated member declares
    64 MB (2 million descriptors, 64 KB on disk) is refused from its zip directory, before
    anything of that size is allocated, as experience blocks are."""
    import tracemalloc
    import zipfile

    from vtr_cli.store.keyframes import FEATURE_BYTES, MAX_FEATURES

    path, _ = kf_map
    f = path / "keyframes" / block_name(1)  # vertices 64-69
    n = 2_000_000
    assert n * 32 > 6 * MAX_FEATURES * FEATURE_BYTES  # more than 6 keyframes can take
    with np.load(f) as z:
        data = {k: z[k] for k in z.files if k != "desc"}
    with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
        for k, a in data.items():
            with z.open(f"{k}.npy", "w") as m:
                np.lib.format.write_array(m, a)
        with z.open("desc.npy", "w", force_zip64=True) as m:
            np.lib.format.write_array_header_1_0(m, {"descr": "|u1", "fortran_order": False,
                                                     "shape": (n, 32)})
            for _ in range(n * 32 >> 20):
                m.write(bytes(1 << 20))
    assert f.stat().st_size < 1 << 20
    tracemalloc.start()
    try:
        with pytest.raises(MapFormatError, match="larger than") as e:
            load_map(path).keyframes[69]
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(f) in str(e.value)
    assert peak < 16 << 20, peak  # the 64 MB were never allocated


def test_a_block_file_larger_than_its_keyframes_can_be_is_refused(kf_map):
    """The size on disk is bounded first (before ZipFile parses a directory of perhaps a million
    members): a sparse block file of 2 GB."""
    path, _ = kf_map
    f = path / "keyframes" / block_name(1)
    with open(f, "r+b") as fh:
        fh.truncate(2 << 30)
    with pytest.raises(MapFormatError, match="larger than"):
        load_map(path).keyframes[69]


def _first_keyframe_of(path, n: int) -> None:
    """Block 0 edited so that its first keyframe has ``n`` features (the others one each)."""
    _edit_block(path, offsets=np.array([0, *range(n, n + 64)], dtype=np.int64),
                uv=np.zeros((n + 63, 2), np.float32), desc=np.zeros((n + 63, 32), np.uint8),
                xyz=np.zeros((n + 63, 3), np.float32), level=np.zeros(n + 63, np.uint8),
                size=np.zeros(n + 63, np.float32), response=np.zeros(n + 63, np.float32))


def test_a_keyframe_of_more_features_than_vtr_writes_is_refused(kf_map):
    from vtr_cli.store.keyframes import MAX_FEATURES

    path, _ = kf_map
    n = MAX_FEATURES + 1
    _first_keyframe_of(path, n)
    with pytest.raises(MapFormatError, match="features"):
        load_map(path).keyframes[0]


def test_format_md_states_the_block_bounds():
    from tests.helpers.paths import REPO
    from vtr_cli.store.keyframes import FEATURE_BYTES, MAX_FEATURES, MEMBER_BYTES

    fmt = (REPO / "docs" / "FORMAT.md").read_text()
    text = fmt[fmt.index("## `keyframes/block_NNNNNN.npz`"):fmt.index("## `experiences/`")]
    text = " ".join(text.split())
    assert f"at most {MAX_FEATURES:,} features a keyframe" in text
    assert f"{FEATURE_BYTES} B a feature, {MEMBER_BYTES // 1024} KiB a member" in text


def test_the_keyframe_cache_at_its_bound_fits_issue_16s_peak(kf_map):
    """Review 2: a keyframe of up to 100,000 features was read (vtr keeps at most 4,000 a
    frame, vision.features), so a crafted block of 64 was allowed 390 MB of arrays, and the
    cache of CACHE_BLOCKS blocks 3.1 GB, ten times issue 16's 300 MB peak for a crafted
    input. A keyframe of one feature more than vtr keeps is refused, and the full cache at the
    bound fits in that peak."""
    from vtr_cli.store.keyframes import (
        BLOCK_SIZE,
        CACHE_BLOCKS,
        FEATURE_BYTES,
        MAX_FEATURES,
        MEMBER_BYTES,
    )

    assert CACHE_BLOCKS * BLOCK_SIZE * (MAX_FEATURES * FEATURE_BYTES + MEMBER_BYTES) < 300e6
    path, _ = kf_map
    n = 4_001
    _first_keyframe_of(path, n)
    with pytest.raises(MapFormatError, match="features"):
        load_map(path).keyframes[0]


@pytest.mark.parametrize("name, value", [("xyz", np.nan), ("xyz", np.inf), ("uv", np.nan),
                                         ("size", np.nan), ("response", -np.inf)])
def test_a_block_of_right_dtype_and_shape_with_nan_is_refused(kf_map, name, value):
    """NaN landmarks give confident wrong fixes (issue 26, defect 6): refused on read, naming
    the file, the array and the row."""
    path, kfs = kf_map
    with np.load(path / "keyframes" / block_name(0)) as z:
        a = z[name].copy()
    a.reshape(len(a), -1)[7, 0] = value
    f = _edit_block(path, **{name: a})
    with pytest.raises(MapFormatError) as e:
        load_map(path).keyframes[10]
    msg = str(e.value)
    assert str(f) in msg and f"{name} (row 7) is not finite" in msg and "\n" not in msg


def test_a_big_endian_array_is_refused_saying_its_byte_order(kf_map):
    """Issue 29: a block's uv stored big-endian ('>f4') was refused as "must be float32 ..., not
    float32 ..." (NumPy names both float32): the message now tells the byte orders apart."""
    path, _ = kf_map
    with np.load(path / "keyframes" / block_name(0)) as z:
        uv = z["uv"]
    f = _edit_block(path, uv=uv.astype(">f4"))
    with pytest.raises(MapFormatError, match=r"uv must be float32 of shape .*, not big-endian "
                       r"float32 \('>f4'\)") as e:
        load_map(path).keyframes[10]
    assert str(f) in str(e.value)
