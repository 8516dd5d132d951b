"""What a run will hold in memory, estimated before any work (from the scenario of a
simulated pass, from the log and the map of a log repeat: one estimate for both), and checked
against vtr's memory budget.

A scenario's values are each within their own bounds, yet together they can ask for more than
a machine holds: ``ground_res_m = 0.005`` is 16 times the ground texture's cells,
``control_rate_hz = 1000`` at 0.01 m/s a million steps over 10 m, ``vertex_spacing_m = 1e-4``
a lifted band of 30,000 x 30,000 entries over 3 m. The estimate counts the things that grow
with the run (texture cells, steps, vertices, the lifted band, the map's blocks a repeat on a
log keeps), each at what it takes a unit, and the largest names the key or option to change in
a one-line error.
"""

from __future__ import annotations

from dataclasses import dataclass

from vtr_cli.control.lifted import (
    MAX_HORIZON_S,
    MIN_SPACING_M,
    SERIES_ENTRY_BYTES,
    band_chunk,
)

# every run's peak (normal runs included) stays under 300 MB; of that, the process
# with numpy, OpenCV, pandas and the log libraries loaded takes about 100 MB (vtr info peaks
# at 103 MB) before any work
MEMORY_BUDGET_BYTES = 300 * 2**20
PROCESS_BYTES = 112 * 2**20
WORK_BYTES = MEMORY_BUDGET_BYTES - PROCESS_BYTES
# a ground texture cell: the shading holds two float32 ground-sized arrays (the light and the
# shadow mask, or the lit ground) besides the world's, the lit and the shade uint8 copies
TEXTURE_CELL_BYTES = 4 + 4 + 1 + 1 + 1
# a control step: its StepRow of 25 Python numbers (900 B measured), its row of the table
# (25 x 8 B) and of the CSV text it is written as (about 400 B)
STEP_BYTES = 1536
# a vertex: its row of the vertex table and of the per-vertex arrays of ILC and the check
VERTEX_BYTES = 512
BAND_ENTRY_BYTES = 16  # the lifted band: (lateral, heading) float64 per vertex pair


@dataclass(frozen=True)
class Cost:
    """The estimate's parts (bytes), with the keys that set each."""

    texture: float
    steps: float
    band: float
    cache: float = 0.0

    def total(self) -> float:
        return self.texture + self.steps + self.band + self.cache


def run_cost(length_m: float, spacing_m: float, speed_mps: float, rate_hz: float,
             texture_cells: int = 0, *, steps: float | None = None,
             vertices: float | None = None, cache_bytes: float = 0.0) -> Cost:
    """What one pass over a route of ``length_m`` takes: its ``texture_cells`` (0: no camera),
    its control steps at ``rate_hz`` and ``speed_mps`` (``steps``: as counted, one a frame of a
    log), and its vertices every ``spacing_m`` (``vertices``: as a map holds them) with the
    lifted band of the learning update and the convergence check (each response followed at
    most :data:`MAX_HORIZON_S`, the vertices it reaches, and the time series of the responses
    stepped together at the control rate); ``cache_bytes``: the map's blocks a repeat keeps."""
    steps = length_m / speed_mps * rate_hz + 1 if steps is None else steps
    vertices = length_m / spacing_m + 1 if vertices is None else vertices
    reach = min(vertices, MAX_HORIZON_S * speed_mps / max(spacing_m, MIN_SPACING_M) + 2)
    horizon = int(MAX_HORIZON_S * rate_hz) + 1
    series = min(vertices, band_chunk(horizon)) * (horizon + 1) * SERIES_ENTRY_BYTES
    return Cost(texture_cells * TEXTURE_CELL_BYTES, steps * STEP_BYTES,
                vertices * (VERTEX_BYTES + reach * BAND_ENTRY_BYTES) + series, cache_bytes)


def _mb(n: float) -> str:
    return f"{n / 2**20:,.0f} MB"


def budget_problem(cost: Cost, keys: dict[str, tuple[str, str]]) -> str | None:
    """None when ``cost`` fits :data:`WORK_BYTES`; else a sentence naming what takes most
    (``texture``, ``steps``, ``band`` or ``cache``) with ``keys[part]``: the key(s) or
    option that set it and the fix (a part ``keys`` lacks costs nothing in that run)."""
    if cost.total() <= WORK_BYTES:
        return None
    part = max(keys, key=lambda p: getattr(cost, p))
    what = {"texture": "the ground texture", "steps": "the control steps",
            "band": "the vertices and the lifted model over them",
            "cache": "the map's keyframe and experience blocks it keeps"}[part]
    key, fix = keys[part]
    return (f"{key}: {what} would take about {_mb(getattr(cost, part))} "
            f"({_mb(cost.total())} in all), beyond vtr's memory budget of "
            f"{_mb(WORK_BYTES)} for a run's work; {fix}")
