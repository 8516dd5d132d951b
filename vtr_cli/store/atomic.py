"""Crash-safe writes: everything goes to a temporary sibling first, then is renamed into place.

A rename within one file system is atomic, so a reader (or a process started after a crash)
sees either the old file or folder or the complete new one, never a half-written one.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from vtr_cli.errors import OutputExistsError

TMP_PREFIX = ".tmp-"
_UMASK = os.umask(0)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK  # what open() would give; mkstemp alone gives 0600
DIR_MODE = 0o777 & ~_UMASK  # what mkdir() would give; mkdtemp alone gives 0700
# what mkstemp / mkdtemp put after the prefix: 8 of these characters
_RANDOM = r"[a-z0-9_]{8}"


def temp_prefix(name: str) -> str:
    """The prefix of this process's staged temporaries of ``name``: ``.tmp-NAME-PID-``."""
    return f"{TMP_PREFIX}{name}-{os.getpid()}-"


def fsync_dir(path: Path) -> None:
    """fsync a folder, so that renames into it survive a power cut."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), dir=path.parent)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def fsync_tree(root: Path) -> None:
    """fsync every file and folder below ``root`` (before it is renamed into place)."""
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(Path(dirpath))


RENAME_EXCHANGE = 2
AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the system or the file system cannot."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    if fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def staged_dir(final: Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``final``; on success it replaces ``final`` atomically.

    An existing ``final`` is swapped with the new one in one atomic exchange where the system
    can (Linux), else renamed aside first; it is removed only after the new one is in place. On
    an exception the temporary folder is removed and ``final`` is left untouched.
    """
    final = Path(final)
    remove_dead_temps(final.parent, final.name)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(final.name), dir=final.parent))
    try:
        os.chmod(tmp, DIR_MODE)  # the folder it becomes follows the umask, like its files
        yield tmp
        swap_in(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def swap_in(tmp: Path, final: Path) -> None:
    """Put the complete folder ``tmp`` in place of ``final`` (:func:`staged_dir`'s last step:
    one atomic exchange where the system can, else ``final`` renamed aside first), then delete
    the old one."""
    fsync_tree(tmp)
    if final.exists() and _exchange(tmp, final):  # tmp now holds the old folder
        fsync_dir(final.parent)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    old = None
    if final.exists():
        old = final.parent / f"{TMP_PREFIX}old-{final.name}-{os.getpid()}"
        os.replace(final, old)
    os.replace(tmp, final)
    fsync_dir(final.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_replaceable(folder: Path, belongs: Callable[[Path], bool], what: str,
                      not_folder_fix: str) -> None:
    """Refuse to replace ``folder`` (``--out DIR --force``, by :func:`staged_dir`) unless it is
    a real folder that is empty or holds only files ``belongs`` accepts (never a link or a
    folder inside): vtr never deletes a folder of other files. ``what``: the kind of folder
    it may replace (``a report folder``)."""
    if folder.is_symlink() or not folder.is_dir():
        raise OutputExistsError(f"{folder}: exists and is not a folder; {not_folder_fix}")
    other = [p.name for p in sorted(folder.iterdir())
             if not (p.is_file() and not p.is_symlink() and belongs(p))]
    if other:
        raise OutputExistsError(f"{folder}: holds {other[0]!r}, not {what}; --force replaces "
                                f"only {what}, give a new folder as --out")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's, and alive
        return True
    return True


def _ours(p: Path) -> bool:
    """``p`` is a file or folder (not a link) owned by this user: something vtr may delete."""
    try:
        st = p.lstat()
    except FileNotFoundError:
        return False
    return not stat.S_ISLNK(st.st_mode) and st.st_uid == os.geteuid()


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _staged_pattern(suffix: str = "") -> re.Pattern:
    return re.compile(re.escape(TMP_PREFIX) + r"(?P<name>.+)-(?P<pid>\d+)-" + _RANDOM
                      + re.escape(suffix))


def dead_staged_dirs(folder: Path, name: str) -> list[Path]:
    """The folders :func:`staged_dir` staged for ``folder / name`` whose process is gone (a
    killed write; :func:`remove_dead_temps` deletes them), oldest process first."""
    found = []
    for p in Path(folder).glob(f"{TMP_PREFIX}{name}-*"):
        m = _staged_pattern().fullmatch(p.name)
        if m and m["name"] == name and _ours(p) and p.is_dir() and not _alive(int(m["pid"])):
            found.append((int(m["pid"]), p))
    return [p for _, p in sorted(found)]


def remove_dead_temps(folder: Path, name: str | None = None, suffix: str = "") -> list[Path]:
    """Delete the staged leftovers (``.tmp-NAME-PID-XXXXXXXX[suffix]``, exactly as
    :func:`staged_dir` and the log writer name them) whose process is gone: a killed write.

    ``name`` None matches any name. Only what matches the pattern exactly, is not a link and
    belongs to this user is deleted; a live writer's leftovers are left alone (the name
    ``run-2024`` is never read as ``run`` of process 2024). A killed fallback swap's
    ``.tmp-old-NAME-PID`` is put back when ``NAME`` is missing. Returns what was removed.
    """
    folder = Path(folder)
    staged = _staged_pattern(suffix)
    old = re.compile(re.escape(TMP_PREFIX) + r"old-(?P<name>.+)-(?P<pid>\d+)")
    removed = []
    for p in sorted(folder.glob(TMP_PREFIX + "*")):
        m = staged.fullmatch(p.name) or old.fullmatch(p.name)
        if (m is None or (name is not None and m["name"] != name) or not _ours(p)
                or _alive(int(m["pid"]))):
            continue
        if m.re is old and not (folder / m["name"]).exists():
            os.replace(p, folder / m["name"])  # killed between the two renames: the old one
            fsync_dir(folder)
            continue
        _remove(p)
        removed.append(p)
    return removed
