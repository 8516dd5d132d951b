"""The keypoint placement a map.json records: a crafted value is refused in one short line, an
old map's absence is a warning."""

from __future__ import annotations

import pytest


def test_a_crafted_keypoint_placement_is_refused_in_one_short_line():
    """map.json ``keyframes.keypoint_placement`` is the map's text: a 1 MB string was echoed
    whole into the refusal. The message names the file and the value's start; other types
    (a number, a list) are refused the same way."""
    from vtr_cli.errors import MapFormatError
    from vtr_cli.vision.features import placement_warning

    for crafted in ("x" * 1_000_000, 5, ["pyramid-grid"], {"a": 1}):
        with pytest.raises(MapFormatError, match=r"m/map\.json: keyframes\.keypoint_placement") \
                as err:
            placement_warning({"keypoint_placement": crafted}, "m/map.json")
        assert len(str(err.value)) < 400  # the message with 60 characters of the value
    old = {"format": "vtr-keyframes", "version": 2, "count": 3}  # taught before the field
    assert "teach the map again" in placement_warning(old, "m/map.json")  # a warning, no error
