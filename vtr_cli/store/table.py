"""Versioned documents: JSON files and CSV tables that name their format and version.

Two layouts of table, both plain CSV with a header row, floats written with ``repr`` precision
(a table round-trips exactly):

- **header line** (vertices, memories, steps before vtr-steps v2): the first line is
  ``# {"format": NAME, "version": N, ...}``, the rest the CSV (pandas: ``skiprows=1``);
- **sidecar** (steps from vtr-steps v2 on): the CSV alone, so that pandas, spreadsheets and
  PlotJuggler read it as it is, and beside it ``<stem>.meta.json``, a versioned JSON document
  with the format, version, metadata and the ``csv_sha256`` of the CSV.

Writers add a ``sha256`` of the content (a table's CSV body; a JSON document's canonical text
without that key), and readers check it when present, so a garbled byte, or a table edited since
it was written, is an error, never a silently different value. Readers refuse a newer version
(written by a newer vtr) or another format, and then a header key or a column their format
version does not name, naming the nearest known one.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtr_cli import validation as sc
from vtr_cli.errors import VtrError, quoted
from vtr_cli.store.atomic import atomic_write_text
from vtr_cli.store.regular import read_regular_text

# pandas < 3 parses floats with a fast, not always exact, parser unless asked; 3 is exact
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
# a document vtr reads whole (map.json, summary.json, tuning.json, a scenario or --params file)
# takes a few KB, a scenario of scenario.MAX_SEGMENTS segments about 300 KB; parsed JSON takes
# up to 70 times its text (a list of empty objects), so this keeps a crafted one under 100 MB.
# An experiences index, larger, passes its own limit.
MAX_DOCUMENT_BYTES = 1 << 20
# a table's (vertices.csv, steps.csv) body: 20 km of route (scenario.MAX_ROUTE_M) is 100,000
# vertices at 0.2 m and about 300 B a row; a trial's steps at 10 Hz and 0.5 m/s about 400,000
MAX_TABLE_BYTES = 256 << 20
# a table's header line (the column names): what the longest format names takes, many times
MAX_HEADER_CHARS = 64 << 10


def _beyond_int64(value: Any) -> bool:
    """A table cell that is an integer no int64 column can hold."""
    if isinstance(value, int):  # pandas keeps such a cell as a Python int
        return not INT64_MIN <= value <= INT64_MAX
    text = value.strip() if isinstance(value, str) else ""
    digits = text.lstrip("+-")
    return digits.isdigit() and (len(digits) > 19 or not INT64_MIN <= int(text) <= INT64_MAX)


_EXACT_FLOATS = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}


def dump_table(format_name: str, version: int, meta: dict[str, Any], frame: pd.DataFrame) -> str:
    """The text of a versioned table."""
    body = frame.to_csv(index=False, lineterminator="\n")
    header = json.dumps({"format": format_name, "version": version, **meta,
                         "sha256": _sha256(body)}, sort_keys=True)
    return "# " + header + "\n" + body


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def jsonable(value: Any) -> Any:
    """``value`` as strict JSON (RFC 8259) holds it: NaN and infinities (unknown, not measured)
    become null, NumPy scalars and arrays plain numbers and lists, tuples lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def dumps_strict(value: Any, **kwargs: Any) -> str:
    """JSON text any strict parser reads: non-finite numbers written as null."""
    return json.dumps(jsonable(value), allow_nan=False, **kwargs)


def _canonical(doc: dict) -> str:
    # documents written before null replaced NaN hold NaN: their checksums were of that text
    return json.dumps({k: v for k, v in doc.items() if k != "sha256"}, sort_keys=True,
                      allow_nan=True)


def dump_json(doc: dict) -> str:
    """The text of a versioned JSON document, with the checksum of its content (strict JSON:
    an unknown number is null)."""
    doc = jsonable(doc)
    return dumps_strict({**doc, "sha256": _sha256(_canonical(doc))}, indent=2,
                        sort_keys=True) + "\n"


