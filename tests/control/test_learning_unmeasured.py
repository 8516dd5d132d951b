"""A trial that measured no error at any vertex (a log repeat lost at every frame) has no
update to check: its convergence figures are not measured (NaN), never those of a
linearization about a speed no step measured."""

import math

import numpy as np
import pandas as pd

from vtr_cli.control.learning import update
from vtr_cli.control.lifted import PlantModel
from vtr_cli.model.memory import Memory
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams


def _straight(n: int) -> Vertices:
    x = np.arange(n) * 0.2
    return Vertices.planar(np.arange(n) * 200_000_000, x, x, np.zeros(n), np.zeros(n))


def test_a_trial_lost_at_every_step_has_no_convergence_figures():
    n = 80
    v = _straight(n)
    nan = np.full(40, np.nan)
    steps = pd.DataFrame({"vertex": 0, "status": "lost", "speed_mps": nan,
                          "lateral_error_m": nan, "heading_error_rad": nan,
                          "ilc_lateral_error_m": nan, "ilc_heading_error_rad": nan})
    empty = np.full(n, np.nan)
    r = update(Memory("m", 0, np.zeros(n), empty, empty, empty), 1, steps, v,
               ControllerParams(), IlcParams(), PlantModel(), learn=False, safe=False,
               history_m=[], speeds_mps=[math.nan])
    assert math.isnan(r.check.spectral_radius) and math.isnan(r.check.max_singular_value)
    assert not r.check.diverges and not r.refused
