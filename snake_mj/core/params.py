"""Declared-once configuration fields: ``param()`` metadata, dict -> dataclass, one validator, TOML.

A field states its default, unit and range once, ``k_p: float = param(20.0, unit="1/s^2", gt=0)``;
a field with a closed set of values says so in its type, ``Literal["rk4", "euler"]``. The
generic walker :func:`check` holds a (nested) dataclass instance to its types, finiteness,
ranges and choices; :func:`build` makes the instance from nested dicts (TOML tables);
:func:`dumps_toml` writes nested dicts back. Errors are :class:`ConfigError`, one line naming
the dotted field (``formation.robots[2].y_path``), the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Iterator, Literal, Union


class ConfigError(ValueError):
    """A scenario value is invalid. The message names the field, the value and what is allowed."""


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers; infinite ends are never reached (values must be finite)."""

    low: float = -math.inf
    high: float = math.inf
    low_inclusive: bool = False
    high_inclusive: bool = False

    def __contains__(self, value: float) -> bool:
        above = value > self.low or (self.low_inclusive and value == self.low)
        below = value < self.high or (self.high_inclusive and value == self.high)
        return math.isfinite(value) and above and below

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.low) or math.isfinite(self.high)

    def __str__(self) -> str:
        left = "[" if self.low_inclusive else "("
        right = "]" if self.high_inclusive else ")"
        low, high = (str(x) if isinstance(x, int) else f"{x:g}" for x in (self.low, self.high))
        return f"{left}{low}, {high}{right}"


def param(default: Any = dataclasses.MISSING, *, unit: str, gt: float | None = None,
          ge: float | None = None, lt: float | None = None, le: float | None = None) -> Any:
    """A numeric dataclass field with its unit (``"-"`` if none) and range, stated once.

    ``gt``/``ge`` give the lower bound (exclusive/inclusive), ``lt``/``le`` the upper one; an
    end left out is unbounded. Without ``default`` the key is required.
    """
    if gt is not None and ge is not None or lt is not None and le is not None:
        raise TypeError("param(): give one of gt/ge and one of lt/le")
    low, high = (gt if ge is None else ge), (lt if le is None else le)
    rng = Range(-math.inf if low is None else low, math.inf if high is None else high,
                ge is not None, le is not None)
    return dataclasses.field(default=default, metadata={"unit": unit, "range": rng})


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of dataclass ``cls`` (resolving them is most of a check's cost)."""
    return typing.get_type_hints(cls)


def choices(tp: Any) -> tuple[Any, ...] | None:
    """The allowed values of a ``Literal[...]`` type, else None."""
    return typing.get_args(tp) if typing.get_origin(tp) is Literal else None


@dataclass(frozen=True)
class FieldSpec:
    """One leaf field as declared: dotted path (``[]`` for every list item), type, default
    (``dataclasses.MISSING`` for a required key), unit, range and choices (None where none)."""

    path: str
    type: Any
    default: Any
    unit: str | None
    range: Range | None
    choices: tuple[Any, ...] | None


def describe(cls: type, prefix: str = "") -> Iterator[FieldSpec]:
    """Every leaf field of dataclass ``cls`` (recursing into sections and lists of sections)."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp, path = hints[f.name], _join(prefix, f.name)
        item = typing.get_args(tp)[0] if typing.get_origin(tp) is tuple else None
        if dataclasses.is_dataclass(tp):
            yield from describe(tp, path)
        elif dataclasses.is_dataclass(item):
            yield from describe(item, path + "[]")
        else:
            yield FieldSpec(path, tp, f.default, f.metadata.get("unit"), f.metadata.get("range"),
                            choices(tp))


# --------------------------------------------------------------------------------------------
# nested dicts -> dataclass (structure only; check() judges the values)
# --------------------------------------------------------------------------------------------


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _arm(tp: Any, value: Any) -> Any:
    """The arm of a union type that ``value``'s shape selects (a list picks the tuple arm)."""
    arms = typing.get_args(tp)
    seq = isinstance(value, (list, tuple))
    return next((a for a in arms if (typing.get_origin(a) is tuple) == seq), arms[0])


def build(cls: type, data: Any, prefix: str = "") -> Any:
    """Dataclass ``cls`` from nested dicts; unknown, missing and non-table keys are ConfigErrors.

    Integers given for float fields become floats; lists become tuples. Nothing else is
    converted: :func:`check` rejects values of the wrong type.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'scenario'}: expected a table, got {data!r}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{_join(prefix, unknown[0])}: unknown key "
                          f"(allowed keys: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], _join(prefix, f.name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{_join(prefix, f.name)}: required key is missing")
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, name: str) -> Any:
    if dataclasses.is_dataclass(tp):
        return build(tp, value, name)
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _coerce(_arm(tp, value), value, name)
    if origin is tuple and isinstance(value, (list, tuple)):
        item = typing.get_args(tp)[0]
        return tuple(_coerce(item, v, f"{name}[{i}]") for i, v in enumerate(value))
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


# --------------------------------------------------------------------------------------------
# The one validator
# --------------------------------------------------------------------------------------------


def check(obj: Any, prefix: str = "") -> None:
    """Hold every field of dataclass instance ``obj`` (nested) to its type, range and choices."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        _check_value(hints[f.name], getattr(obj, f.name), _join(prefix, f.name),
                     f.metadata.get("range"))


