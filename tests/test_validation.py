"""The validation module's one rule of "did you mean ...?" (vtr_cli.validation.nearest)."""

import pytest

from vtr_cli import validation as sc


@pytest.mark.parametrize(("key", "known", "meant"), [
    ("ILC", ("controller", "ilc", "plant"), "ilc"),
    ("Gamma_U", ("gamma_h", "gamma_l", "gamma_u"), "gamma_u"),
    ("MAP_ID", ("map_id", "trial", "ilc"), "map_id"),
])
def test_a_key_differing_in_case_only_names_the_key_it_spells(key, known, meant):
    """A key typed in other case is the known key it spells: difflib's ratio compared the
    characters as they are, so "[ILC]" shared none with "ilc" and a --params file was told
    to mean [controller]."""
    assert sc.nearest(key, known) == meant


def test_the_nearest_key_still_prefers_the_longer_common_start():
    assert sc.nearest("fx", ("fy_px", "fx_px")) == "fx_px"
    assert sc.nearest("fx", ("FY_PX", "fx_px")) == "fx_px"
