"""The map reader's vertex-gap bound cannot be lifted by the map.json it guards."""

from __future__ import annotations

import pytest

from tests.helpers.scenarios import FAST_SCENARIO
from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M


def test_a_crafted_vertex_spacing_does_not_lift_the_vertex_gap_bound(tmp_path):
    """The map reader refuses a vertex gap over ``vertex_spacing_m`` + 30 m (a
    crafted 1e7 m gap stepped the lifted model through it for minutes), but took the spacing
    from the same map.json: a map that says its spacing is 1e7 m passed with the 1e7 m gap.
    The spacing is bounded too (by the frame travel, and so is a scenario's), so the
    bound cannot be lifted by the file it guards."""
    import numpy as np

    from vtr_cli.errors import MapFormatError, ScenarioError
    from vtr_cli.model.vertices import Vertices
    from vtr_cli.sim.scenario import parse_scenario
    from vtr_cli.store.mapstore import load_map, new_map_info, write_map

    s = np.r_[np.arange(10) * 0.2, 1.8 + 1e7 + np.arange(10) * 0.2]
    v = Vertices.planar((np.arange(20) * 1e9).astype(np.int64), s, s, np.zeros(20), np.zeros(20))
    write_map(tmp_path / "m", new_map_info({"kind": "test"}, v, 1e7, 3.5), v)
    with pytest.raises(MapFormatError, match=r"m/map\.json: .*vertex_spacing_m"):
        load_map(tmp_path / "m")
    # what a scenario may set, a map may hold: the simulator's teach makes no map it refuses
    with pytest.raises(ScenarioError, match="vertex_spacing_m"):
        parse_scenario(FAST_SCENARIO + f"[teach]\nvertex_spacing_m = {MAX_FRAME_TRAVEL_M + 1}\n")
    parse_scenario(FAST_SCENARIO + f"[teach]\nvertex_spacing_m = {MAX_FRAME_TRAVEL_M}\n")
    # the bounds as docs/FORMAT.md and the guide's scenario table state them
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    assert f"a spacing over {MAX_FRAME_TRAVEL_M:g} m" in (root / "docs/FORMAT.md").read_text()
    assert f"{MAX_FRAME_TRAVEL_M:g} m" in (root / "docs/guide/scenarios.md").read_text()


@pytest.mark.parametrize("side", ["width", "height"])
def test_a_crafted_image_size_in_the_calibration_is_refused_on_read(sim_teach, tmp_path, side):
    """map.json's calibration took any positive integer as the image's width or height: a
    width of 1e30 passed every reader and was an OverflowError traceback in a vision repeat.
    A map's images came from a log, whose images are refused beyond MAX_IMAGE_SIDE a side
    (or from the simulator, less), so a map's are bounded by it too."""
    import json
    import shutil

    from vtr_cli.errors import MapFormatError
    from vtr_cli.model.camera import MAX_IMAGE_SIDE
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.table import dump_json

    m = shutil.copytree(sim_teach / "map", tmp_path / "m")
    doc = json.loads((m / "map.json").read_text())
    load_map(m)
    for value in (10**30, MAX_IMAGE_SIDE + 1):
        doc["camera"]["calibration"][side] = value
        (m / "map.json").write_text(dump_json({k: v for k, v in doc.items() if k != "sha256"}))
        with pytest.raises(MapFormatError, match=rf"m/map\.json: .*'{side}'"):
            load_map(m)
