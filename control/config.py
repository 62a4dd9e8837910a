"""Configuration tables (TOML/JSON) → typed objects, with errors that name the field path.

The one type system of zentrack's configs is msgspec's, as for the wire messages: the config
classes are annotated dataclasses (``Annotated[float, msgspec.Meta(gt=0)]`` for ranges,
``Literal[...]`` for choices, ``__post_init__`` for rules across fields only) and :func:`convert`
is ``msgspec.convert(doc, type, strict=True)`` plus the two rules msgspec does not apply to
dataclasses: an unknown key is an error, and so is a non-finite number (TOML has ``inf`` and
``nan``; no config field wants one).  msgspec's ``Expected `int`, got `bool` - at
`$.robots[0].trajectory.p``` becomes :class:`ConfigError` ``robots[0].trajectory.p: expected
an integer, got True``.
"""

from __future__ import annotations

import math
import re
from typing import Any, TypeVar

import msgspec
import msgspec.inspect as mi

T = TypeVar("T")

_STRUCTS = (mi.DataclassType, mi.StructType)
_ARRAYS = (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)
_KINDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "object": "a table",
    "array": "a list",
}
_OPS = {">": "> ", ">=": ">= ", "<": "< ", "<=": "<= "}
_SEGMENT = re.compile(r"\.(\w+)|\[(\d+)\]|\[\.\.\.\]")


