"""``vtr ilc check`` recomputes the check the update made."""

import pytest

from vtr_cli.commands.ilc_check import IlcCheckConfig, ilc_check
from vtr_cli.commands.repeat import RepeatConfig, repeat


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


def test_a_trial_stored_before_the_gain_speed_is_checked_with_the_gains_as_given(
        small_map, small_scenario):
    """Summaries written before ``gain_speed_mps`` existed learned with eq. (2)'s gains as
    given at any speed: the check reads them so (at the small scenario's 0.5 m/s the
    scheduled lookahead would be 7 vertices, not 5)."""
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.table import dump_json
    from vtr_cli.store.trials import SUMMARY_FILE, read_summary, trial_dir

    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=1))
    now = ilc_check(IlcCheckConfig(small_map, 1))
    vmap = load_map(small_map)
    doc = read_summary(vmap, 1)
    doc.pop("sha256", None)
    doc["ilc_params"] = {k: v for k, v in doc["ilc_params"].items() if k != "gain_speed_mps"}
    doc = {k: (None if isinstance(v, float) and v != v else v) for k, v in doc.items()}
    (trial_dir(vmap, 1) / SUMMARY_FILE).write_text(dump_json(doc))
    old = ilc_check(IlcCheckConfig(small_map, 1))
    assert old.ilc_params["gain_speed_mps"] == 0.0 and now.ilc_params["gain_speed_mps"] == 0.35
    assert old.spectral_radius != pytest.approx(now.spectral_radius, rel=1e-6)


def test_an_unmeasured_check_is_no_verdict_of_marginal():
    """NaN figures (no vertex learned: a route shorter than eq. (3)'s ramp, a trial lost
    throughout) are not measured: neither 'marginal' nor 'does not converge'."""
    import math

    from vtr_cli.commands.ilc_check import verdict
    from vtr_cli.control.convergence import ConvergenceCheck

    assert verdict(ConvergenceCheck(math.nan, math.nan, 2, 0)) == "not measured (no vertex learned)"
    assert verdict(ConvergenceCheck(1.02, 1.1, 2, 1)).startswith("marginal")
    assert verdict(ConvergenceCheck(1.2, 1.3, 2, 1)) == "does not converge"
