"""The real ``vtr`` command in a subprocess, and the check of its one-line errors."""

import os
import subprocess
import sys
from pathlib import Path

VTR = Path(sys.executable).with_name("vtr")


def vtr(*args, cwd=None) -> subprocess.CompletedProcess:
    """``vtr ARGS`` run as a user runs it (the venv's entry point, else ``python -m vtr_cli``),
    its output captured as text; matplotlib without a display."""
    cmd = [str(VTR)] if VTR.exists() else [sys.executable, "-m", "vtr_cli"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, cwd=cwd,
                          env=os.environ | {"MPLBACKEND": "Agg"}, timeout=300)


def one_line_error(p: subprocess.CompletedProcess, code: int, *fragments: str) -> None:
    """``p`` exited ``code`` with exactly one ``vtr: error:`` line holding every fragment, no
    traceback, and nothing on stderr but ``vtr:`` lines."""
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("vtr: error: ")]
    assert len(errors) == 1 and "Traceback" not in p.stderr, p.stderr
    assert all(ln.startswith("vtr: ") for ln in lines), p.stderr  # the rest: log lines
    for f in fragments:
        assert f in errors[0], errors[0]
