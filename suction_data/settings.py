"""Settings as data: typed, frozen dataclasses read from TOML tables and ``--set`` overrides.

Every concern (the point rules, the detector, collection, training, the loop) declares its
settings once, as a frozen dataclass with defaults. This module turns such a dataclass into a
table and back, checks each value against the field's type (naming the key and the bad value),
and applies ``section.key=value`` overrides, listing the valid keys on a typo. A new field is a
new TOML key and a new ``--set`` key without further code.

TOML has no null: an optional setting that is off is written ``"none"``, and ``none`` (or
``null``, ``off``) reads as off wherever a field may be None.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

from suction_data.errors import ConfigError, SuctionError

T = TypeVar("T")

#: Words that turn an optional setting off.
NONE_WORDS = ("none", "null", "off")
#: Longest string value accepted (a crafted file cannot hand a config megabytes).
MAX_STRING = 4096


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _optional(tp: Any) -> tuple[bool, Any]:
    """(whether None is allowed, the type without None)."""
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        allows_none = len(args) < len(get_args(tp))
        return allows_none, args[0] if len(args) == 1 else Union[tuple(args)]  # noqa: UP007
    return False, tp


def describe(tp: Any) -> str:
    """A type as a user reads it: ``a number or none``, ``one of kernel, surface-centre``."""
    allows_none, inner = _optional(tp)
    if get_origin(inner) is Literal:
        text = "one of " + ", ".join(str(a) for a in get_args(inner))
    elif get_origin(inner) is tuple and _numbers(inner):
        text = f"a list of {len(get_args(inner))} numbers"
    elif get_origin(inner) is tuple:
        text = "a list of names"
    elif inner is bool:
        text = "true or false"
    elif inner is int:
        text = "a whole number"
    elif inner is float:
        text = "a number"
    elif inner is str:
        text = "a string"
    elif dataclasses.is_dataclass(inner):
        text = "a table"
    else:
        text = str(inner)
    return text + (" or none" if allows_none else "")


def coerce(tp: Any, value: Any, where: str) -> Any:
    """``value`` (from TOML, JSON or a parsed ``--set``) as the field type ``tp``; a ConfigError
    naming ``where`` when it is not one."""
    allows_none, inner = _optional(tp)
    if value is None or (allows_none and isinstance(value, str) and value.lower() in NONE_WORDS):
        if allows_none:
            return None
        raise ConfigError(f"{where} cannot be none: it is {describe(tp)}")
    if dataclasses.is_dataclass(inner):
        if isinstance(value, inner):  # type: ignore[arg-type]
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return from_table(inner, value, where)  # type: ignore[arg-type]
    bad = ConfigError(f"{where} = {_short(value)} is not {describe(tp)}")
    if get_origin(inner) is Literal:
        if value not in get_args(inner):
            raise bad
        return value
    if get_origin(inner) is tuple and _numbers(inner):
        if not isinstance(value, list | tuple) or len(value) != len(get_args(inner)):
            raise bad
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            raise bad
        return tuple(float(v) for v in value)
    if get_origin(inner) is tuple:
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise bad
        if len(value) > 256 or any(len(v) > MAX_STRING for v in value):
            raise ConfigError(f"{where}: too long a list")
        return tuple(value)
    if inner is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if inner is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if inner is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        return float(value)
    if inner is str:
        if not isinstance(value, str):
            raise bad
        if len(value) > MAX_STRING:
            raise ConfigError(f"{where}: a string of {len(value)} characters is too long")
        return value
    return value


def _numbers(tp: Any) -> bool:
    """A fixed-length tuple of floats (a box's corners), as against a list of names."""
    args = get_args(tp)
    return bool(args) and Ellipsis not in args and all(a is float for a in args)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]


def _unknown(cls: type, key: str, where: str) -> ConfigError:
    return ConfigError(f"{where}: unknown key {key!r}; valid keys: {', '.join(field_names(cls))}")


def from_table(cls: type[T], table: Mapping[str, Any], where: str, base: T | None = None) -> T:
    """An instance of the dataclass ``cls`` from a table (a TOML table, a JSON object): each key a
    field, checked against its type; missing keys keep ``base``'s values (the defaults when None);
    a nested dataclass field takes a sub-table the same way."""
    hints = _hints(cls)
    start = base if base is not None else cls()
    changes: dict[str, Any] = {}
    for key, value in table.items():
        if key not in hints:
            raise _unknown(cls, key, where)
        inner = _optional(hints[key])[1]
        if dataclasses.is_dataclass(inner) and isinstance(value, Mapping):
            current = getattr(start, key)
            changes[key] = from_table(inner, value, f"{where}.{key}", current)  # type: ignore[arg-type]
        else:
            changes[key] = coerce(hints[key], value, f"{where}.{key}")
    return _build(start, changes, where)


def _build(start: T, changes: dict[str, Any], where: str) -> T:
    try:
        return dataclasses.replace(start, **changes)  # type: ignore[type-var]
    except SuctionError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def to_table(obj: Any) -> dict[str, Any]:
    """The dataclass as nested plain values (tuples as lists, None kept)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_table(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def parse_assignment(text: str) -> tuple[list[str], Any]:
    """``section.key=value`` as (the key's path, its value): a TOML value where the text is one
    (``true``, ``1.5``, ``"a"``, ``["a", "b"]``), else the bare text as a string."""
    key, sep, raw = text.partition("=")
    path = [p.strip() for p in key.split(".")]
    if not sep or not all(path):
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def override(obj: T, path: Iterable[str], value: Any, where: str = "--set") -> T:
    """``obj`` with the field at ``path`` (through nested dataclasses) set to ``value``, checked
    against its type."""
    head, *rest = list(path)
    hints = _hints(type(obj))
    if head not in hints:
        raise _unknown(type(obj), head, where)
    name = f"{where} {head}" if where == "--set" else f"{where}.{head}"
    current = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{name} is {describe(hints[head])}, not a table")
        new = override(current, rest, value, name)
    else:
        new = coerce(hints[head], value, name)
    return _build(obj, {head: new}, where)


def apply_sets(obj: T, assignments: Iterable[str]) -> T:
    """``obj`` with every ``section.key=value`` of ``assignments`` applied in order."""
    for text in assignments:
        path, value = parse_assignment(text)
        obj = override(obj, path, value, "--set")
    return obj


def toml_value(v: Any) -> str:
    if v is None:
        return '"none"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def dump_toml(doc: Mapping[str, Any], header: Iterable[str] = ()) -> str:
    """A nested table as TOML: plain keys first, then one ``[table]`` per nested table."""
    lines = [f"# {line}" if line else "" for line in header]

    def write(table: Mapping[str, Any], prefix: str) -> None:
        plain = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
        nested = {k: v for k, v in table.items() if isinstance(v, Mapping)}
        if prefix and (plain or not nested):
            lines.extend(["", f"[{prefix}]"])
        lines.extend(f"{k} = {toml_value(v)}" for k, v in plain.items())
        for k, v in nested.items():
            write(v, f"{prefix}.{k}" if prefix else k)

    write(doc, "")
    return "\n".join(lines).lstrip("\n") + "\n"


__all__ = [
    "NONE_WORDS",
    "apply_sets",
    "coerce",
    "describe",
    "dump_toml",
    "field_names",
    "from_table",
    "override",
    "parse_assignment",
    "to_table",
]
