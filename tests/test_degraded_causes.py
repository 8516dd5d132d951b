"""The words of a degraded repeat's causes (``degraded.repeat_causes``) name what happened to
the trial's source: a log that ends short of the route ran out of frames, not of time."""

import numpy as np
import pandas as pd

from vtr_cli.degraded import repeat_causes
from vtr_cli.model.vertices import Vertices


def _vertices(n: int = 10) -> Vertices:
    x = np.arange(n) * 0.2
    return Vertices.planar(np.arange(n) * 200_000_000, x, x, np.zeros(n), np.zeros(n))


def _steps(status: str) -> pd.DataFrame:
    return pd.DataFrame({"step": [0, 1], "vertex": [2, 4], "status": ["localized", status]})


def test_a_log_that_ends_short_of_the_route_is_said_to_end():
    causes = repeat_causes({"completed": False, "log": "/data/repeat.mcap"},
                           _steps("localized"), _vertices())
    assert causes[0].startswith("route not finished (the log ended): stopped at vertex 4")


def test_a_simulated_trial_stopped_short_ran_out_of_time():
    causes = repeat_causes({"completed": False}, _steps("localized"), _vertices())
    assert causes[0].startswith("route not finished (out of time)")
    lost = repeat_causes({"completed": False, "log": "/r.mcap"}, _steps("lost"), _vertices())
    assert lost[0].startswith("route not finished (the robot was lost)")


def test_pairs_left_out_of_stamp_order_are_not_called_corrupt():
    """``skipped_messages`` of a log repeat counts the pairs whose stamp is not after the one
    before (docs/FORMAT.md) with the corrupt messages: the cause names both."""
    causes = repeat_causes({"skipped_messages": 26, "log": "/r.mcap"}, _steps("localized"),
                           _vertices())
    assert causes == ["26 messages skipped (corrupt, or pairs out of stamp order)"]
