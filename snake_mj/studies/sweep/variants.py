"""Sweep variants: named sets of scenario keys run on every point (``[[variant]]`` tables).

:class:`Variant` is one checked table; :func:`parse_variants` reads them (the format is in
docs/sweeps.md "Variants"): a name, ``set`` (dotted keys applied before the axes),
``baseline``, ``calibrate`` (the controller's model calibrated at each point:
studies.sweep.calibrated) and ``plants`` (a subset of the sweep's). Used by
studies.sweep.spec; runs nothing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.core.params import ConfigError
from snake_mj.studies.sweep.calibrated import Calibrate, parse as parse_calibrate
from snake_mj.studies.sweep.keys import assign as _assign, check_key as _check_key
from snake_mj.studies.sweep.keys import flatten_table as _flatten_table

_VARIANT_KEYS = {"name", "set", "baseline", "calibrate", "plants", "convergence"}


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


DEFAULT_VARIANT = "paper"
"""The implicit baseline variant of a sweep that declares variants and marks none
``baseline = true``: the sweep's base scenario as written (no keys of its own)."""
_VARIANT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class Variant:
    """A named set of scenario keys run on every point of the sweep (``[[variant]]``):
    ``settings`` (dotted key, value) pairs applied to the base scenario after ``[set]`` and
    before the axes; ``baseline``: the variant the report compares the others with."""

    name: str
    settings: tuple[tuple[str, Any], ...] = ()
    baseline: bool = False
    calibrate: Calibrate | None = None
    """The controller's ``[model]`` calibrated on MuJoCo at each point (studies.sweep.calibrated)."""
    plants: tuple[str, ...] | None = None
    """The plants this variant runs on (None: the sweep's)."""
    convergence: bool = True
    """False: this variant's MuJoCo runs skip ``--convergence``'s half-step run."""

    def describe(self) -> str:
        parts = [f"{k}={_fmt(v)}" for k, v in self.settings]
        if self.calibrate is not None:
            parts.append(self.calibrate.describe())
        if self.plants is not None:
            parts.append(f"on {', '.join(self.plants)} only")
        if not self.convergence:
            parts.append("no half-step runs")
        return ", ".join(parts) or "the sweep's scenario as written"


def distinct_plants(value: Any, allowed, where: str, whose: str = "") -> list[str]:
    """``value`` (a plant name or a list of them) as a list of distinct plants out of
    ``allowed``, or a ConfigError naming ``where`` and the allowed plants."""
    if isinstance(value, str):
        value = [value]
    if not (isinstance(value, list) and value and all(p in allowed for p in value)
            and len(set(value)) == len(value)):
        names = ", ".join(map(repr, allowed))
        raise ConfigError(f"{where} = {value!r}: a list of distinct plants out of "
                          + (f"{whose}({names})" if whose else names))
    return value


def parse_variants(raw: Any, base: cfg.Scenario, axes: tuple,
              plants: tuple[str, ...]) -> tuple[Variant, ...]:
    """The ``[[variant]]`` tables, checked: each name distinct, each key a scenario key that
    is not an axis, the base scenario with the variant's keys valid. Without a variant
    marked ``baseline = true`` the implicit :data:`DEFAULT_VARIANT` comes first."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise ConfigError("sweep.variant: expected [[variant]] tables (name = ..., set = {...})")
    swept = {a.key for a in axes}
    out: list[Variant] = []
    for i, v in enumerate(raw):
        where = f"sweep.variant[{i}]"
        if not isinstance(v, dict) or "name" not in v:
            raise ConfigError(f"{where}: expected a table with a name")
        name = v["name"]
        if not isinstance(name, str) or not _VARIANT_NAME.match(name):
            raise ConfigError(f"{where}.name = {name!r}: expected a name of letters, digits and "
                              "_ . + - (starting with a letter or digit)")
        where = f"sweep.variant[{i}] ({name})"
        unknown = sorted(set(v) - _VARIANT_KEYS)
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown key (allowed keys: "
                              f"{', '.join(sorted(_VARIANT_KEYS))})")
        baseline = v.get("baseline", False)
        if not isinstance(baseline, bool):
            raise ConfigError(f"{where}.baseline = {baseline!r}: expected true or false")
        fixed = v.get("set", {})
        if not isinstance(fixed, dict):
            raise ConfigError(f"{where}.set = {fixed!r}: expected a table of dotted keys")
        settings = tuple(_flatten_table(fixed))
        data = cfg.to_dict(base)
        for key, value in settings:
            _check_key(key, f"{where}.set")
            if key in swept:
                raise ConfigError(f"{where}.set: {key} is an axis of the sweep; a variant "
                                  "cannot fix it")
            _assign(data, key, value, base.n_robots, f"{where}.set ({key})")
        try:
            cfg.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        taken = next((j for j, o in enumerate(out) if o.name == name), None)
        if taken is not None:
            raise ConfigError(f"{where}: the name is taken by sweep.variant[{taken}]")
        how = parse_calibrate(v.get("calibrate"), where, check_key=_check_key,
                              flatten=_flatten_table)
        only = v.get("plants")
        if only is not None:
            only = distinct_plants(only, plants, f"{where}.plants", "the sweep's ")
            only = tuple(p for p in plants if p in only)
        conv = v.get("convergence", True)
        if not isinstance(conv, bool):
            raise ConfigError(f"{where}.convergence = {conv!r}: expected true or false")
        if baseline and (how is not None or only is not None or not conv):
            raise ConfigError(f"{where}: the baseline runs the sweep's plants with the scenario's "
                              "model and its step errors; calibrate, plants and convergence "
                              "belong to the other variants")
        out.append(Variant(name, settings, baseline, how, only, conv))
    marked = [v.name for v in out if v.baseline]
    if len(marked) > 1:
        raise ConfigError(f"sweep.variant: {len(marked)} variants are marked baseline "
                          f"({', '.join(marked)}); at most one")
    if not marked:
        for i, v in enumerate(out):
            if v.name == DEFAULT_VARIANT:
                raise ConfigError(f"sweep.variant[{i}] ({v.name}): the name is the implicit "
                                  f"baseline's (the sweep's scenario as written); rename it, or "
                                  "mark it baseline = true")
        out.insert(0, Variant(DEFAULT_VARIANT, (), True))
    return tuple(out)