def sidecar_path(path: Path) -> Path:
    """The metadata document beside a sidecar table: ``steps.csv`` -> ``steps.meta.json``."""
    path = Path(path)
    return path.with_name(path.stem + ".meta.json")


def write_table(
    path: Path, format_name: str, version: int, meta: dict[str, Any], frame: pd.DataFrame,
    sidecar: bool = False,
) -> None:
    """Write a versioned table atomically: with its header line, or (``sidecar``) as plain CSV
    with its metadata and checksum in ``<stem>.meta.json`` beside it."""
    if not sidecar:
        atomic_write_text(path, dump_table(format_name, version, meta, frame))
        return
    body = frame.to_csv(index=False, lineterminator="\n")
    atomic_write_text(path, body)
    atomic_write_text(sidecar_path(path), dump_json({
        "format": format_name, "version": version, **meta, "table": Path(path).name,
        "columns": list(map(str, frame.columns)), "csv_sha256": _sha256(body)}))


def _check_header(path: Path, first: str, format_name: str, max_version: int,
                  error: type[VtrError]) -> dict:
    if len(first) > MAX_HEADER_CHARS:  # bounded before it is parsed
        raise error(f"{path}: header line of {len(first)} characters, beyond vtr's limit of "
                    f"{MAX_HEADER_CHARS}; the table is damaged or crafted (re-create it)")
    try:
        if not first.startswith("# "):
            raise ValueError
        meta = json.loads(first[2:])
    except (ValueError, RecursionError):  # RecursionError: nested past the parser
        raise error(f"{path}: not a {format_name} table (no format header line)") from None
    return check_format(path, meta, format_name, max_version, error)


def check_format(path: Path, doc: Any, format_name: str, max_version: int,
                 error: type[VtrError]) -> dict:
    """Check a document's ``format`` name and ``version``; return it, or raise ``error``."""
    if not isinstance(doc, dict) or doc.get("format") != format_name:
        found = doc.get("format") if isinstance(doc, dict) else None
        raise error(f"{path}: holds {found!r}, expected {format_name!r}")
    version = doc.get("version")
    if type(version) is not int or version < 1:  # a bool (an int subclass) is no version
        raise error(f"{path}: bad format version {version!r}")
    if version > max_version:
        raise error(
            f"{path}: {format_name} version {version} is newer than this vtr reads "
            f"(up to {max_version}): written by a newer vtr; upgrade vtr"
        )
    return doc


def read_text(path: Path, error: type[VtrError], missing: str,
              limit: int = MAX_DOCUMENT_BYTES, what: str = "document",
              root: Path | None = None) -> str:
    """A UTF-8 file's text, read as :func:`vtr_cli.store.regular.read_regular_text` checks it
    (a regular file of at most ``limit`` bytes, inside ``root`` when given); ``error`` with
    ``missing`` (what to do) when it is not there."""
    return read_regular_text(path, what, limit, error, root, missing)


def read_json(path: Path, format_name: str, max_version: int, error: type[VtrError],
              fix: str, limit: int = MAX_DOCUMENT_BYTES) -> dict:
    """Read a versioned JSON document of at most ``limit`` bytes; ``fix`` says how to repair a
    missing or damaged one."""
    text = read_text(path, error, f"missing; {fix}", limit)
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:  # RecursionError: nested past the parser
        raise error(f"{path}: damaged ({exc}); {fix}") from None
    doc = check_format(path, doc, format_name, max_version, error)
    if "sha256" in doc and doc["sha256"] != _sha256(_canonical(doc)):
        raise error(f"{path}: damaged (checksum mismatch); {fix}")
    return doc


