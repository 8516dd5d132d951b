"""An advisory lock per map, so two vtr processes never write one map at once.

The lock file lies beside the map (``PARENT/.NAME.lock``), not inside it: ``teach --force``
swaps the whole map folder, and a lock inside it would be swapped away from under a waiting
``repeat``. The file exists only while the lock is held (the holder deletes it on release); a
process that locked a file its previous holder has since deleted notices and locks anew.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import stat
import time
from collections.abc import Iterator
from pathlib import Path

from vtr_cli.errors import LockError

_log = logging.getLogger(__name__)
_POLL_S = 0.05


def lock_path(map_dir: Path) -> Path:
    """The lock file of the map at ``map_dir`` (the same for every spelling of the path)."""
    real = Path(os.path.realpath(map_dir))
    return real.parent / f".{real.name}.lock"


def _open(path: Path, map_dir: Path) -> int:
    """Open (or create) the lock file, never through a link, and only a regular file."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
                     | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise LockError(f"{path}: the lock file of {map_dir} is a symbolic link; remove the "
                            "link (vtr never writes through one)") from None
        raise LockError(f"{map_dir}: cannot open the map's lock file {path} "
                        f"({exc.strerror}); check the permissions of its folder") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise LockError(f"{path}: the lock file of {map_dir} is not a regular file; remove it")
    return fd


def _same_file(fd: int, path: Path) -> bool:
    """``fd`` is still the file at ``path`` (its holder did not delete it meanwhile)."""
    try:
        st = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)


def _acquire(path: Path, map_dir: Path, wait_s: float, wait_option: str | None) -> int:
    deadline = time.monotonic() + wait_s
    said = False
    while True:
        fd = _open(path, map_dir)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another"
            os.close(fd)
            if time.monotonic() >= deadline:
                hint = f" (or pass {wait_option} SECONDS)" if wait_option else ""
                raise LockError(f"{map_dir}: in use by vtr process {holder}; wait for it to "
                                f"finish{hint}, then run again") from None
            if not said:  # a wait is never silent: the user learns what the run waits on
                _log.info("%s: in use by vtr process %s; waiting up to %g s for it",
                          map_dir, holder, wait_s)
                said = True
            time.sleep(_POLL_S)
            continue
        if _same_file(fd, path):
            return fd
        os.close(fd)  # locked a file its holder had just deleted: take the new one


@contextlib.contextmanager
def map_lock(map_dir: Path, wait_s: float = 0.0, wait_option: str | None = None
             ) -> Iterator[None]:
    """Hold the exclusive lock of the map at ``map_dir`` (which need not exist yet); if
    another process holds it, wait up to ``wait_s`` seconds for it (polling, saying so once),
    then refuse (LockError); the refusal suggests ``wait_option`` (the caller's option that
    waits, e.g. ``--wait``) only when the command has one.

    The lock is an ``flock``: the kernel drops it when the holder exits, even on SIGKILL, so a
    crashed run never leaves a map locked (only, at worst, an unlocked lock file).
    """
    path = lock_path(map_dir)
    fd = _acquire(path, Path(map_dir), wait_s, wait_option)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        if _same_file(fd, path):
            with contextlib.suppress(OSError):
                os.unlink(path)  # still locked by us: no one else holds this file
        os.close(fd)
