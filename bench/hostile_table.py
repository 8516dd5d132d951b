"""The hostile-input table: every case of the two hostile suites and the normal runs, each as a
fresh ``vtr`` process, with its exit code, seconds and peak memory, written into
docs/design/hostile-inputs.md (``make hostile-table``; minutes: about 80 processes).

The suites are run by pytest with VTR_TEST_ALL=1 (each case a fresh ``vtr`` process, its peak
from ``wait4``) and VTR_HOSTILE_TABLE naming the file their results are appended to; the normal
runs (info, teach, repeat, export map, sim record, report on the sample data) by the same
runner. The machine's load average is written beside the table: the seconds are wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.helpers.hostile import PEAK_LIMIT_MB  # noqa: E402
from tests.robustness.hostile_runner import TIMEOUT_S, run_exec  # noqa: E402

SUITES = ["tests/robustness/test_hostile_corpus.py", "tests/robustness/test_hostile_logs.py"]
# the 60 s bound is the crafted cases'; a normal run's bound is its peak, and its time grows with
# the machine's load (sim record renders a camera for minutes on a loaded machine)
NORMAL_TIMEOUT_S = 1800.0
BEGIN = "<!-- hostile-table: begin (bench/hostile_table.py writes this block) -->"
END = "<!-- hostile-table: end -->"


def normal_runs(tmp: Path) -> list[tuple[str, list[str]]]:
    """The normal runs the issue's bound covers, in an order where each has its inputs."""
    s = REPO / "sample_data"
    m = tmp / "map"
    return [
        ("info exp1-teach.mcap", ["info", str(s / "exp1-teach.mcap")]),
        ("teach exp1-teach.mcap", ["teach", str(s / "exp1-teach.mcap"), "--map", str(m)]),
        ("repeat exp1-repeat.mcap", ["repeat", str(s / "exp1-repeat.mcap"), "--map", str(m),
                                     "--trial", "1"]),
        ("export map", ["export", "map", "--map", str(m), "--out", str(tmp / "map.mcap")]),
        ("sim record exp1-side-slope.toml", ["sim", "record", str(s / "exp1-side-slope.toml"),
                                             "--out", str(tmp / "rec.mcap")]),
        ("report", ["report", "--map", str(m), "--out", str(tmp / "report")]),
    ]


def run_normal(tmp: Path) -> list[dict]:
    out = []
    for name, args in normal_runs(tmp):
        t0 = time.monotonic()
        rc, peak = run_exec(args, tmp / "out.txt", tmp / "err.txt", NORMAL_TIMEOUT_S)
        out.append({"suite": "normal runs", "id": name, "rc": rc,
                    "seconds": time.monotonic() - t0, "peak_mb": peak})
        print(f"{name}: exit {rc}, {out[-1]['seconds']:.1f} s, {peak:.0f} MB", file=sys.stderr)
    return out


def run_suites(results: Path) -> int:
    env = os.environ | {"VTR_TEST_ALL": "1", "VTR_HOSTILE_TABLE": str(results),
                        "MPLBACKEND": "Agg"}
    p = subprocess.run([sys.executable, "-m", "pytest", "-n", "0", "-q", "-p",
                        "no:cacheprovider", *SUITES], cwd=REPO, env=env)
    return p.returncode


def over(r: dict) -> bool:
    """A run past its bound: the peak for every run, the time for a crafted case."""
    return r["peak_mb"] >= PEAK_LIMIT_MB or r["rc"] not in (0, 1, 2, 3) or (
        r["suite"] != "normal runs" and r["seconds"] > TIMEOUT_S)


def table(rows: list[dict]) -> str:
    lines = ["| suite | case | exit | seconds | peak MB |", "|---|---|---|---|---|"]
    for r in rows:
        flag = " (over)" if over(r) else ""
        lines.append(f"| {r['suite']} | {r['id']} | {r['rc']} | {r['seconds']:.1f} | "
                     f"{r['peak_mb']:.0f}{flag} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", type=Path, default=REPO / "docs" / "design" / "hostile-inputs.md")
    a = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="vtr-hostile-table-") as d:
        tmp = Path(d)
        results = tmp / "results.jsonl"
        rc = run_suites(results)
        rows = [json.loads(ln) for ln in results.read_text().splitlines()] \
            if results.exists() else []
        rows += run_normal(tmp)
    load_after = os.getloadavg()
    past = [r for r in rows if over(r)]
    block = "\n".join([
        BEGIN,
        f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {os.cpu_count()} cores, "
        f"load average {load_before[0]:.1f} before and {load_after[0]:.1f} after (wall seconds "
        f"grow with the load); {len(rows)} runs, {len(past)} over a bound "
        f"({TIMEOUT_S:.0f} s a crafted case, {PEAK_LIMIT_MB:.0f} MB every run, exit 0-3); "
        f"the suites' pytest exit code {rc}. "
        "Peak: the process's maximum resident set (`wait4`).",
        "",
        table(rows),
        END])
    doc = a.doc.read_text() if a.doc.exists() else ""
    if BEGIN in doc and END in doc:
        doc = doc[:doc.index(BEGIN)] + block + doc[doc.index(END) + len(END):]
    else:
        doc = (doc or HEADER) + block + "\n"
    a.doc.write_text(doc)
    print(f"wrote {a.doc}: {len(rows)} runs, {len(past)} over a bound", file=sys.stderr)
    sys.exit(1 if rc or past else 0)


HEADER = """# Hostile inputs: every case within its bounds

The hostile-input bound: every crafted case of the hostile suites
(`tests/robustness/test_hostile_corpus.py`, `tests/robustness/test_hostile_logs.py`) ends in at
most 60 s with exit 0-3, one line on stderr where it is an error, no traceback and a peak under
300 MB, normal runs included. The suites assert all of that; the table below is what one run
measured, each case as a fresh `vtr` process (VTR_TEST_ALL=1), written by
`bench/hostile_table.py` (`make hostile-table`), not by hand.

"""


if __name__ == "__main__":
    main()
