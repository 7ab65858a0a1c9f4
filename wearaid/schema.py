"""Typed, validated loading of YAML mappings into frozen dataclasses.

Every configurable number in wearaid is a dataclass field declared with :func:`param`, which
records its unit, its one-line meaning and its allowed range. :func:`build` turns a parsed
YAML mapping into such a dataclass and collects *every* problem (unknown key, wrong type, value
out of range), each naming the full key path, the bad value and what was expected, so that an
instructor checking a tuned file sees all of their mistakes at once.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from wearaid.errors import ConfigError

T = TypeVar("T")

_MISSING = dataclasses.MISSING


def param(
    default: Any = _MISSING,
    *,
    help: str,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    min_exclusive: bool = False,
    factory: Any = None,
) -> Any:
    """Declare a configurable field with its meaning, unit and inclusive range."""
    meta = {
        "help": help,
        "unit": unit,
        "min": min,
        "max": max,
        "min_exclusive": min_exclusive,
    }
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    if default is _MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        return f"a list of {len(args)} ({', '.join(_type_name(a) for a in args)})"
    if origin is list:
        return f"a list of {_type_name(typing.get_args(tp)[0])}"
    if origin is dict:
        return f"a mapping of {_type_name(typing.get_args(tp)[1])}"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _range_text(meta: Mapping[str, Any]) -> str:
    lo, hi = meta.get("min"), meta.get("max")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and hi is not None:
        return f" in {lo}..{hi}{unit}"
    if lo is not None:
        return f" {'>' if meta.get('min_exclusive') else '>='} {lo}{unit}"
    if hi is not None:
        return f" <= {hi}{unit}"
    return unit and f" ({unit.strip()})"


def _convert(tp: Any, value: Any, path: str, meta: Mapping[str, Any], errors: list[str]) -> Any:
    """Convert ``value`` to ``tp``; on failure append a message and return None."""
    origin = typing.get_origin(tp)
    expected = _type_name(tp) + _range_text(meta)

    def bad() -> None:
        errors.append(f"{path}: expected {expected}, got {value!r}")

    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            trial: list[str] = []
            out = _convert(arg, value, path, meta, trial)
            if not trial:
                return out
        bad()
        return None
    if origin is typing.Literal:
        if value in typing.get_args(tp) and not isinstance(value, bool):
            return value
        bad()
        return None
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            bad()
            return None
        return _build(typing.cast(type, tp), value, path, errors)
    if origin is tuple or origin is list:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            bad()
            return None
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                bad()
                return None
            item_types = list(args)
        else:
            item_types = [args[0]] * len(value)
        before = len(errors)
        items = [
            _convert(it, v, f"{path}[{i}]", meta, errors)
            for i, (it, v) in enumerate(zip(item_types, value, strict=True))
        ]
        if len(errors) > before:
            return None
        return tuple(items) if origin is tuple else items
    if origin is dict:
        _, val_t = typing.get_args(tp)
        if not isinstance(value, Mapping):
            bad()
            return None
        out_d: dict[Any, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                errors.append(f"{path}: keys must be strings, got {k!r}")
                continue
            out_d[k] = _convert(val_t, v, f"{path}.{k}", {}, errors)
        return out_d
    if tp is bool:
        if isinstance(value, bool):
            return value
        bad()
        return None
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return _check_range(value, path, meta, expected, errors)
        bad()
        return None
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            f = float(value)
            if not math.isfinite(f):
                bad()
                return None
            return _check_range(f, path, meta, expected, errors)
        bad()
        return None
    if tp is str:
        if isinstance(value, str):
            return value
        bad()
        return None
    if tp is Any:
        return value
    raise TypeError(f"schema: unsupported field type {tp!r} at {path}")


def _check_range(
    value: float, path: str, meta: Mapping[str, Any], expected: str, errors: list[str]
) -> Any:
    lo, hi = meta.get("min"), meta.get("max")
    too_low = lo is not None and (value <= lo if meta.get("min_exclusive") else value < lo)
    too_high = hi is not None and value > hi
    if too_low or too_high:
        errors.append(f"{path}: expected {expected}, got {value!r}")
        return None
    return value


def _build(cls: type[T], data: Mapping[str, Any], path: str, errors: list[str]) -> T | None:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    prefix = f"{path}." if path else ""
    for key in data:
        if key not in fields:
            near = _nearest(str(key), list(fields))
            hint = f" (did you mean {near!r}?)" if near else ""
            errors.append(
                f"{prefix}{key}: unknown key{hint}; valid keys: {', '.join(sorted(fields))}"
            )
    kwargs: dict[str, Any] = {}
    before = len(errors)
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], prefix + name, f.metadata, errors)
        elif f.default is _MISSING and f.default_factory is _MISSING:
            errors.append(f"{prefix}{name}: required key is missing ({f.metadata.get('help', '')})")
    if len(errors) > before:
        return None
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:  # a dataclass __post_init__ cross-field check
        errors.append(f"{prefix}{exc}")
        return None
    return obj


def _nearest(word: str, choices: list[str]) -> str | None:
    found = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    return found[0] if found else None


def build(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from a parsed mapping, raising one ConfigError with all problems."""
    errors: list[str] = []
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path or '<root>'}: expected a mapping, got {data!r}")
    obj = _build(cls, data, path, errors)
    if errors or obj is None:
        raise ConfigError(errors)
    return obj


def read_yaml(path: Path) -> Any:
    """Parse a YAML file, turning I/O and syntax failures into a ConfigError naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{path}:{where}: invalid YAML: {problem}") from exc


def to_plain(obj: Any) -> Any:
    """A dataclass tree as plain dicts, lists and scalars (for printing and JSON)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj
