"""Type checks of the JSON documents vtr reads back (map.json, summary.json, table headers).

A document may be well-formed JSON, carry the right format name and version (and no checksum,
which the format allows) and still hold a string where a number belongs: every reader checks its
document against a schema here, in one place per format, so that such a file is a one-line error
naming the file and the field rather than a traceback somewhere later.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

Check = Callable[[Any], bool]


def number(v: Any) -> bool:
    """A finite int or float (JSON has no NaN; bool is not a number here)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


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
    """An object whose listed ``fields``, where present, pass their checks (others are not
    checked); :func:`check_document` names the inner field that fails."""
    def ok(v: Any) -> bool:
        return isinstance(v, dict) and _first_bad(v, fields) is None
    ok.__name__ = "an object"
    ok.fields = fields  # type: ignore[attr-defined]
    return ok


def positive(v: Any) -> bool:
    return number(v) and v > 0


def count(v: Any) -> bool:
    """An integer >= 0."""
    return integer(v) and v >= 0


def positive_count(v: Any) -> bool:
    """An integer > 0 (a size in pixels)."""
    return integer(v) and v > 0


_NAMES = {number: "a number", number_or_null: "a number or null", integer: "an integer",
          text: "a string", flag: "true or false", mapping: "an object", texts: "a list of strings",
          positive: "a positive number", count: "an integer >= 0",
          positive_count: "a positive integer"}


def _name(check: Check) -> str:
    return _NAMES.get(check, check.__name__)


def check_document(doc: Mapping[str, Any], required: Mapping[str, Check],
                   optional_fields: Mapping[str, Check], where: str, error: type[Exception],
                   fix: str) -> None:
    """Raise ``error`` naming ``where`` and the first field that is missing or of a wrong type.

    Fields of neither mapping are not checked (later minor versions may add fields)."""
    for key in required:
        if key not in doc:
            raise error(f"{where}: damaged (no {key!r}); {fix}")
    bad = _first_bad(doc, {**required, **optional_fields})
    if bad is not None:
        key, value, check = bad
        raise error(f"{where}: damaged ({key!r} is {value!r:.40}, not {_name(check)}); {fix}")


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
