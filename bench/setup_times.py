"""How long the README's set-up takes here (``make setup-times``): figures, nothing asserted.

A fresh clone of the repository's committed state in a temporary folder, then, timed one after
another as a newcomer runs them: the virtual environment with vtr installed, ``vtr --help`` (the
start-up every command pays), the first teach from the sample log (Python writes its bytecode
caches on first use) and a second, ``make demo-truth`` and ``make demo``. ``--readme README.md``
rewrites the README's set-up block with the figures and copies the demo report's
learning figure to ``docs/img/demo-error-vs-trial.png``; without it they are only printed.
"""

from __future__ import annotations

import argparse
import datetime
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SETUP_START = "<!-- setup times: start"
SETUP_END = "<!-- setup times: end -->"
FIGURE = Path("docs") / "img" / "demo-error-vs-trial.png"
# what is timed, in the order a newcomer runs it: (command, what it does)
STEPS = (
    ("make .venv/.installed-stamp", "the virtual environment, vtr and its dependencies"),
    (".venv/bin/vtr --help", "start-up: what every vtr command pays before it works"),
    (".venv/bin/vtr teach sample_data/exp1-teach.mcap --map first-teach",
     "the first teach from a log (Python writes its bytecode caches)"),
    (".venv/bin/vtr teach sample_data/exp1-teach.mcap --map second-teach",
     "the same teach again"),
    ("make demo-truth", "experiment 1, 6 trials localized from the simulator's truth"),
    ("make demo", "experiment 1 recorded, taught by VO, 6 trials with vision in the loop"),
)


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    return f"{int(seconds // 60)} min {round(seconds % 60):02d} s"


def run(clone: Path) -> list[str]:
    """The block's lines: each step of :data:`STEPS` run in ``clone``, with its wall time."""
    lines = []
    width = max(len(c) for c, _ in STEPS)
    for cmd, what in STEPS:
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, shell=True, cwd=clone, capture_output=True, text=True,
                              env=os.environ | {"MPLBACKEND": "Agg"})
        dt = time.perf_counter() - t0
        if proc.returncode not in (0, 3):
            raise SystemExit(f"{cmd} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
        line = f"{cmd:<{width}}  {_duration(dt):>10}  {what}"
        print(line, flush=True)
        lines.append(line)
    return lines


def main(argv: list[str] | None = None) -> int:
    """Time :data:`STEPS` in a fresh clone; with ``--readme`` rewrite the block and the figure."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench import write_readme  # bench/bench.py: the one writer of every generated block

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=Path, help="rewrite this README's set-up block")
    args = parser.parse_args(argv)
    stamp = (f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d}, {os.cpu_count()} "
             f"cores, load average {os.getloadavg()[0]:.1f} at the start")
    with tempfile.TemporaryDirectory(prefix="vtr-setup-") as tmp:
        clone = Path(tmp) / "vtr"
        subprocess.run(["git", "clone", "--quiet", "--local", str(REPO), str(clone)], check=True)
        lines = run(clone)
        if args.readme is not None:
            write_readme(args.readme, lines, stamp, SETUP_START, SETUP_END)
            figure = REPO / FIGURE
            figure.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(clone / "demo_out" / "exp1-vision-report" / "error_vs_trial.png",
                            figure)
            print(f"rewrote the set-up block of {args.readme} and {FIGURE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
