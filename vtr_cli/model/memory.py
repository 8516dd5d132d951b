"""The ILC memory: the feedforward learned per vertex and the errors it was learned from."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Memory:
    """The ILC memory: one feedforward yaw rate per vertex (rad/s).

    ``trial`` is the trial it was learned from (0: the empty memory of a new map);
    ``lateral_error_m`` / ``heading_error_rad`` are that trial's per-vertex errors (NaN where
    not measured) that the update used; ``speed_mps`` the speed each vertex's feedforward was
    learned at (NaN: unknown, applied as is at any speed; ``control.feedforward``).
    """

    map_id: str
    trial: int
    omega_ff_radps: np.ndarray
    lateral_error_m: np.ndarray
    heading_error_rad: np.ndarray
    speed_mps: np.ndarray
    law: str = "p"
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def empty(cls, map_id: str, n_vertices: int) -> Memory:
        """The memory of a map no trial has taught yet: no feedforward, nothing measured."""
        nan = np.full(n_vertices, np.nan)
        return cls(map_id, 0, np.zeros(n_vertices), nan, nan.copy(), nan.copy())
