"""The dead-reckoning rule shared by the simulator and the log path."""

import pytest

from vtr_cli.control.deadreckon import (
    MAX_DEAD_RECKON_M,
    MAX_DEAD_RECKON_S,
    DeadReckoner,
    MotionEstimate,
)


def test_the_limits():
    dr = DeadReckoner()
    assert dr.carry(0.1, (0.1, 0.0, 0.0)) is None  # no fix
    dr.fixed(10.0, (0.0, 0.0, 0.0))
    assert dr.carry(10.5, (0.4, 0.1, 0.05)) == pytest.approx((0.4, 0.1, 0.05))
    assert dr.carry(10.0 + MAX_DEAD_RECKON_S + 0.01, (0.1, 0.0, 0.0)) is None
    assert dr.carry(10.5, (MAX_DEAD_RECKON_M + 0.01, 0.0, 0.0)) is None
    assert dr.carry(10.5, None) is None  # nothing measured the motion
    dr.lose()
    assert dr.expired(10.1)


def test_the_speed_after_lost_frames_is_over_their_time():
    """Issue 12 defect 1: after 4 frames without an estimate, the first fix divided 5 frames of
    motion by one frame's dt (30.6 m/s on KITTI at ~12 m/s). At 1 m/s, 0.1 s a frame, with
    frames 1-4 lost: the speed stays 1 m/s and the prediction for frame 6 is 0.6 m."""
    m = MotionEstimate()
    m.update(0.0, (0.0, 0.0, 0.0))
    assert m.predict(0.1) == pytest.approx((0.0, 0.0, 0.0))
    vx, vy, w = m.update(0.5, (0.5, 0.0, 0.0))
    assert (vx, vy, w) == pytest.approx((1.0, 0.0, 0.0))
    assert m.predict(0.6)[0] == pytest.approx(0.6)
