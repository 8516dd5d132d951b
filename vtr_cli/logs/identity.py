"""Which log a trial ran on or recorded: what its summary keeps of the log (path, size,
modification time), and the check that the log at that path is still it."""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vtr_cli.errors import LogError
from vtr_cli.logs.reader import resolve_log

log = logging.getLogger(__name__)


def log_identity(key: str, path: Path) -> dict[str, Any]:
    """What a summary records of the log a trial ran on (``key`` ``log``) or recorded
    (``record``): its absolute path (a relative one would be taken from wherever a later command
    runs), the total size of its files and their latest modification time, by which
    :func:`trial_log` tells that it is still that log."""
    stats = [f.stat() for f in resolve_log(Path(path)).files]
    return {key: str(Path(path).resolve()), f"{key}_size_bytes": sum(s.st_size for s in stats),
            f"{key}_mtime_ns": max(s.st_mtime_ns for s in stats)}


def trial_log(summary: dict[str, Any], trial: int) -> Path | None:
    """The log trial ``trial`` recorded (``record``) or ran on (``log``), checked against what
    its summary recorded of it (:func:`log_identity`). None when the summary names none or the
    log is gone (warned); a LogError naming the file and what changed when another log, or a
    changed one, lies at its path. Summaries written before the check: the path as it is
    (relative ones from the working directory), with a warning."""
    key = "record" if summary.get("record") else "log" if summary.get("log") else None
    if key is None:
        return None
    path = Path(summary[key])
    if not path.exists():
        log.warning("%s: the log of trial %d is not there; exported without images", path, trial)
        return None
    verb = "recorded" if key == "record" else "ran on"
    if f"{key}_size_bytes" not in summary:
        log.warning("%s: trial %d's summary was written before vtr recorded a log's absolute "
                    "path and size: the log cannot be checked%s; pass --no-images if it is not "
                    "the log trial %d %s", path, trial,
                    "" if path.is_absolute() else " (the path is taken from the working folder)",
                    trial, verb)
        return path
    now = log_identity(key, path)
    size, then = now[f"{key}_size_bytes"], summary[f"{key}_size_bytes"]
    if size != then:
        changed = f"{size} bytes, the trial's was {then} bytes"
    elif now[f"{key}_mtime_ns"] != summary[f"{key}_mtime_ns"]:
        changed = (f"modified {_utc(now[f'{key}_mtime_ns'])}, the trial's was last modified "
                   f"{_utc(summary[f'{key}_mtime_ns'])}")
    else:
        return path
    raise LogError(f"{path}: not the log trial {trial} {verb} ({changed}); put that log back, "
                   "or pass --no-images to export without its images")


def _utc(ns: int) -> str:
    """``ns`` since 1970 as a UTC date, or as it is when no date is that far (a crafted one)."""
    try:
        return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="seconds")
    except (OverflowError, ValueError, OSError):
        return f"{ns} ns after 1970"
