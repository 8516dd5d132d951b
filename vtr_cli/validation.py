"""The one validation layer: the typed models of the documents and options vtr reads, checked
with pydantic, and the one rule that names the nearest known key.

A document may be well-formed JSON (or TOML), carry the right format name and version and still
hold a string where a number belongs: every reader checks it against its model here, so that
such a file is a one-line error naming the file and the key rather than a traceback later. A
model is a table of fields, each a :class:`Kind` (what pydantic checks, and how a message says
it: strict types, no bool for a number, no NaN or infinity, bounds as constraints); a
:func:`record` is a nested model. A key a model does not name is refused, naming the nearest
known key: within a format version vtr only ever wrote the keys named here, so an unknown one is
a typo or a crafted file, never to be ignored (a newer version is refused before, as written by
a newer vtr: ``table.check_format``).

pydantic is imported on the first check, not with this module (``vtr --help`` needs none), and
each model is built once. A pydantic ``ValidationError`` never leaves this module: its first
error (unknown keys first, then missing ones, then wrong values) becomes one line,
``WHERE: unknown key 'a.b' (did you mean 'c'?); FIX`` or ``WHERE: damaged ('a.b' is V, not
WHAT); FIX``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import os
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import annotated_types as at

# the latest stamp a log holds: a ROS 2 time stamp's seconds are an int32
# (builtin_interfaces/Time); a stamp is never before the epoch. A vertex's or step's stamp
# outside 0 to this is refused on read (export would fail to write it, or write nonsense)
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000
# the keys of every versioned document besides its model's (its format, version and checksum)
DOCUMENT_KEYS = ("format", "version", "sha256")
# the magnitude of a number a document or a table may hold (a stamp in ns is an integer, checked
# on its own): no quantity vtr writes comes near it in its unit (lengths within a 20 km route,
# times within MAX_STAMP_NS, 2.1e9 s), and it leaves float64 room for every square, sum and
# span a reader takes (report's axes overflowed on a figure of 1.7e308)
MAX_NUMBER = 1e15


def nearest(key: Any, known: Iterable[str]) -> str:
    """The known key most like ``key`` (difflib's ratio of the two in one case, then as they
    are: ``ILC`` is ``ilc``; ties to the longer common start: ``fx`` is ``fx_px``, not
    ``fy_px``); some key whatever the likeness, "" of none. The one rule of every "did you
    mean ...?" vtr prints."""
    typed = str(key)

    def likeness(k: str) -> tuple[float, float, int]:
        return (difflib.SequenceMatcher(None, typed.casefold(), k.casefold()).ratio(),
                difflib.SequenceMatcher(None, typed, k).ratio(),
                len(os.path.commonprefix([typed.casefold(), k.casefold()])))
    return max(sorted(known), key=likeness, default="")


class Kind:
    """A field's type: ``build()`` gives the annotation pydantic checks (called on first use,
    when pydantic is imported), ``says`` how a message names it (a string, or a function giving
    one). Called with a value: whether the value is of this kind."""

    def __init__(self, says: str | Callable[[], str], build: Callable[[], Any]):
        self._says, self.build = says, build

    @property
    def says(self) -> str:
        return self._says() if callable(self._says) else self._says

    @functools.cached_property
    def annotation(self) -> Any:
        return self.build()

    def __call__(self, value: Any) -> bool:
        return problem(self, value) is None


@functools.cache
def _adapter(kind: Kind) -> Any:
    from pydantic import TypeAdapter

    return TypeAdapter(kind.annotation)


def _number_type(*constraints: Any) -> Callable[[], Any]:
    def build() -> Any:
        from pydantic import AllowInfNan, Strict

        return typing.Annotated[(float, Strict(), AllowInfNan(False), at.Ge(-MAX_NUMBER),
                                 at.Le(MAX_NUMBER), *constraints)]
    return build


def _int_type(*constraints: Any) -> Callable[[], Any]:
    def build() -> Any:
        from pydantic import Strict

        return typing.Annotated[(int, Strict(), *constraints)]
    return build


def _simple(t: type) -> Callable[[], Any]:
    def build() -> Any:
        from pydantic import Strict

        return typing.Annotated[t, Strict()]
    return build


number = Kind(f"a number within +-{MAX_NUMBER:g}", _number_type())
integer = Kind("an integer", _int_type())
count = Kind("an integer >= 0", _int_type(at.Ge(0)))
positive_count = Kind("a positive integer", _int_type(at.Gt(0)))
positive = Kind("a positive number", _number_type(at.Gt(0)))
text = Kind("a string", _simple(str))
flag = Kind("true or false", _simple(bool))
mapping = Kind("an object", lambda: dict)
array = Kind("a list", lambda: list)
texts = Kind("a list of strings", lambda: list[text.annotation])


def optional(kind: Kind) -> Kind:
    """``kind``, or null."""
    return Kind(lambda: f"null or {kind.says}", lambda: kind.annotation | None)


number_or_null = Kind(f"a number within +-{MAX_NUMBER:g} or null",
                      lambda: number.annotation | None)


def numbers(n: int) -> Kind:
    """A list of exactly ``n`` finite numbers."""
    return Kind(f"list of {n} numbers",
                lambda: typing.Annotated[list[number.annotation], at.Len(n, n)])


def one_of(*values: str) -> Kind:
    """One of the strings ``values``."""
    return Kind(" or ".join(repr(x) for x in values), lambda: typing.Literal[values])


def satisfying(base: Kind, says: str | Callable[[], str], ok: Callable[[Any], bool]) -> Kind:
    """A value of ``base`` for which ``ok`` holds, named ``says`` in messages."""
    return Kind(says, lambda: typing.Annotated[base.annotation, at.Predicate(ok)])


def _predicate(says: str, ok: Callable[[str], bool]) -> Kind:
    return satisfying(text, says, ok)


def hex_digest(n: int) -> Kind:
    """A string of ``n`` lowercase hexadecimal digits (a SHA-256's 64)."""
    return _predicate(f"{n} hexadecimal digits",
                      lambda v: len(v) == n and all(c in "0123456789abcdef" for c in v))


# a plain JSON number, as str() of a Python int or float writes one: float() and int() take
# more (blanks around it, "1_0", "+5", "5.", non-ASCII digits), which no vtr writes
_INTEGER_TEXT = re.compile(r"-?(?:0|[1-9][0-9]*)")
_NUMBER_TEXT = re.compile(_INTEGER_TEXT.pattern + r"(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")


def _json_object(v: str) -> bool:
    try:
        return isinstance(json.loads(v), dict)
    except (ValueError, RecursionError):  # nested past the parser's recursion limit: none
        return False


# values of MCAP metadata, which holds strings
integer_text = _predicate("a string of an integer",
                          lambda v: _INTEGER_TEXT.fullmatch(v) is not None)
number_text = _predicate("a string of a number", lambda v: _NUMBER_TEXT.fullmatch(v) is not None
                         and math.isfinite(float(v)))
json_object_text = _predicate("a string of a JSON object", _json_object)


@functools.cache
def bounded(base: str, minimum: float | None = None, above: bool = False,
            maximum: float | None = None) -> Kind:
    """A number (``base`` "float") or an integer ("int") from ``minimum`` (``above``: greater
    than it) to ``maximum``, either None for no bound; one kind per bounds."""
    bounds = [b for b in ((at.Gt(minimum) if above else at.Ge(minimum))
                          if minimum is not None else None,
                          at.Le(maximum) if maximum is not None else None) if b is not None]
    return Kind(_SAYS[{"float": float, "int": int}[base]],
                (_number_type if base == "float" else _int_type)(*bounds))


# a pydantic error type -> what a value must be, with its context (the bound)
_MUST = {"greater_than": "> {gt:g}", "greater_than_equal": ">= {ge:g}",
         "less_than": "< {lt:g}", "less_than_equal": "<= {le:g}", "finite_number": "finite"}


def problem(kind: Kind, value: Any) -> str | None:
    """What is wrong with ``value`` as a ``kind``, as a scenario's message says it (``must be a
    number, got 'slow'``, ``must be >= 2, got 1``); None when it is one."""
    from pydantic import ValidationError

    try:
        _adapter(kind).validate_python(value, strict=True)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        must = _MUST.get(err["type"])
        return f"must be {must.format(**err.get('ctx', {})) if must else kind.says}, " \
               f"got {value!r}"
    return None


class Record(Kind):
    """A nested object whose ``fields`` (all optional) are checked, and no other key."""

    def __init__(self, fields: Mapping[str, Kind], required: Iterable[str] = ()):
        self.fields, self.required = dict(fields), tuple(required)
        super().__init__("an object", lambda: _model(self, ()))


def record(fields: Mapping[str, Kind]) -> Record:
    """An object whose listed ``fields``, where present, pass their checks; :func:`check_document`
    names the inner field that fails, or an inner key not listed."""
    return Record(fields)


# a Python annotation of a parameter dataclass's field -> its kind (its Annotated constraints
# kept: the bounds of params.py are the models' bounds)
_OF_TYPE = {float: _number_type, int: _int_type, bool: lambda *c: _simple(bool),
            str: lambda *c: _simple(str)}
_SAYS = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


def kind_of(annotation: Any) -> Kind:
    """The kind of a dataclass field annotated ``float``, ``int``, ``bool``, ``str`` or
    ``Annotated[...]`` of one with annotated_types bounds (``Ge``, ``Gt``, ``Le``, ``Lt``), or
    one of those ``| None``."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        return optional(kind_of(inner))
    base, bounds = annotation, ()
    if typing.get_origin(annotation) is typing.Annotated:
        base, *bounds = typing.get_args(annotation)
    words = " and ".join(w for b in bounds if (w := _bound_words(b)))
    return Kind(f"{_SAYS[base]} {words}" if words else _SAYS[base], _OF_TYPE[base](*bounds))


_OPS = ((at.Gt, ">", "gt"), (at.Ge, ">=", "ge"), (at.Lt, "<", "lt"), (at.Le, "<=", "le"))


def _bound(b: Any) -> tuple[str, float] | None:
    """An annotated_types bound as (its operator, its value); None: not a bound."""
    for cls, op, attr in _OPS:
        if isinstance(b, cls):
            return op, getattr(b, attr)
    return None


def _bound_words(b: Any) -> str:
    return "" if (bound := _bound(b)) is None else f"{bound[0]} {bound[1]:g}"


def fields_of(cls: type) -> dict[str, Kind]:
    """The field table of a parameter dataclass (``params.IlcParams``, ...): one kind a field,
    its bounds those of the dataclass."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: kind_of(hints[f.name]) for f in dataclasses.fields(cls)}