class ConfigError(ValueError):
    """A table that does not fit its type: ``path`` (``robots[0].name``; "" for the table
    itself) and ``reason``; the message is ``path: reason``."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}" if path else reason)
        self.path = path
        self.reason = reason


def convert(doc: Any, tp: type[T], what: str = "field", at: str = "") -> T:
    """``doc`` as a ``tp`` (strict: no str → number, no bool → int), or a :class:`ConfigError`
    naming the field (``what``: the word for a key in messages: field, parameter, option;
    ``at``: where ``doc`` is, put before the paths of its fields: ``trajectory`` gives
    ``trajectory.period: must be > 0, got -1``).  A rule across fields (``__post_init__``)
    that fails on ``doc`` itself names its fields in its own message."""
    try:
        _check(doc, mi.type_info(tp), "", what)
        try:
            return msgspec.convert(doc, tp, strict=True)
        except msgspec.ValidationError as e:
            raise _explain(str(e), doc, tp) from None
    except ConfigError as e:
        if not at or not e.path:
            raise
        raise ConfigError(_join(at, e.path), e.reason) from None


def _join(path: str, key: object) -> str:
    return f"{path}.{key}" if path else str(key)


def _fits(doc: Any, t: mi.Type) -> bool:
    if isinstance(doc, dict):
        return isinstance(t, (*_STRUCTS, mi.DictType))
    if isinstance(doc, list):
        return isinstance(t, (*_ARRAYS, mi.TupleType))
    return False


def _check(doc: Any, t: mi.Type, path: str, what: str) -> None:
    """Unknown keys and non-finite numbers, before msgspec sees the table."""
    if isinstance(doc, float) and not math.isfinite(doc):
        raise ConfigError(path, f"must be finite, got {doc!r}")
    if isinstance(t, mi.UnionType):
        t = next((m for m in t.types if _fits(doc, m)), mi.AnyType())
    if isinstance(doc, dict):
        if isinstance(t, _STRUCTS):
            fields = {f.encode_name: f.type for f in t.fields}
            for k, v in doc.items():
                if k not in fields:
                    known = f"known in {t.cls.__name__}: {sorted(fields)}"
                    raise ConfigError(_join(path, k), f"unknown {what} ({known})")
                _check(v, fields[k], _join(path, k), what)
            return
        sub = t.value_type if isinstance(t, mi.DictType) else mi.AnyType()
        for k, v in doc.items():
            _check(v, sub, _join(path, k), what)
    elif isinstance(doc, list | tuple):
        for i, v in enumerate(doc):
            if isinstance(t, _ARRAYS):
                item = t.item_type
            elif isinstance(t, mi.TupleType) and i < len(t.item_types):
                item = t.item_types[i]
            else:
                item = mi.AnyType()
            _check(v, item, f"{path}[{i}]", what)


def _locate(doc: Any, tp: Any, text: str, segments: list[str]) -> tuple[str, Any, Any]:
    """The path of an error (msgspec writes ``[...]`` for a dict key: found by converting
    with one key of that dict at a time), the value there (``...``: none) and the type."""
    path, node, t = "", doc, mi.type_info(tp)
    for i, seg in enumerate(segments):
        if isinstance(t, mi.UnionType):
            t = next((m for m in t.types if _fits(node, m)), mi.AnyType())
        if seg == "[...]" and isinstance(node, dict):
            key = next((k for k in node if _fails_alone(doc, node, k, tp, text)), None)
            if key is None:
                return _join(path, "[...]" + "".join(segments[i + 1 :])), ..., mi.AnyType()
            path, node = _join(path, key), node[key]
            t = t.value_type if isinstance(t, mi.DictType) else mi.AnyType()
        elif seg.startswith("["):
            idx = int(seg[1:-1])
            path = f"{path}{seg}"
            node = node[idx] if isinstance(node, list) and idx < len(node) else ...
            if isinstance(t, _ARRAYS):
                t = t.item_type
            elif isinstance(t, mi.TupleType) and idx < len(t.item_types):
                t = t.item_types[idx]
            else:
                t = mi.AnyType()
        else:
            path = _join(path, seg)
            node = node.get(seg, ...) if isinstance(node, dict) else ...
            fields = {f.encode_name: f.type for f in t.fields} if isinstance(t, _STRUCTS) else {}
            t = fields.get(seg, mi.AnyType())
    return path, node, t


def _fails_alone(doc: Any, table: dict[str, Any], key: str, tp: Any, text: str) -> bool:
    """Does ``doc``, with only ``key`` left in ``table``, fail with the same message?"""

    def swap(x: Any) -> Any:
        if x is table:
            return {key: table[key]}
        if isinstance(x, dict):
            return {k: swap(v) for k, v in x.items()}
        if isinstance(x, list):
            return [swap(v) for v in x]
        return x

    try:
        msgspec.convert(swap(doc), tp, strict=True)
    except msgspec.ValidationError as e:
        return str(e) == text
    return False


def _explain(text: str, doc: Any, tp: Any) -> ConfigError:
    what, _, where = text.partition(" - at `")
    segments = [m.group(0) for m in _SEGMENT.finditer(where.rstrip("`")[1:])]
    segments = [s[1:] if s.startswith(".") else s for s in segments]
    missing = re.fullmatch(r"Object missing required field `(\w+)`", what)
    if missing:
        segments.append(missing.group(1))
    path, value, t = _locate(doc, tp, text, segments)
    got = "" if value is ... else f", got {value!r}"
    if missing:
        return ConfigError(path, "missing (a required field)")
    m = re.fullmatch(r"Expected `([\w |]+)`, got `\w+`", what)
    if m:
        kinds = [_KINDS.get(k, k) for k in m.group(1).split(" | ") if k != "null"]
        return ConfigError(path, f"expected {' or '.join(kinds)}{got}")
    m = re.fullmatch(r"Expected `\w+` (>=|>|<=|<) (\S+)", what)
    if m:
        return ConfigError(path, f"must be {_OPS[m.group(1)]}{float(m.group(2)):g}{got}")
    m = re.fullmatch(r"Expected `array` of length (\d+), got \d+", what)
    if m:
        return ConfigError(path, f"expected a list of {m.group(1)}{got}")
    m = re.fullmatch(r"Expected `(\w+)` of length (>=|<=) (\d+)", what)
    if m:
        most = "at least" if m.group(2) == ">=" else "at most"
        kind = _KINDS.get(m.group(1), m.group(1))
        return ConfigError(path, f"expected {kind} of {most} {m.group(3)}{got}")
    if what.startswith("Invalid enum value"):
        lit = t.types if isinstance(t, mi.UnionType) else (t,)
        lit = tuple(x.type if isinstance(x, mi.Metadata) else x for x in lit)  # described
        values = [v for x in lit if isinstance(x, mi.LiteralType) for v in x.values]
        return ConfigError(path, f"one of {tuple(values)}{got}")
    return ConfigError(path, what)  # a __post_init__'s own message


__all__ = ["ConfigError", "convert"]
