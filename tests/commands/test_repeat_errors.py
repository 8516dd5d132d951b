"""A repeat refused before it starts: vision on a map without keyframes."""

from __future__ import annotations

import pytest


def test_vision_repeat_on_a_map_without_keyframes_is_a_localization_error(small_scenario,
                                                                          tmp_path):
    """``vtr repeat --sim S --map M --localization vision`` on a map taught in the simulator
    (no keyframes) ended in an AttributeError traceback: the keypoint-placement check read
    ``keyframes.get`` before VisionLocalizer's own refusal, which names the map."""
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.errors import LocalizationError

    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=small_scenario))
    with pytest.raises(LocalizationError, match="the map has no keyframes"):
        repeat(RepeatConfig(map_dir=tmp_path / "m", trial=1, scenario_path=small_scenario,
                            localization="vision"))
