"""Repeat on a recorded stereo log (``vtr repeat LOG --map DIR --trial N``): the log as the
one step loop's frame source and plant, in ``vtr_cli.loop.logsource``; here the names the
repeat command and the tests know it by."""

from __future__ import annotations

from vtr_cli.loop.logsource import LogRun, check_same_rectification, drive_log, frozen
from vtr_cli.loop.states import START_SEARCH, search_stride

__all__ = ["START_SEARCH", "LogRun", "check_same_rectification", "drive_log", "frozen",
           "search_stride"]
