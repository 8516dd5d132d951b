"""passed_while_lost without a Python loop (issue 17: 18 ms of the 25,000-vertex ILC update):
the same mask as its definition, on runs of lost steps going forward, backward and overlapping."""

import numpy as np

from vtr_cli.control.ilc import passed_while_lost


def by_definition(step_vertex, values, n):
    """Vertices strictly between the vertices of the measured steps around each lost run."""
    measured = [k for k, v in enumerate(values) if np.isfinite(v)]
    mask = np.zeros(n, dtype=bool)
    for a, b in zip(measured[:-1], measured[1:], strict=True):
        if b - a > 1:
            lo, hi = sorted((step_vertex[a], step_vertex[b]))
            mask[lo + 1:hi] = True
    return mask


def test_matches_the_definition_on_random_runs():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 60))
        steps = int(rng.integers(1, 120))
        vertex = np.clip(np.cumsum(rng.integers(-1, 4, steps)), 0, n - 1)
        values = np.where(rng.random(steps) < 0.3, np.nan, rng.normal(size=steps))
        np.testing.assert_array_equal(passed_while_lost(vertex, values, n),
                                      by_definition(vertex, values, n))


def test_a_lost_run_marks_the_vertices_it_passed():
    vertex = np.array([0, 1, 2, 5, 9, 10])
    values = np.array([0.1, 0.1, np.nan, np.nan, 0.2, 0.2])  # lost between vertices 1 and 9
    assert np.flatnonzero(passed_while_lost(vertex, values, 12)).tolist() == list(range(2, 9))
