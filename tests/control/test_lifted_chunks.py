"""The lifted band's responses are stepped in chunks whose time series fit a byte bound at any
control rate (a log repeat at 1000 Hz held 60 s x 1000 Hz of series for 2,048 responses at
once), and the chunking changes no entry of the band."""

import numpy as np

from vtr_cli.control import lifted
from vtr_cli.control.lifted import PlantModel, band_chunk, lifted_band
from vtr_cli.params import ControllerParams


def test_the_series_of_a_chunk_fit_the_bound_at_any_rate():
    for rate_hz in (10.0, 100.0, 1000.0):
        horizon = int(lifted.MAX_HORIZON_S * rate_hz) + 1
        n = band_chunk(horizon)
        assert 1 <= n <= lifted.BAND_CHUNK
        assert n * (horizon + 1) * lifted.SERIES_ENTRY_BYTES <= lifted.SERIES_BYTES
    assert band_chunk(601) == lifted.BAND_CHUNK  # 10 Hz for 60 s: the chunk as before


def test_the_band_is_the_same_in_chunks_of_one(monkeypatch):
    n = 40
    args = (np.full(n, 0.2), np.full(n, 0.5), np.zeros(n), ControllerParams(),
            PlantModel(50.0, 0.1, 0.2))
    whole = lifted_band(*args)
    monkeypatch.setattr(lifted, "SERIES_BYTES", 1)  # every response on its own
    assert band_chunk(10) == 1
    np.testing.assert_array_equal(lifted_band(*args), whole)
