"""``write_map`` and map.json's ``keyframes``: the description of a keyframe store is written
only with the store's blocks (docs/FORMAT.md: ``keyframes`` is the store, null a map without
one). Given a MapInfo that describes keyframes (one read from a taught map) and no keyframes,
it wrote a map that claims keyframes it has not: loaded fine, and refused only at the first
keyframe a repeat asked for (block_000000.npz missing). Hygiene 6, stop 23's left-alone list."""

import json

import numpy as np
import pytest

from vtr_cli.errors import MapFormatError
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import Vertices
from vtr_cli.store.mapstore import MAP_FILE, load_map, new_map_info, write_map
from vtr_cli.store.table import dump_json


def vertices() -> Vertices:
    s = np.array([0.0, 0.2, 0.4])
    return Vertices.planar(np.array([0, 1, 2]) * 10**9, s, s, 0 * s, 0 * s)


def keyframe() -> Keyframe:
    return Keyframe(np.zeros((1, 2), np.float32), np.zeros((1, 32), np.uint8),
                    np.ones((1, 3), np.float32))


def test_a_keyframes_description_without_keyframes_is_not_written(tmp_path):
    v = vertices()
    taught = write_map(tmp_path / "a", new_map_info({"kind": "test"}, v, 0.2, 3.5), v,
                       keyframes=[keyframe()] * len(v))
    assert taught.keyframes["count"] == len(v)
    with pytest.raises(ValueError, match="keyframes"):
        write_map(tmp_path / "b", taught, v)
    assert not (tmp_path / "b").exists()  # refused before anything is staged
    # with its keyframes the same description is written, and reads back whole
    write_map(tmp_path / "b", taught, v, keyframes=[load_map(tmp_path / "a").keyframes[i]
                                                    for i in range(len(v))])
    assert load_map(tmp_path / "b").keyframes[2].xyz.tolist() == [[1.0, 1.0, 1.0]]


def test_such_a_map_written_before_is_refused_at_its_first_keyframe(tmp_path):
    """What readers do with a map written so before (map.json describes keyframes, there is
    no keyframes/ folder): it loads, and the store refuses its first block naming the file,
    in one line (a log repeat: exit 1 at the first frame)."""
    v = vertices()
    taught = write_map(tmp_path / "a", new_map_info({"kind": "test"}, v, 0.2, 3.5), v,
                       keyframes=[keyframe()] * len(v))
    write_map(tmp_path / "b", new_map_info({"kind": "test"}, v, 0.2, 3.5), v)
    f = tmp_path / "b" / MAP_FILE
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    doc["keyframes"] = taught.keyframes  # what write_map wrote before the fix
    f.write_text(dump_json(doc))
    vmap = load_map(tmp_path / "b")
    with pytest.raises(MapFormatError, match="block_000000.npz: missing; the map is incomplete"):
        vmap.keyframes[0]
