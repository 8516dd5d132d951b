"""Scenario texts the tests share: the small scenario, a seed swapped, the routes of the
learning goals and those goals."""

import re

SMALL_SCENARIO = """\
name = "small"
seed = 7
[path]
segments = [[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]
teach_speed_mps = 0.4
[robot]
control_rate_hz = 10
lag_s = 0.3
delay_s = 0.1
yaw_gain = 0.9
understeer = 0.5
max_yaw_rate_dps = 60
[[zones]]
kind = "side-slope"
from_m = 3.0
to_m = 6.0
slope_deg = 12.0
[localization]
lateral_noise_m = 0.005
heading_noise_deg = 0.2
[repeat]
speed_mps = 0.5
start_lateral_offset_m = 0.1
"""


def with_seed(text: str, seed: int) -> str:
    """Scenario text with another top-level seed."""
    return re.sub(r"(?m)^seed = \d+", f"seed = {seed}", text, count=1)


RANDOM = SMALL_SCENARIO.replace("""[[zones]]
kind = "side-slope"
from_m = 3.0
to_m = 6.0
slope_deg = 12.0""", """[[zones]]
kind = "side-slope"
from_m = 1.0
to_m = 9.0
slope_deg = 15.0
random = true""").replace("start_lateral_offset_m = 0.1", "start_lateral_offset_m = 0.0")


GOAL_M = 0.10  # issue 14: every law, past the start blend, trials 6-10
GOAL_NORM_OPTIMAL_M = 0.05  # issue 14: norm-optimal


# a Husky-like robot on a winding 45 m route: tighter bends than the samples (up to 0.4 1/m,
# 23 deg/s at 1.0 m/s), a moderate side-slope falling to the left across a bend, and sand
UNSEEN_WINDING = """\
name = "unseen-winding-slope"
seed = 5
[path]
segments = [[6.0, 0.0], [4.0, -0.35], [3.0, 0.0], [5.0, 0.2], [4.0, 0.0], [3.0, 0.4],
            [5.0, -0.15], [4.0, 0.0], [4.0, -0.3], [7.0, 0.0]]
teach_speed_mps = 0.3
[robot]
control_rate_hz = 10
lag_s = 0.35
delay_s = 0.1
yaw_gain = 0.85
understeer = 0.4
max_yaw_rate_dps = 60
[[zones]]
kind = "side-slope"
from_m = 20.0
to_m = 29.0
slope_deg = -9.0
ramp_m = 2.0
[[zones]]
kind = "sand"
from_m = 12.0
to_m = 22.0
yaw_gain = 0.8
speed_gain = 0.92
[localization]
lateral_noise_m = 0.005
heading_noise_deg = 0.2
[repeat]
speed_mps = 1.0
start_lateral_offset_m = 0.1
"""


# a heavy robot (more delay and lag, strong understeer, a 50 deg/s limit) on a gentle 60 m
# route: a slope across a right bend and a gravel patch
UNSEEN_HEAVY = """\
name = "unseen-gentle-heavy"
seed = 11
[path]
segments = [[10.0, 0.0], [8.0, 0.12], [6.0, 0.0], [6.0, -0.18], [10.0, 0.0], [8.0, 0.1],
            [12.0, 0.0]]
teach_speed_mps = 0.35
[robot]
control_rate_hz = 10
lag_s = 0.45
delay_s = 0.2
yaw_gain = 0.8
understeer = 0.6
max_yaw_rate_dps = 50
accel_mps2 = 0.4
slope_yaw_per_m = 1.0
[[zones]]
kind = "side-slope"
from_m = 24.0
to_m = 34.0
slope_deg = 7.0
ramp_m = 2.5
[[zones]]
kind = "sand"
from_m = 40.0
to_m = 52.0
yaw_gain = 0.85
speed_gain = 0.95
[localization]
lateral_noise_m = 0.005
heading_noise_deg = 0.2
[repeat]
speed_mps = 1.0
start_lateral_offset_m = 0.1
corridor_m = 0.5
"""


ROUTES = {"exp2": None, "unseen-winding": UNSEEN_WINDING, "unseen-heavy": UNSEEN_HEAVY}


# a straight 90 m taught at 4 m/s and recorded at 0.1 Hz: frames 40 m apart, more than one
# frame's travel that load_map accepts between two vertices (MAX_FRAME_TRAVEL_M, 30 m)
FAST_SCENARIO = SMALL_SCENARIO.replace(
    "segments = [[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]\nteach_speed_mps = 0.4",
    "segments = [[90.0, 0.0]]\nteach_speed_mps = 4.0")
