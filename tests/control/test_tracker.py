"""The repeat controller: the eq. (3) blend, the feedforward bound and the command saturation."""

import math

import numpy as np
import pytest

from vtr_cli.control.tracker import PathController
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams

N = 100


def _straight():
    s = np.arange(N) * 0.2
    return Vertices.planar(np.arange(N) * 10**8, s, s, np.zeros(N), np.zeros(N))


MAX_W = math.radians(60.0)


def _controller(ff=None, k_ic=10, max_w=MAX_W, **kw):
    ff = np.zeros(N) if ff is None else ff
    return PathController(_straight(), ControllerParams(curvature_ff=False),
                          IlcParams(k_ic=k_ic, **kw), ff, max_w)


@pytest.mark.parametrize("start", [0, 37])
def test_the_eq3_blend_fades_the_start_error_over_k_ic_from_the_first_vertex(start):
    """Paper eq. (3): the desired state over the first k_ic vertices of the trial is
    ``w z_start``, w = (k_ic - i) / k_ic counted from the trial's first vertex (issue 14
    defect 4: a log that starts mid-route got no blend at all). Its desired heading is that of
    the blended path: towards the path by atan(start lateral error / blend length)."""
    ctl = _controller()
    lat, head = 0.2, 0.05
    approach = math.atan2(lat, 10 * 0.2)  # k_ic = 10 vertices of 0.2 m
    first = ctl.command(start, 0.0, lat, head, 0.5)
    assert first.ilc_lateral_error_m == pytest.approx(0.0, abs=1e-12)  # zero at the start
    assert first.ilc_heading_error_rad == pytest.approx(approach)
    assert first.omega_fb_radps < 0.0  # left of the path: already turning back, to the right
    for i in (2, 5, 9):
        c = ctl.command(start + i, 0.0, lat, head, 0.5)
        assert c.ilc_lateral_error_m == pytest.approx(lat * i / 10)  # linear decay
        assert c.ilc_heading_error_rad == pytest.approx(head * i / 10 + approach)
    past = ctl.command(start + 10, 0.0, lat, head, 0.5)
    assert past.ilc_lateral_error_m == pytest.approx(lat)  # the blend is over
    assert past.ilc_heading_error_rad == pytest.approx(head)


def test_the_command_is_saturated_at_the_robots_limit():
    ctl = _controller(max_w=math.radians(30.0), k_ic=0)
    c = ctl.command(50, 0.0, -2.0, 0.0, 0.5)  # far right of the path: steer left hard
    assert c.omega_fb_radps > math.radians(30.0)
    assert c.omega_cmd_radps == pytest.approx(math.radians(30.0))
    c = ctl.command(50, 0.0, 2.0, 0.0, 0.5)
    assert c.omega_cmd_radps == pytest.approx(-math.radians(30.0))


def test_the_applied_feedforward_is_bounded_at_any_speed():
    """Issue 14 defect 1: the feedforward learned at 0.5 m/s at the bound, applied at 1.0 m/s
    (speed schedule: it scales with speed) stays within +-max_ff_dps."""
    bound = math.radians(45.0)
    ff = np.full(N, bound)
    ctl = PathController(_straight(), ControllerParams(curvature_ff=False),
                         IlcParams(k_ic=0), ff, math.radians(200.0), np.full(N, 0.5), 0.5)
    c = ctl.command(50, 0.0, 0.0, 0.0, 1.0)
    assert c.omega_ff_radps == pytest.approx(bound)
    slow = ctl.command(51, 0.0, 0.0, 0.0, 0.25)  # below the bound it scales freely
    assert 0.0 < slow.omega_ff_radps < bound


def test_the_feedforward_is_applied_continuously_along_the_path():
    """Issue 14 (winding route, seed 21): held per nearest vertex, the feedforward was sampled
    by the control steps; at 1.0 m/s a 0.2 m vertex spans two 0.1 s steps, so a step's shift in
    when the robot crossed from one vertex to the next (set by the trial's start) shifted the
    applied feedforward by half a vertex, a change no law can learn. Applied as a function of
    the robot's place on the path, it is each vertex's own at the vertex, linear between, and
    the same from either vertex at the midpoint between them (here a profile alternating by
    20 deg/s from vertex to vertex, the roughest a law can learn)."""
    a = math.radians(10.0)
    ff = a * (-1.0) ** np.arange(N)
    ctl = _controller(ff, k_ic=0)
    at = ctl.command(50, 0.0, 0.0, 0.0, 1.0).omega_ff_radps
    assert at == pytest.approx(ff[50])
    before = ctl.command(50, 0.0999, 0.0, 0.0, 1.0).omega_ff_radps
    after = ctl.command(51, -0.0999, 0.0, 0.0, 1.0).omega_ff_radps
    assert abs(after - before) < 0.01 * 2 * a  # no jump where the nearest vertex changes
    quarter = ctl.command(50, -0.05, 0.0, 0.0, 1.0).omega_ff_radps
    assert quarter == pytest.approx(0.75 * ff[50] + 0.25 * ff[49])
    # the route's ends have no neighbour beyond: the end vertex's own
    assert ctl.command(N - 1, 0.3, 0.0, 0.0, 1.0).omega_ff_radps == pytest.approx(ff[N - 1])
