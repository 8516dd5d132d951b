"""Type checks of the JSON documents vtr reads back (map.json, summary.json, table headers).

A document may be well-formed JSON, carry the right format name and version (and no checksum,
which the format allows) and still hold a string where a number belongs: every reader checks its
document against a schema here, in one place per format, so that such a file is a one-line error
naming the file and the field rather than a traceback somewhere later. A key a schema does not
name is refused too, naming the nearest known key: within a format version vtr only ever wrote
the keys named here, so an unknown one is a typo or a crafted file, never to be ignored (a newer
version is refused before, as written by a newer vtr: ``table.check_format``).
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Callable, Mapping
from typing import Any

Check = Callable[[Any], bool]
# the latest stamp a log holds: a ROS 2 time stamp's seconds are an int32
# (builtin_interfaces/Time); a stamp is never before the epoch. A vertex's or step's stamp
# outside 0 to this is refused on read (export would fail to write it, or write nonsense)
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000
# the keys of every versioned document besides its schema's (its format, version and checksum)
DOCUMENT_KEYS = ("format", "version", "sha256")


# the magnitude of a number a document or a table may hold (a stamp in ns is an integer, checked
# on its own): no quantity vtr writes comes near it in its unit (lengths within a 20 km route,
# times within MAX_STAMP_NS, 2.1e9 s), and it leaves float64 room for every square, sum and
# span a reader takes (report's axes overflowed on a figure of 1.7e308)
MAX_NUMBER = 1e15


def number(v: Any) -> bool:
    """A finite int or float of magnitude at most :data:`MAX_NUMBER` (JSON has no NaN; bool is
    not a number here)."""
    return (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            and abs(v) <= MAX_NUMBER)


def number_or_null(v: Any) -> bool:
    """A finite number, or null (vtr writes null for a figure that was not measured)."""
    return v is None or number(v)


def integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def text(v: Any) -> bool:
    return isinstance(v, str)


def flag(v: Any) -> bool:
    return isinstance(v, bool)


def mapping(v: Any) -> bool:
    return isinstance(v, dict)


def optional(check: Check) -> Check:
    def ok(v: Any) -> bool:
        return v is None or check(v)
    ok.__name__ = f"null or {_name(check)}"
    return ok


def numbers(n: int) -> Check:
    """A list of exactly ``n`` finite numbers."""
    def ok(v: Any) -> bool:
        return isinstance(v, list) and len(v) == n and all(number(x) for x in v)
    ok.__name__ = f"list of {n} numbers"
    return ok


def texts(v: Any) -> bool:
    """A list of strings."""
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def record(fields: Mapping[str, Check]) -> Check:
    """An object whose listed ``fields``, where present, pass their checks; :func:`check_document`
    names the inner field that fails, or an inner key not listed."""
    def ok(v: Any) -> bool:
        return isinstance(v, dict) and _first_bad(v, fields) is None
    ok.__name__ = "an object"
    ok.fields = fields  # type: ignore[attr-defined]
    return ok


def positive(v: Any) -> bool:
    return number(v) and v > 0


def within(minimum: float, maximum: float, above: bool = False) -> Check:
    """A finite number from ``minimum`` to ``maximum`` (``above``: greater than ``minimum``)."""
    def ok(v: Any) -> bool:
        return number(v) and (v > minimum if above else v >= minimum) and v <= maximum
    ok.__name__ = f"a number {'>' if above else '>='} {minimum:g} and <= {maximum:g}"
    return ok


def count(v: Any) -> bool:
    """An integer >= 0."""
    return integer(v) and v >= 0


def positive_count(v: Any) -> bool:
    """An integer > 0 (a size in pixels)."""
    return integer(v) and v > 0


# a plain JSON number, as str() of a Python int or float writes one: float() and int() take
# more (blanks around it, "1_0", "+5", "5.", non-ASCII digits), which no vtr writes
_INTEGER_TEXT = re.compile(r"-?(?:0|[1-9][0-9]*)")
_NUMBER_TEXT = re.compile(_INTEGER_TEXT.pattern + r"(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")


def integer_text(v: Any) -> bool:
    """A string holding a plain decimal integer (a value of MCAP metadata, which holds
    strings)."""
    return isinstance(v, str) and _INTEGER_TEXT.fullmatch(v) is not None


def number_text(v: Any) -> bool:
    """A string holding a plain, finite JSON number (a value of MCAP metadata)."""
    return (isinstance(v, str) and _NUMBER_TEXT.fullmatch(v) is not None
            and math.isfinite(float(v)))


def json_object_text(v: Any) -> bool:
    """A string holding a JSON object (a value of MCAP metadata); one nested past the parser's
    recursion limit is none."""
    import json

    try:
        return isinstance(v, str) and isinstance(json.loads(v), dict)
    except (ValueError, RecursionError):
        return False


def one_of(*values: str) -> Check:
    """One of the strings ``values``."""
    def ok(v: Any) -> bool:
        return v in values
    ok.__name__ = " or ".join(repr(x) for x in values)
    return ok


def hex_digest(n: int) -> Check:
    """A string of ``n`` lowercase hexadecimal digits (a SHA-256's 64)."""
    def ok(v: Any) -> bool:
        return isinstance(v, str) and len(v) == n and all(c in "0123456789abcdef" for c in v)
    ok.__name__ = f"{n} hexadecimal digits"
    return ok


_NAMES = {number: f"a number within +-{MAX_NUMBER:g}",
          number_or_null: f"a number within +-{MAX_NUMBER:g} or null", integer: "an integer",
          text: "a string", flag: "true or false", mapping: "an object", texts: "a list of strings",
          positive: "a positive number", count: "an integer >= 0",
          positive_count: "a positive integer", integer_text: "a string of an integer",
          number_text: "a string of a number", json_object_text: "a string of a JSON object"}


def _name(check: Check) -> str:
    return _NAMES.get(check, check.__name__)


def check_document(doc: Mapping[str, Any], required: Mapping[str, Check],
                   optional_fields: Mapping[str, Check], where: str, error: type[Exception],
                   fix: str, document: bool = True) -> None:
    """Raise ``error`` naming ``where`` and the first key of neither mapping (nor, for a
    ``document``, :data:`DOCUMENT_KEYS`; inside a :func:`record`, not its fields) with the
    nearest known key, or the first field that is missing or of a wrong type."""
    fields = {**required, **optional_fields}
    if (odd := first_unknown(doc, fields, DOCUMENT_KEYS if document else ())) is not None:
        key, near = odd
        raise error(f"{where}: unknown key {key!r} (did you mean {near!r}?); {fix}")
    for key in required:
        if key not in doc:
            raise error(f"{where}: damaged (no {key!r}); {fix}")
    bad = _first_bad(doc, fields)
    if bad is not None:
        key, value, check = bad
        raise error(f"{where}: damaged ({key!r} is {value!r:.40}, not {_name(check)}); {fix}")


def nearest(key: str, known) -> str:
    """The known key most like ``key`` (difflib's ratio, ties to the longer common start:
    ``fx`` is ``fx_px``, not ``fy_px``); some key whatever the likeness, "" of none."""
    def likeness(k: str) -> tuple[float, int]:
        return (difflib.SequenceMatcher(None, str(key), k).ratio(),
                len(os.path.commonprefix([str(key), k])))
    return max(sorted(known), key=likeness, default="")


def first_unknown(doc: Mapping[str, Any], fields: Mapping[str, Check], extra: tuple = (),
                  prefix: str = "") -> tuple[str, str] | None:
    """The first key of ``doc`` that is neither in ``fields`` nor ``extra`` (inside a present
    :func:`record` field, one not among its fields, named ``outer.inner``), with the nearest
    known key; None when all are known."""
    known = (*fields, *extra)
    for key in doc:
        if key not in known:
            return f"{prefix}{key}", nearest(key, known)
    for key, check in fields.items():
        inner = getattr(check, "fields", None)
        if inner is not None and isinstance(doc.get(key), dict):
            if (odd := first_unknown(doc[key], inner, (), f"{prefix}{key}.")) is not None:
                return odd
    return None


def _first_bad(doc: Mapping[str, Any], fields: Mapping[str, Check],
               prefix: str = "") -> tuple[str, Any, Check] | None:
    """The first present field of ``fields`` that fails its check (inside a :func:`record`, its
    inner field, named ``outer.inner``): (name, value, check); None when all pass."""
    for key, check in fields.items():
        if key not in doc:
            continue
        inner = getattr(check, "fields", None)
        if inner is not None and isinstance(doc[key], dict):
            if (bad := _first_bad(doc[key], inner, f"{prefix}{key}.")) is not None:
                return bad
        elif not check(doc[key]):
            return f"{prefix}{key}", doc[key], check
    return None