def _check_columns(path: Path, line: str | None, required: tuple[str, ...],
                   known: tuple[str, ...], error: type[VtrError],
                   names: list[str] | None = None) -> None:
    """The column names (of the CSV header ``line``, or ``names``) are known ones, none twice,
    and the ``required`` ones are there. The header line is checked before the table is parsed:
    a parser makes a column of every name, so a header of 200,000 names took gigabytes."""
    if names is None:
        if len(line) > MAX_HEADER_CHARS:
            raise error(f"{path}: column header of {len(line)} characters, beyond vtr's limit "
                        f"of {MAX_HEADER_CHARS}; the table is damaged or crafted (re-create it)")
        try:
            names = next(csv.reader([line]), [])
        except csv.Error as exc:
            raise error(f"{path}: damaged table ({exc}); re-create it") from None
    for col in names:
        if col not in known:
            raise error(f"{path}: unknown column {quoted(col)} (did you mean "
                        f"{sc.nearest(col, known)!r}?); re-create it")
    if len(set(names)) != len(names):
        raise error(f"{path}: damaged table, a column named twice; re-create it")
    missing = [c for c in required if c not in names]
    if missing:
        raise error(f"{path}: damaged table, columns missing: {', '.join(missing)}")


def read_table(
    path: Path,
    format_name: str,
    max_version: int,
    required: tuple[str, ...],
    error: type[VtrError],
    optional: tuple[str, ...] = (),
    meta_fields: dict[str, sc.Check] | None = None,
) -> tuple[dict, pd.DataFrame]:
    """Read a versioned table; check its header (against ``meta_fields``, when given: a key of
    neither it nor :data:`schema.DOCUMENT_KEYS` is refused), that the ``required`` columns are
    there and that it has no column of neither ``required`` nor ``optional``."""
    text = read_text(path, error, "missing; the folder is incomplete (re-create it)",
                     MAX_TABLE_BYTES, "table")
    first, _, body = text.partition("\n")
    if first.startswith("# "):
        meta = _check_header(Path(path), first, format_name, max_version, error)
        if "sha256" in meta and meta["sha256"] != _sha256(body):
            raise error(f"{path}: damaged or truncated (checksum mismatch); re-create it")
    else:  # plain CSV: the format, version and checksum are in the sidecar
        side = sidecar_path(path)
        if not side.exists():
            _check_header(Path(path), first, format_name, max_version, error)
        meta = read_json(side, format_name, max_version, error,
                         "the folder is incomplete (re-create it)")
        body = text
        if "sha256" not in meta:  # written with both checksums always: one gone is damage
            raise error(f"{side}: damaged (no checksum); re-create it")
        if meta.get("csv_sha256") != _sha256(body):
            raise error(f"{path}: damaged, truncated or edited since it was written (checksum "
                        f"in {side.name} differs); re-create it")
    if meta_fields is not None:
        where = str(path if first.startswith("# ") else sidecar_path(path))
        sc.check_document(meta, {}, meta_fields, where, error, "re-create it")
    known = (*required, *optional)
    _check_columns(Path(path), body.partition("\n")[0], required, known, error)
    try:
        frame = pd.read_csv(io.StringIO(body), **_EXACT_FLOATS)
    except (ValueError, pd.errors.ParserError) as exc:
        raise error(f"{path}: damaged table ({exc}); re-create it") from None
    _check_columns(Path(path), None, required, known, error, list(map(str, frame.columns)))
    for col in frame.columns:  # integers beyond int64 (read as uint64 or text) overflow later
        values = frame[col]
        if values.dtype == np.uint64 and int(values.max()) > INT64_MAX or (
                values.dtype == object and values.map(_beyond_int64).any()):
            raise error(f"{path}: column {col}: an integer outside the 64-bit range "
                        f"({INT64_MIN} to {INT64_MAX}); the table is damaged or edited")
    if "rows" in meta and meta["rows"] != len(frame):
        raise error(f"{path}: truncated: {len(frame)} of {meta['rows']} rows; re-create it")
    return meta, frame
