"""``vtr ilc check`` recomputes the check the update made."""

import pytest

from vtr_cli.ilccheck import IlcCheckConfig, ilc_check
from vtr_cli.repeat import RepeatConfig, repeat


@pytest.mark.parametrize("law", ["p", "norm-optimal"])
def test_ilc_check_reproduces_the_stored_radius(small_map, small_scenario, law):
    """The stored trial's figures, recomputed from its summary and step table: the same
    errors (the ILC's, without the steps that did not teach), the same start vertex, the same
    plant. Only float noise may differ."""
    runs = [repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=t,
                                law=law)) for t in (1, 2)]
    for t, r in zip((1, 2), runs, strict=True):
        c = ilc_check(IlcCheckConfig(small_map, t))
        assert c.spectral_radius == pytest.approx(r.convergence_spectral_radius, rel=1e-9)
        assert c.max_singular_value == pytest.approx(r.convergence_max_singular_value, rel=1e-9)