def bounds_of(cls: type, name: str) -> tuple[float | None, float | None, bool]:
    """A dataclass field's bounds: (minimum, maximum, the minimum excluded)."""
    hint = typing.get_type_hints(cls, include_extras=True)[name]
    lo = hi = None
    above = False
    for b in typing.get_args(hint)[1:] if typing.get_origin(hint) is typing.Annotated else ():
        if (bound := _bound(b)) is not None and bound[0].startswith(">"):
            lo, above = bound[1], bound[0] == ">"
        elif bound is not None:
            hi = bound[1]
    return lo, hi, above


_MODELS: dict[tuple, Any] = {}


def _model(rec: Record, extra: tuple[str, ...]) -> Any:
    """The pydantic model of ``rec`` (with ``extra`` keys of any value), built once."""
    key = (id(rec), extra)
    if key not in _MODELS:
        from pydantic import ConfigDict, create_model

        fields: dict[str, Any] = {k: (Any, None) for k in extra}
        for name, kind in rec.fields.items():
            # an optional field is absent, not null: null passes only where its kind allows it
            fields[name] = (kind.annotation, ... if name in rec.required else None)
        model = create_model(f"Model{len(_MODELS)}", __config__=ConfigDict(
            extra="forbid", strict=True, allow_inf_nan=False, protected_namespaces=()),
            **fields)
        model.__vtr_record__ = rec
        _MODELS[key] = (rec, model)  # rec kept alive: its id stays its own
    return _MODELS[key][1]


def check_document(doc: Mapping[str, Any], required: Mapping[str, Kind],
                   optional_fields: Mapping[str, Kind], where: str, error: type[Exception],
                   fix: str, document: bool = True) -> None:
    """Raise ``error`` naming ``where`` and the first key of neither mapping (nor, for a
    ``document``, :data:`DOCUMENT_KEYS`; inside a :func:`record`, not its fields) with the
    nearest known key, or the first field that is missing or of a wrong type."""
    check(_table(tuple(required.items()), tuple(optional_fields.items())), doc, where, error,
          fix, document)


@functools.cache
def _table(required: tuple, optional_fields: tuple) -> Record:
    return Record({**dict(required), **dict(optional_fields)}, [k for k, _ in required])


def check(rec: Record, doc: Any, where: str, error: type[Exception], fix: str,
          document: bool = True) -> None:
    """Check ``doc`` against ``rec`` (a ``document`` may hold :data:`DOCUMENT_KEYS` too);
    raise ``error`` in one line (:func:`message`) on the first problem."""
    from pydantic import ValidationError

    model = _model(rec, DOCUMENT_KEYS if document else ())
    try:
        model.model_validate(doc)
    except ValidationError as exc:
        raise error(message(exc, rec, doc, where, fix, document)) from None
    except RecursionError:  # a value nested past the interpreter's limit
        raise error(f"{where}: damaged (nested too deep); {fix}") from None


_ORDER = {"extra_forbidden": 0, "missing": 1}


def message(exc: Any, rec: Record, doc: Any, where: str, fix: str, document: bool) -> str:
    """The one line of a pydantic ValidationError's first error: an unknown key first (with
    the nearest known one), then a missing one, then a wrong value (what it should be)."""
    errors = sorted(exc.errors(include_url=False), key=lambda e: _ORDER.get(e["type"], 2))
    err = errors[0]
    path, inner, value = _walk(rec, doc, err["loc"])
    name = ".".join(path)
    if err["type"] == "extra_forbidden":
        known = (*inner.fields, *(DOCUMENT_KEYS if document and len(path) == 1 else ()))
        return f"{where}: unknown key {name!r} (did you mean {nearest(path[-1], known)!r}?); {fix}"
    if err["type"] == "missing":
        return f"{where}: damaged (no {name!r}); {fix}"
    says = inner.fields[path[-1]].says if path and path[-1] in inner.fields else "valid"
    return f"{where}: damaged ({name!r} is {value!r:.40}, not {says}); {fix}"


def _walk(rec: Record, doc: Any, loc: tuple) -> tuple[list[str], Record, Any]:
    """The key path of an error's ``loc`` through ``rec``'s records (union members and list
    indexes left out), the record holding its last key, and the value there."""
    path: list[str] = []
    holder, value = rec, doc
    for part in loc:
        if not isinstance(part, str) or not isinstance(value, dict):
            continue
        if path:
            kind = holder.fields.get(path[-1])
            if not isinstance(kind, Record):
                break
            holder = kind
        path.append(part)
        value = value.get(part)
    return path, holder, value
