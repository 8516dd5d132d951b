"""Marks: the full-count variants run only with VTR_TEST_ALL=1 (make test-all)."""

import os

import pytest

FULL = os.environ.get("VTR_TEST_ALL") == "1"  # make test-all: the full-count variants too


def full_only(covered_by: str):
    """The mark of a full-count variant (minutes: a longer route, more seeds) run only with
    VTR_TEST_ALL=1 (``make test-all``); ``covered_by`` names the default test of the same
    behaviour, which the skip reason says."""
    return pytest.mark.skipif(not FULL, reason=f"full-count variant of {covered_by}: "
                                               "VTR_TEST_ALL=1 (make test-all)")


def full_only_seeds(*seeds: int) -> list:
    """Other seeds of a test whose sample-seed case (``None``) runs by default: parameters
    marked :func:`full_only`."""
    return [pytest.param(s, marks=full_only("its sample-seed case [None]")) for s in seeds]
