"""Shared fixtures: small scenarios written to tmp_path and maps taught with vtr's own code."""

from __future__ import annotations

import fcntl
import os
import pickle
import shutil
from pathlib import Path

import pytest

from tests.helpers.paths import SAMPLE, shared
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.teach import TeachConfig, teach


def built_once(tmp_path_factory, name: str, build):
    """A folder ``name`` filled by ``build(folder)``, and what ``build`` returned: built once a
    run. Under pytest-xdist (``make test``) a session fixture is otherwise built by every
    worker; here the first worker to ask builds it in the run's folder (the workers' common
    parent) while the others wait on its lock, then read the returned value (pickled)."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        d = tmp_path_factory.mktemp(name)
        return d, build(d)
    root = tmp_path_factory.getbasetemp().parent
    d, done = root / name, root / f"{name}.pickle"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if d.exists():  # left by a worker whose build failed: built again, failing here too
                shutil.rmtree(d)
            d.mkdir()
            value = build(d)
            done.with_suffix(".tmp").write_bytes(pickle.dumps(value))
            done.with_suffix(".tmp").rename(done)
    return d, pickle.loads(done.read_bytes())


def _sim_teach(d: Path):
    from vtr_cli.commands.record import RecordConfig, record

    (d / "s.toml").write_text(SMALL_SCENARIO)
    record(RecordConfig(d / "s.toml", d / "teach.mcap"))
    # the log given relative to the folder teach runs in, as a user types it: map.json must
    # still find it from elsewhere (the tests run from the repository)
    cwd = os.getcwd()
    os.chdir(d)
    try:
        return teach(TeachConfig(map_dir=d / "map", log=Path("teach.mcap")))
    finally:
        os.chdir(cwd)


@pytest.fixture(scope="session")
def _sim_teach_built(tmp_path_factory):
    return built_once(tmp_path_factory, "sim-teach", _sim_teach)


@pytest.fixture(scope="session")
def sim_teach(_sim_teach_built) -> Path:
    """A folder with the small scenario (``s.toml``), its recorded teach log (``teach.mcap``)
    and a map taught from it by VO (``map``); shared, so tests must not write into it."""
    return _sim_teach_built[0]


@pytest.fixture(scope="session")
def sim_teach_result(_sim_teach_built):
    """The TeachResult of ``sim_teach``'s map."""
    return _sim_teach_built[1]


def _sim_trial(d: Path) -> None:
    from vtr_cli.commands.repeat import RepeatConfig, repeat

    (d / "s.toml").write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=d / "map", scenario_path=d / "s.toml"))
    repeat(RepeatConfig(map_dir=d / "map", scenario_path=d / "s.toml", trial=1))


@pytest.fixture(scope="session")
def sim_trial(tmp_path_factory) -> Path:
    """A folder with the small scenario (``s.toml``) and a map taught from it by the simulator
    (``map``) with trial 1 repeated (truth-localized); shared, so tests copy the map."""
    return built_once(tmp_path_factory, "sim-trial", _sim_trial)[0]


@pytest.fixture
def small_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SCENARIO)
    return path


@pytest.fixture
def small_map(tmp_path: Path, small_scenario: Path) -> Path:
    map_dir = tmp_path / "map"
    teach(TeachConfig(map_dir=map_dir, scenario_path=small_scenario))
    return map_dir


@pytest.fixture(scope="session")
def sim_vision_trial(sim_teach, tmp_path_factory):
    """Trial 1 of the small scenario with vision in the loop on a copy of ``sim_teach``'s map,
    recorded with --record (``trial1.mcap``): (folder, that map, the RepeatResult). Shared, so
    tests copy the map before adding trials."""
    from vtr_cli.commands.repeat import RepeatConfig, repeat

    def build(d: Path):
        sim_map = shutil.copytree(sim_teach / "map", d / "sim-map")
        return repeat(RepeatConfig(map_dir=sim_map, scenario_path=sim_teach / "s.toml",
                                   trial=1, record=d / "trial1.mcap"))

    d, result = built_once(tmp_path_factory, "sim-vision-trial", build)
    return d, d / "sim-map", result


@pytest.fixture(scope="session")
def replay(sim_teach, sim_vision_trial, tmp_path_factory):
    """Trial 1 of the small scenario with vision in the loop, recorded (``trial1.mcap``,
    ``sim_vision_trial``), and that log repeated on a copy of the map as trials 1 and 2 through
    the command: (folder, the simulator's map, the log's map, the two CompletedProcess)."""
    from tests.helpers.cli import vtr

    d, sim_map, _ = sim_vision_trial

    def build(r: Path):
        log_map = shutil.copytree(sim_teach / "map", r / "log-map")
        # the teach keyframes only: a recorded pass repeated gives the same errors each time
        # (with experiences the second run localizes against the views the first one added)
        return [vtr("repeat", d / "trial1.mcap", "--map", log_map, "--trial", t, "--json",
                    "--experiences", 0)
                for t in (1, 2)]

    r, runs = built_once(tmp_path_factory, "replay", build)
    return d, sim_map, r / "log-map", runs


def _sample_teach(d: Path):
    from tests.helpers.cli import vtr

    return vtr("teach", SAMPLE / "exp1-teach.mcap", "--map", d / "m", "--json")


@pytest.fixture(scope="session")
def sample_teach(tmp_path_factory):
    """The map taught from the sample teach log through the command: (map, the
    CompletedProcess). Shared, so tests copy the map before repeating on it."""
    d, proc = built_once(tmp_path_factory, "sample-teach", _sample_teach)
    return d / "m", proc


def _kitti_even_map(d: Path) -> None:
    from vtr_cli.commands.convert import ConvertConfig, convert

    convert(ConvertConfig("kitti", shared("kitti-straight"), d / "even.mcap", every=2))
    teach(TeachConfig(map_dir=d / "m", log=d / "even.mcap"))


@pytest.fixture(scope="session")
def kitti_even_map(tmp_path_factory) -> Path:
    """The map taught on kitti-straight's even frames (a vertex every 2.4 m); shared, so tests
    copy it before repeating on it."""
    shared("kitti-straight")  # skipped before any worker builds anything
    return built_once(tmp_path_factory, "kitti-even", _kitti_even_map)[0] / "m"
