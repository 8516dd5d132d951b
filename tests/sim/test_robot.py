import math

import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.sim.robot import Robot, RobotState
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import RobotParams, Zone, parse_scenario
from vtr_cli.sim.terrain import Terrain


def params(**kw) -> RobotParams:
    base = dict(control_rate_hz=10, lag_s=0.3, delay_s=0.1, yaw_gain=1.0, understeer=0.0,
                max_yaw_rate_dps=60, accel_mps2=10.0)
    return RobotParams(**(base | kw))


def flat(length=200.0) -> Terrain:
    return Terrain(build_route(((length, 0.0),)), ())


def test_delay_then_first_order_lag():
    robot = Robot(params(), flat())
    st = robot.step(0.5, 0.2)
    assert st.yaw_rate_radps == 0.0  # one step (0.1 s) of pure delay
    st = robot.step(0.5, 0.2)
    assert st.yaw_rate_radps == pytest.approx(0.2 * (1 - math.exp(-0.1 / 0.3)), rel=1e-9)
    for _ in range(100):
        st = robot.step(0.5, 0.2)
    assert st.yaw_rate_radps == pytest.approx(0.2, rel=1e-6)


def test_turning_efficiency_and_understeer():
    robot = Robot(params(yaw_gain=0.8, understeer=0.5), flat())
    for _ in range(200):
        st = robot.step(1.0, 0.3)
    assert st.speed_mps == pytest.approx(1.0)
    assert st.yaw_rate_radps == pytest.approx(0.3 * 0.8 / 1.5, rel=1e-6)


def test_side_slope_yaws_and_slips_downhill():
    route = build_route(((30.0, 0.0),))
    terrain = Terrain(route, (Zone("side-slope", 0.0, 30.0, slope_deg=15.0, ramp_m=0.0),))
    robot = Robot(params(slope_yaw_per_m=0.8, slope_slip=0.05), terrain,
                  RobotState(1.0, 0.0, 0.0))
    for _ in range(20):
        st = robot.step(0.5, 0.0)
    # + slope falls away to the right of the route: the robot turns and slides right
    assert st.yaw_rad < -0.01
    assert st.y_m < -0.005


def test_zone_is_a_place_not_a_time():
    route = build_route(((30.0, 0.0),))
    zone = Zone("sand", 5.0, 25.0, yaw_gain=0.5, speed_gain=0.5, width_m=2.0, ramp_m=0.0)
    terrain = Terrain(route, (zone,))
    # queried as a robot drives: in order along the route
    assert terrain.at(2.0, 0.0).speed_gain == 1.0
    assert terrain.at(10.0, 0.5).speed_gain == 0.5
    assert terrain.at(10.2, 3.0).speed_gain == 1.0  # beside the corridor: not in the sand
    ramped = Terrain(route, (Zone("sand", 5.0, 25.0, yaw_gain=0.5, ramp_m=2.0),))
    assert ramped.at(6.0, 0.0).yaw_gain == pytest.approx(0.75)  # half way up its ramp


def test_route_ends_where_the_segments_say():
    sc = parse_scenario(SMALL_SCENARIO)
    r = build_route(sc.segments)
    assert r.length_m == pytest.approx(9.0)
    # 3 m straight, a 3 m arc of curvature 0.3 (0.9 rad), then 3 m straight
    assert r.yaw_rad[-1] == pytest.approx(0.9)
    x_arc = 3.0 + math.sin(0.9) / 0.3
    y_arc = (1 - math.cos(0.9)) / 0.3
    assert r.x_m[-1] == pytest.approx(x_arc + 3.0 * math.cos(0.9))
    assert r.y_m[-1] == pytest.approx(y_arc + 3.0 * math.sin(0.9))
