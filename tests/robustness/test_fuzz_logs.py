"""A bounded, seeded fuzz of the log reader path: MCAP logs cut at many offsets and with flipped
bytes. Every case must either read, or fail with one VtrError line naming the file; never any
other exception. ``make test`` runs a reduced count, ``make test-all`` the full one."""

import os

import numpy as np
import pytest

from tests.helpers.logs import write_log
from vtr_cli.errors import VtrError
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoOptions, StereoStream, choose_stereo

FULL = os.environ.get("VTR_TEST_ALL") == "1"
CASES = 1000 if FULL else 150  # per kind (cuts, flips)


def read_everything(path) -> int:
    """What vtr does with a log: topics, the stereo pair and calibration, every decoded pair."""
    log = Log(path)
    log.topics()
    log.metadata()
    topics, cal = choose_stereo(log, StereoOptions())
    stream = StereoStream(log, topics, cal)
    return sum(1 for _ in stream)


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    path = write_log(tmp_path_factory.mktemp("fuzz") / "good.mcap", n=6)
    assert read_everything(path) == 6
    return path.read_bytes()


def _check(path, data: bytes, outcomes: dict) -> None:
    path.write_bytes(data)
    try:
        outcomes["pairs"] = outcomes.get("pairs", []) + [read_everything(path)]
        outcomes["read"] += 1
    except VtrError as exc:
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg, msg
        outcomes["refused"] += 1


def test_cut_at_many_offsets(good_log, tmp_path):
    rng = np.random.default_rng(11)
    outcomes = {"read": 0, "refused": 0}
    for cut in rng.integers(0, len(good_log), CASES):
        _check(tmp_path / "cut.mcap", good_log[:cut], outcomes)
    assert outcomes["refused"] > 0.5 * CASES  # most cuts lose the pairs' messages


def test_flipped_bytes(good_log, tmp_path):
    rng = np.random.default_rng(12)
    outcomes = {"read": 0, "refused": 0}
    for _ in range(CASES):
        data = bytearray(good_log)
        for pos in rng.integers(0, len(data), rng.integers(1, 4)):
            data[pos] ^= 1 << int(rng.integers(0, 8))
        _check(tmp_path / "flip.mcap", bytes(data), outcomes)
    # most bytes lie in chunks, whose CRC catches a flip (148 of 150 refused, measured); a log
    # that still reads gives every one of its 6 pairs (a flip in the summary or a padding)
    assert outcomes["refused"] > 0.5 * CASES
    assert set(outcomes.get("pairs", [])) <= {6}
