"""Every file of a map and of its trials deleted, truncated or garbled in turn: the command that
reads it fails with one VtrError line naming the file, never another exception, never a silent
change. Also: a newer format version, a memory from another map."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.report import ReportConfig, report
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import VtrError
from vtr_cli.store.mapstore import load_map

DAMAGES = ("deleted", "truncated", "garbled")


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A simulator map with two trials, and the VO-taught map's keyframes."""
    d = tmp_path_factory.mktemp("pristine")
    (d / "s.toml").write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=d / "map", scenario_path=d / "s.toml"))
    for t in (1, 2):
        repeat(RepeatConfig(map_dir=d / "map", scenario_path=d / "s.toml", trial=t))
    return d


def damage(path, how: str, rng) -> None:
    data = path.read_bytes()
    if how == "deleted":
        path.unlink()
    elif how == "truncated":
        path.write_bytes(data[: int(rng.integers(1, len(data)))])
    else:  # a few bytes flipped anywhere
        b = bytearray(data)
        for pos in rng.integers(0, len(b), 3):
            b[pos] ^= 1 << int(rng.integers(0, 8))
        path.write_bytes(bytes(b))


def _files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*")
                  if p.is_file() and p.name != ".lock")  # the lock file holds no data


def test_every_file_of_a_map_damaged_in_turn(pristine, tmp_path):
    rng = np.random.default_rng(5)
    files = _files(pristine / "map")
    # map.json, vertices.csv, 2 x (summary, steps + steps.meta.json, memory)
    assert len(files) == 10
    cases = 0
    for rel in files:
        for how in DAMAGES:
            for _ in range(1 if how == "deleted" else 4):
                m = tmp_path / f"case{cases}"
                shutil.copytree(pristine / "map", m)
                damage(m / rel, how, rng)
                with pytest.raises(VtrError) as err:
                    # a trial reads map.json, vertices.csv and the memory before it; the
                    # report every summary and step table
                    if rel.name in ("summary.json", "steps.csv", "steps.meta.json"):
                        report(ReportConfig(map_dir=m, out_dir=tmp_path / f"r{cases}"))
                    else:
                        trial = 2 if "0001" in str(rel) else 3
                        repeat(RepeatConfig(map_dir=m, scenario_path=pristine / "s.toml",
                                            trial=trial, force=True))
                msg = str(err.value)
                assert "\n" not in msg and str(m) in msg, msg
                cases += 1
    assert cases == 10 * 9


def test_damaged_keyframe_blocks(sim_teach, tmp_path):
    rng = np.random.default_rng(6)
    for k, how in enumerate(DAMAGES * 3):
        m = tmp_path / f"m{k}"
        shutil.copytree(sim_teach / "map", m)
        block = sorted((m / "keyframes").iterdir())[0]
        damage(block, how, rng)
        vmap = load_map(m)
        with pytest.raises(VtrError, match=str(block)):
            vmap.keyframes[0]


def test_newer_versions_and_a_memory_of_another_map(pristine, tmp_path):
    m = tmp_path / "map"
    shutil.copytree(pristine / "map", m)
    doc = json.loads((m / "map.json").read_text())
    doc.pop("sha256")
    doc["version"] = 99
    (m / "map.json").write_text(json.dumps(doc))
    one_line_error(vtr("repeat", "--sim", pristine / "s.toml", "--map", m, "--trial", 3), 1,
                   "newer", "upgrade vtr")

    other = tmp_path / "other"
    teach(TeachConfig(map_dir=other, scenario_path=pristine / "s.toml"))
    shutil.copytree(pristine / "map" / "trials" / "0001", other / "trials" / "0001")
    one_line_error(vtr("repeat", "--sim", pristine / "s.toml", "--map", other, "--trial", 2), 1,
                   "another map")


@pytest.mark.parametrize("key,value,fragment", [
    ("segments = [[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]",
     "segments = [[-3.0, 0.0], [3.0, 0.3]]", "length must be > 0"),
    ("control_rate_hz = 10", "control_rate_hz = 0", "control_rate_hz"),
    ("control_rate_hz = 10", "control_rate_hz = nan", "control_rate_hz"),
    ("lag_s = 0.3", "lag_s = -1", "lag_s"),
    ("speed_mps = 0.5", "speed_mps = inf", "speed_mps"),
    ("speed_mps = 0.5", "speed_mps = 0", "speed_mps"),
    ("start_lateral_offset_m = 0.1", "start_lateral_offset_m = nan", "start_lateral_offset_m"),
])
def test_impossible_scenarios(tmp_path, key, value, fragment):
    s = tmp_path / "bad.toml"
    assert key in SMALL_SCENARIO
    s.write_text(SMALL_SCENARIO.replace(key, value))
    one_line_error(vtr("teach", "--sim", s, "--map", tmp_path / "m"), 1, "bad.toml", fragment)
    assert not (tmp_path / "m").exists()
