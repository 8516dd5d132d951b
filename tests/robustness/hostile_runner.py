"""Runs vtr command lines for the hostile corpus and reports each one's exit code, output and
peak memory (the child's own maximum resident set, from ``wait4``).

``python -m tests.robustness.hostile_runner CASES.json OUT_DIR ROOT [--exec]``: CASES.json is a
list of {"id", "args"}; the results are printed as one JSON list, each with what changed under
ROOT (every input and every "outside" file of the corpus) while the case ran. By default vtr
is imported once and each case runs in a forked child of this process (tens of milliseconds a
case, and the peak includes the imported modules the child inherits); ``--exec`` starts each
case as a fresh ``vtr`` process instead, as a user would (the full run, VTR_TEST_ALL=1).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

TIMEOUT_S = 60.0  # issue 29: every case ends within this; a case still running is killed


def _wait(pid: int, timeout_s: float = TIMEOUT_S) -> tuple[int, float]:
    """Wait for the child ``pid`` at most ``timeout_s``, then kill it (a blocked read of a
    FIFO, a run that never ends): (exit code, -9 when killed; peak MB)."""
    deadline = time.monotonic() + timeout_s
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status), usage.ru_maxrss / 1024.0
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            _, status, usage = os.wait4(pid, 0)
            return os.waitstatus_to_exitcode(status), usage.ru_maxrss / 1024.0
        time.sleep(0.02)


def _child(args: list[str]) -> int:
    from vtr_cli.cli import main

    try:
        main(args=args, prog_name="vtr")
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def run_forked(args: list[str], out: Path, err: Path) -> tuple[int, float]:
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: its stdout/stderr to the files, its exit code vtr's
        code = 99
        try:
            for fd, path in ((1, out), (2, err)):
                f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                os.dup2(f, fd)
                os.close(f)
            code = _child(args)
        except BaseException:  # what vtr let escape: the test fails on the traceback
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    return _wait(pid)


def run_exec(args: list[str], out: Path, err: Path,
             timeout_s: float = TIMEOUT_S) -> tuple[int, float]:
    vtr = Path(sys.executable).with_name("vtr")
    cmd = [str(vtr)] if vtr.exists() else [sys.executable, "-m", "vtr_cli"]
    with open(out, "wb") as fo, open(err, "wb") as fe:
        p = subprocess.Popen([*cmd, *args], stdout=fo, stderr=fe, stdin=subprocess.DEVNULL)
        rc, peak_mb = _wait(p.pid, timeout_s)
        p.returncode = rc
    return rc, peak_mb


def snapshot(root: Path) -> dict[str, tuple]:
    """Every file, folder and link under ``root`` (not followed): kind, mode, size, mtime."""
    seen = {}
    for dirpath, dirs, files in os.walk(root):
        for name in (*dirs, *files):
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            link = os.readlink(p) if os.path.islink(p) else None
            seen[os.path.relpath(p, root)] = (st.st_mode, st.st_size, st.st_mtime_ns, link)
    return seen


def changes(before: dict[str, tuple], after: dict[str, tuple]) -> list[str]:
    return sorted(f"{'+' if k not in before else '-' if k not in after else '~'}{k}"
                  for k in before.keys() | after.keys() if before.get(k) != after.get(k))


def record_results(suite: str, results: list[dict]) -> None:
    """Append each case's id, exit code, seconds and peak (MB) to the JSON-lines file
    ``VTR_HOSTILE_TABLE`` names, when set (``bench/hostile_table.py`` writes its table from
    it)."""
    target = os.environ.get("VTR_HOSTILE_TABLE")
    if not target:
        return
    with open(target, "a") as f:
        for r in results:
            f.write(json.dumps({"suite": suite, "id": r["id"], "rc": r["rc"],
                                "seconds": r.get("time_s", r.get("seconds")),
                                "peak_mb": r["peak_mb"]}) + "\n")


def main() -> None:
    cases = json.loads(Path(sys.argv[1]).read_text())
    out_dir = Path(sys.argv[2])
    root = Path(sys.argv[3])
    fresh = "--exec" in sys.argv[4:]
    if not fresh:  # imported once, before the forks
        import vtr_cli.cli  # noqa: F401
        import vtr_cli.commands.convert  # noqa: F401
        import vtr_cli.commands.export_path  # noqa: F401
        import vtr_cli.commands.info  # noqa: F401
        import vtr_cli.commands.repeat  # noqa: F401
        import vtr_cli.commands.report  # noqa: F401
        import vtr_cli.commands.teach  # noqa: F401
    results = []
    before = snapshot(root)
    for case in cases:
        out, err = out_dir / f"{case['id']}.out", out_dir / f"{case['id']}.err"
        t0 = time.monotonic()
        rc, peak_mb = (run_exec if fresh else run_forked)(case["args"], out, err)
        seconds = time.monotonic() - t0
        after = snapshot(root)
        results.append({"id": case["id"], "rc": rc, "peak_mb": peak_mb, "seconds": seconds,
                        "changed": changes(before, after),
                        "stdout": out.read_text(errors="replace"),
                        "stderr": err.read_text(errors="replace")})
        before = after
    print(json.dumps(results))


if __name__ == "__main__":
    main()