def _check_value(tp: Any, value: Any, name: str, rng: Range | None) -> None:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, tp):
            raise ConfigError(f"{name} = {value!r}: expected a table ({tp.__name__})")
        check(value, name)
    elif origin in (Union, types.UnionType):
        _check_value(_arm(tp, value), value, name, rng)
    elif origin is tuple:
        if not isinstance(value, tuple):
            raise ConfigError(f"{name} = {value!r}: expected a list")
        for i, v in enumerate(value):
            _check_value(typing.get_args(tp)[0], v, f"{name}[{i}]", rng)
    elif origin is Literal or tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: expected a string")
        allowed = choices(tp)
        if allowed is not None and value not in allowed:
            raise ConfigError(f"{name} = {value!r}: allowed values are {', '.join(map(repr, allowed))}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: expected true or false")
    elif tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, int if tp is int else (int, float)):
            raise ConfigError(f"{name} = {value!r}: expected {'an integer' if tp is int else 'a number'}")
        rng = rng or Range()
        if value not in rng:
            rule = f"allowed range is {rng}" if rng.bounded else "must be a finite number"
            raise ConfigError(f"{name} = {value!r}: {rule}")
    else:
        raise TypeError(f"unsupported config type {tp!r} for {name}")  # programming error


# --------------------------------------------------------------------------------------------
# dataclass -> nested dicts -> TOML
# --------------------------------------------------------------------------------------------


def to_dict(obj: Any) -> Any:
    """Nested plain data (TOML/JSON-ready) of a config dataclass: tables are dicts, tuples lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def dumps_toml(data: dict[str, Any], prefix: str = "") -> str:
    """Nested dicts as TOML: a dict is a ``[table]``, a list of dicts an ``[[array of tables]]``."""

    def is_tables(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)

    lines = [f"{_key(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not is_tables(v)]
    for k, v in data.items():
        path = _join(prefix, _key(k))
        for header, table in ([(f"[{path}]", v)] if isinstance(v, dict) else
                              [(f"[[{path}]]", t) for t in v] if is_tables(v) else []):
            lines += ["", header, dumps_toml(table, path).rstrip("\n")]
    return "\n".join(lines).lstrip("\n") + "\n"


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_value(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):  # JSON's escapes are TOML's; DEL must be escaped too
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, (int, float)):
        return repr(v)
    raise TypeError(f"cannot write {v!r} as TOML")
