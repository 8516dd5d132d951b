"""The log repeat's loop imports nothing from the simulator (issue 26): a recorded log is a
frame source and plant of its own, not the simulator's with the robot taken out."""

from __future__ import annotations

import subprocess
import sys


def test_the_log_loop_imports_nothing_from_the_simulator():
    code = ("import sys, vtr_cli.logrepeat, vtr_cli.loop.logsource; "
            "print(sorted(m for m in sys.modules if m.startswith('vtr_cli.sim')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
