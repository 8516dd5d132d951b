"""An advisory lock per map folder, so two vtr processes never write one map at once."""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

from vtr_cli.errors import LockError

LOCK_FILE = ".lock"


@contextlib.contextmanager
def map_lock(map_dir: Path, wait_s: float = 0.0) -> Iterator[None]:
    """Hold the exclusive lock of ``map_dir``; if another process holds it, wait up to
    ``wait_s`` seconds for it (polling), then refuse.

    The lock is an ``flock`` on ``MAP/.lock``: the kernel drops it when the holder exits, even on
    SIGKILL, so a crashed run never leaves a map locked.
    """
    path = Path(map_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise LockError(f"{map_dir}: cannot open the map's lock file ({exc.strerror})") from None
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another"
                    raise LockError(
                        f"{map_dir}: in use by vtr process {holder}; wait for it to finish "
                        f"(or pass --wait SECONDS), then run again") from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)
