"""Reading a file vtr is given: a regular file only, opened without blocking, without following
a link at the last step, without leaving its folder, and of a bounded size, all checked before
a byte is read.

Every file vtr reads from a map (``map.json``, ``vertices.csv``, ``steps.csv``,
``summary.json``, ``tuning.json``, keyframe and experience blocks), a dataset (EuRoC
``sensor.yaml`` / ``data.csv`` / ground truth, KITTI text files and images) or an option
(``--calib``, ``--params``, a scenario) is opened here: a FIFO in its place would block
``open`` or ``read`` forever (a ``repeat`` holding the map's lock), a device would never end,
and a link could lead out of the map or dataset.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from vtr_cli.errors import VtrError

_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)


def inside(path: Path | str, root: Path | str) -> bool:
    """``path``, every link on the way resolved, lies below the folder ``root`` (resolved)."""
    return os.path.realpath(path).startswith(os.path.realpath(root).rstrip(os.sep) + os.sep)


def open_regular(path: Path | str, what: str, limit: int, error: type[VtrError],
                 root: Path | str | None = None,
                 missing: str = "no such file; check the path",
                 folder: str = "folder") -> BinaryIO:
    """``path`` opened for reading (binary), once it is known to be a regular file of at most
    ``limit`` bytes, and, with ``root`` (the map or dataset folder), to lie inside ``root``
    however links resolve.

    The path is resolved first (a link the user named as an option is followed to what it
    names; a link out of ``root`` is refused), then opened with ``O_NOFOLLOW | O_NONBLOCK``
    (so neither a link swapped in meanwhile nor a FIFO can make vtr follow or wait) and
    checked with ``fstat`` on the open descriptor, the file actually read. ``what`` names the
    kind of file in messages (``vertices table``), ``folder`` the kind of ``root`` (``dataset
    folder``). Raises ``error`` with a one-line message naming ``path``: ``missing`` when
    there is no such file.
    """
    if root is not None and not inside(path, root):
        raise error(f"{path}: a link out of the {folder} {root}; vtr reads only the "
                    f"{folder}'s own files (copy the {what} into it)")
    real = os.path.realpath(path)
    try:
        fd = os.open(real, _FLAGS)
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: not a regular file (a FIFO, device or folder); the {what} "
                        "is a file")
        if st.st_size > limit:
            raise error(f"{path}: {st.st_size} bytes exceeds vtr's limit of {limit} bytes for "
                        f"a {what}; the file is damaged or crafted")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: Path | str, what: str, limit: int, error: type[VtrError],
                 root: Path | str | None = None,
                 missing: str = "no such file; check the path",
                 folder: str = "folder") -> bytes:
    """The bytes of ``path`` as :func:`open_regular` checks it (never more than ``limit``,
    even when the file grows while it is read)."""
    with open_regular(path, what, limit, error, root, missing, folder) as f:
        # read(n) allocates n bytes up front: ask for what fstat says, then for any growth
        parts = [f.read(os.fstat(f.fileno()).st_size + 1)]
        size = len(parts[0])
        while parts[-1] and size <= limit:
            parts.append(f.read(min(limit + 1 - size, 1 << 20)))
            size += len(parts[-1])
        data = b"".join(parts)
    if len(data) > limit:
        raise error(f"{path}: grew past vtr's limit of {limit} bytes for the {what} while it "
                    "was read; the file is damaged or crafted")
    return data


def read_regular_text(path: Path | str, what: str, limit: int, error: type[VtrError],
                      root: Path | str | None = None,
                      missing: str = "no such file; check the path",
                      folder: str = "folder") -> str:
    """The UTF-8 text of ``path`` as :func:`read_regular` reads it."""
    data = read_regular(path, what, limit, error, root, missing, folder)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text; the {what} is a text file") from None
