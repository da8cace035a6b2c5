"""Sweep files: a base scenario, the plants, and axes over dotted scenario keys -> points.

A sweep file (TOML; the format is in docs/sweeps.md) names a base scenario, the plants to
run each point on, an optional duration and fixed settings, a design (``grid``, ``random``
or ``lhs``, seeded) and its axes. :func:`load_sweep` reads and checks it; :func:`points`
resolves every point to a validated :class:`~snake_mj.core.config.Scenario` before anything
runs, so a bad point is one ConfigError naming the point, its axis values and the field.

Owns the file format and the design; runs nothing (studies.sweep.engine does).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from snake_mj.analysis.envelope import Criteria
from snake_mj.core import config as cfg
from snake_mj.core import params
from snake_mj.core.fault_config import check_plant
from snake_mj.core.params import ConfigError, param
from snake_mj.studies.sweep.keys import FAULT_KEY as _FAULT_KEY, ROBOT_KEY as _ROBOT_KEY
from snake_mj.studies.sweep.keys import assign as _assign, check_key as _check_key, get as _get
from snake_mj.studies.sweep.keys import flatten_table as _flatten_table
from snake_mj.studies.sweep.keys import robot_indices as _robot_indices, round_int as _round
from snake_mj.studies.sweep.variants import DEFAULT_VARIANT, Variant, distinct_plants  # noqa: F401
from snake_mj.studies.sweep.variants import parse_variants as _variants

PLANTS = ("simplified", "mujoco")
MAX_POINTS = 100_000
"""Upper bound of a design's points (a typo in a range should not queue a year of runs)."""

"""``faults[0].sigma``: a field of one ``[[faults]]`` entry, by its 0-based place in the list."""


@dataclass(frozen=True)
class Design:
    """How the axes make points: ``grid`` (every combination; axes of one ``group`` move
    together), ``random`` (``size`` independent draws) or ``lhs`` (a Latin hypercube of
    ``size`` points: each axis cut into ``size`` equal strata, one draw in each)."""

    kind: Literal["grid", "random", "lhs"] = "grid"
    size: int = param(0, unit="points", ge=0, le=MAX_POINTS)
    """Number of points of a ``random`` or ``lhs`` design (required there; unused by grid)."""
    seed: int = param(0, unit="-", ge=0, le=2**32 - 1)
    """Seed of a ``random`` or ``lhs`` design (the same seed gives the same points)."""


@dataclass(frozen=True)
class Axis:
    """One swept setting.

    ``key``: a dotted scenario key (``robot.n_links``, ``mujoco.timestep``; one robot's field
    is ``formation.robots[2].theta0_deg`` with the robot's 1-based id, every robot's
    ``formation.robots[*].theta0_deg``). Values come from ``values`` (an explicit list; a grid
    or a categorical draw) or, for random / lhs designs, from ``low`` .. ``high`` (uniform, or
    log-uniform with ``log``); integer fields are rounded. ``scale_of``: the value is a factor
    on another key's value at the point (``robot.c_n`` as a multiple of ``robot.c_t``; a
    ``formation.robots[*]`` reference is read robot by robot); the table then holds the
    factor. ``group``: grid axes of one group are zipped, not crossed.
    """

    key: str
    values: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None
    log: bool = False
    scale_of: str | None = None
    group: str | None = None

    @property
    def column(self) -> str:
        """The axis's column in the sweep table."""
        return f"axis.{self.key}"

    @property
    def label(self) -> str:
        """What the axis value means, for reports: the key, or ``key / scale_of``."""
        return f"{self.key} / {self.scale_of}" if self.scale_of else self.key


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep file. ``base`` is the scenario every point starts from (duration and
    ``[set]`` applied); ``source`` the file it came from (None when built in Python);
    ``variants``: empty for a sweep without ``[[variant]]`` (its rows have no ``variant``
    column), else every variant in order, exactly one of them the baseline."""

    name: str
    base: cfg.Scenario
    plants: tuple[str, ...]
    axes: tuple[Axis, ...]
    design: Design = Design()
    criteria: Criteria = Criteria()
    source: Path | None = None
    variants: tuple[Variant, ...] = ()

    @property
    def baseline(self) -> Variant | None:
        """The baseline variant (None without variants)."""
        return next((v for v in self.variants if v.baseline), None)


@dataclass(frozen=True)
class Point:
    """One point of a design: its 0-based ``index``, the axis ``values`` (by axis key, as in
    the table) and the resolved, validated ``scenario``."""

    index: int
    values: dict[str, Any]
    scenario: cfg.Scenario

    def describe(self) -> str:
        return ", ".join(f"{k}={_fmt(v)}" for k, v in self.values.items())


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------------------------------
# Reading a sweep file
# --------------------------------------------------------------------------------------------

_TOP_KEYS = {"name", "scenario", "plants", "duration", "set", "design", "axis", "criteria", "quick",
             "variant"}
_QUICK_KEYS = {"duration", "plants", "design", "axis"}
_AXIS_KEYS = {"key", "values", "range", "low", "high", "log", "scale_of", "group"}


def load_sweep(path: str | Path, *, quick: bool = False) -> SweepSpec:
    """Read and check the sweep file at ``path`` (its ``scenario`` is relative to it);
    ``quick``: apply its ``[quick]`` table (a smaller variant of the same sweep)."""
    path = Path(path)
    data = cfg.read_toml(path, "sweep file")
    return from_dict(data, root=path.parent, name=path.stem, source=path, quick=quick)


def _apply_quick(data: dict[str, Any]) -> dict[str, Any]:
    """The sweep with its ``[quick]`` table applied: ``duration``, ``plants`` and ``design``
    replaced, and ``axis = {"<key>" = [values]}`` replacing those axes' values."""
    quick = data.get("quick")
    if not isinstance(quick, dict):
        raise ConfigError("--quick: the sweep file has no [quick] table")
    unknown = sorted(set(quick) - _QUICK_KEYS)
    if unknown:
        raise ConfigError(f"sweep.quick.{unknown[0]}: unknown key (allowed keys: "
                          f"{', '.join(sorted(_QUICK_KEYS))})")
    data = {**copy.deepcopy(data), **{k: v for k, v in quick.items() if k != "axis"}}
    changes = quick.get("axis", {})
    if not isinstance(changes, dict):
        raise ConfigError(f"sweep.quick.axis = {changes!r}: expected a table of key = [values]")
    axes = {a.get("key"): a for a in data.get("axis", []) if isinstance(a, dict)}
    for key, values in changes.items():
        if key not in axes:
            raise ConfigError(f"sweep.quick.axis: {key!r} is not an axis of the sweep")
        if not isinstance(values, list):
            raise ConfigError(f"sweep.quick.axis.{key} = {values!r}: expected a list of values")
        for k in ("range", "low", "high", "log"):
            axes[key].pop(k, None)
        axes[key]["values"] = values
    name = data.get("name")
    if isinstance(name, str):
        data["name"] = f"{name}-quick"
    return data


def from_dict(data: dict[str, Any], *, root: Path = Path("."), name: str = "sweep",
              source: Path | None = None, quick: bool = False) -> SweepSpec:
    """A :class:`SweepSpec` from the sweep file's tables (see :func:`load_sweep`)."""
    if quick:
        data = _apply_quick(data)
        name = f"{name}-quick"
    data = {k: v for k, v in data.items() if k != "quick"}
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"sweep.{unknown[0]}: unknown key (allowed keys: {', '.join(sorted(_TOP_KEYS))})")
    base = _base_scenario(data.get("scenario"), root)
    plants = distinct_plants(data.get("plants", ["simplified", "mujoco"]), PLANTS, "sweep.plants")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise ConfigError(f"sweep.set = {fixed!r}: expected a table of dotted keys")
    fixed = dict(_flatten_table(fixed))
    if "duration" in data:
        fixed["simulation.duration"] = data["duration"]
    scenario_name = str(data.get("name", name))
    fixed.setdefault("name", scenario_name)
    base_dict = cfg.to_dict(base)
    for key, value in fixed.items():
        _check_key(key, "sweep.set")
        _assign(base_dict, key, value, base.n_robots, f"sweep.set ({key})")
    try:
        base = cfg.from_dict(base_dict)
    except ConfigError as exc:
        raise ConfigError(f"sweep base scenario: {exc}") from None
    design = params.build(Design, data.get("design", {}), "sweep.design")
    params.check(design, "sweep.design")
    criteria = params.build(Criteria, data.get("criteria", {}), "sweep.criteria")
    params.check(criteria, "sweep.criteria")
    raw_axes = data.get("axis", [])
    if not isinstance(raw_axes, list) or not raw_axes:
        raise ConfigError("sweep.axis: at least one [[axis]] table is required")
    axes = tuple(_axis(a, i, design) for i, a in enumerate(raw_axes))
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ConfigError(f"sweep.axis: {dup} is swept twice")
    for i, a in enumerate(axes):
        _check_axis_refs(a, i, axes, base.n_robots, len(base.faults))
    if design.kind != "grid" and design.size < 1:
        raise ConfigError(f"sweep.design.size = {design.size}: a {design.kind} design needs "
                          f"size >= 1 (allowed range is [1, {MAX_POINTS}])")
    variants = _variants(data.get("variant"), base, axes, tuple(plants))
    spec = SweepSpec(scenario_name, base, tuple(plants), axes, design, criteria, source, variants)
    n = count(spec)
    if n > MAX_POINTS:
        raise ConfigError(f"sweep.axis: the design has {n} points; allowed range is [1, {MAX_POINTS}]")
    return spec


def _base_scenario(value: Any, root: Path) -> cfg.Scenario:
    if value is None:
        return cfg.Scenario()
    if isinstance(value, str):
        path = (root / value) if not Path(value).is_absolute() else Path(value)
        try:
            return cfg.load(path)
        except ConfigError as exc:
            if str(path) in str(exc):   # a missing or malformed file: named already
                raise
            if "axis" in cfg.read_toml(path):
                raise ConfigError(f"sweep.scenario = {value!r}: {path} is a sweep file (it has "
                                  "[[axis]]); the base scenario must be a scenario file") from None
            raise ConfigError(f"sweep.scenario = {value!r} ({path}): {exc}") from None
    if isinstance(value, dict):
        try:
            return cfg.from_dict(value)
        except ConfigError as exc:
            raise ConfigError(f"sweep.scenario: {exc}") from None
    raise ConfigError(f"sweep.scenario = {value!r}: a scenario file's path or a table")


def _axis(raw: Any, i: int, design: Design) -> Axis:
    where = f"sweep.axis[{i}]"
    if not isinstance(raw, dict) or "key" not in raw:
        raise ConfigError(f"{where}: expected a table with a key")
    unknown = sorted(set(raw) - _AXIS_KEYS)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (allowed keys: {', '.join(sorted(_AXIS_KEYS))})")
    key = raw["key"]
    if not isinstance(key, str):
        raise ConfigError(f"{where}.key = {key!r}: expected a dotted scenario key")
    where = f"sweep.axis[{i}] ({key})"
    spec = _check_key(key, where)
    scale_of = raw.get("scale_of")
    if scale_of is not None:
        if not isinstance(scale_of, str):
            raise ConfigError(f"{where}.scale_of = {scale_of!r}: expected a dotted scenario key")
        ref = _check_key(scale_of, f"{where}.scale_of")
        if spec.type not in (int, float):
            raise ConfigError(f"{where}.scale_of: {key} is not a number")
        if ref.type not in (int, float):
            raise ConfigError(f"{where}.scale_of: {scale_of} is not a number")
        every = _ROBOT_KEY.match(scale_of)
        if every and every[1] == "*" and not _ROBOT_KEY.match(key):
            raise ConfigError(f"{where}.scale_of: {scale_of} names every robot; a key that is "
                              "not per-robot scales one robot's value (formation.robots[1]...)")
    values = raw.get("values")
    if "range" in raw:
        if values is not None:
            raise ConfigError(f"{where}: give values or range, not both")
        values = _range(raw["range"], f"{where}.range")
    low, high = raw.get("low"), raw.get("high")
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise ConfigError(f"{where}.log = {log!r}: expected true or false")
    if values is not None:
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}.values = {values!r}: expected a non-empty list")
        if low is not None or high is not None:
            raise ConfigError(f"{where}: give values or low/high, not both")
        if scale_of is not None and not all(_is_number(v) for v in values):
            raise ConfigError(f"{where}.values = {values!r}: the factors of a scale_of axis "
                              "must be numbers")
        values = tuple(values)
    else:
        if design.kind == "grid":
            raise ConfigError(f"{where}: a grid axis needs values or range")
        for name, v in (("low", low), ("high", high)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{where}.{name} = {v!r}: expected a finite number")
        if not low < high:
            raise ConfigError(f"{where}.high = {high!r}: must be greater than low = {low!r}")
        if log and low <= 0:
            raise ConfigError(f"{where}.low = {low!r}: a log axis needs low > 0")
        if spec.type not in (int, float) and scale_of is None:
            raise ConfigError(f"{where}: {key} is not a number; give values")
    group = raw.get("group")
    if group is not None and not isinstance(group, str):
        raise ConfigError(f"{where}.group = {group!r}: expected a name")
    if group is not None and design.kind != "grid":
        raise ConfigError(f"{where}.group: groups zip grid axes; a {design.kind} design has none")
    return Axis(key, values, None if low is None else float(low), None if high is None else float(high),
                log, scale_of, group)


def _check_axis_refs(a: Axis, i: int, axes: tuple[Axis, ...], n_robots: int,
                     n_faults: int = 0) -> None:
    """Robot ids of the base scenario; no coupling to another coupled axis."""
    where = f"sweep.axis[{i}] ({a.key})"
    for k in (a.key, a.scale_of):
        m = _ROBOT_KEY.match(k) if k else None
        if m:
            _robot_indices(m[1], n_robots, where)
        f = _FAULT_KEY.match(k) if k else None
        if f and int(f[1]) >= n_faults:
            raise ConfigError(f"{where}: fault {f[1]}; allowed range is [0, {n_faults - 1}] "
                              f"(0-based place in the base scenario's {n_faults} [[faults]])"
                              if n_faults else f"{where}: the base scenario has no [[faults]]")
    coupled = {b.key for b in axes if b.scale_of is not None and b is not a}
    if a.scale_of in coupled:
        raise ConfigError(f"{where}.scale_of: {a.scale_of} is itself a scale_of axis; couple "
                          "to a plain axis or a base value")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _tidy(x: float) -> float:
    """``x`` to 15 significant digits: 0.1 + 2 * 0.1 is 0.3 (float error of a range's steps)."""
    return float(f"{x:.15g}")


def _range(r: Any, where: str) -> list[float]:
    """``{start, stop, num}`` (inclusive, evenly spaced) or ``{start, stop, step}``."""
    if not isinstance(r, dict) or not {"start", "stop"} <= set(r) or len(set(r) & {"num", "step"}) != 1:
        raise ConfigError(f"{where} = {r!r}: expected {{start, stop, num}} or {{start, stop, step}}")
    extra = sorted(set(r) - {"start", "stop", "num", "step"})
    if extra:
        raise ConfigError(f"{where}.{extra[0]}: unknown key (allowed keys: num, start, step, stop)")
    start, stop = r["start"], r["stop"]
    for name in ("start", "stop", "num", "step"):
        v = r.get(name, 1)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}.{name} = {v!r}: expected a finite number")
    ints = all(isinstance(r.get(k, 1), int) for k in ("start", "stop", "step")) and "step" in r
    if "num" in r:
        num = r["num"]
        if not isinstance(num, int) or not 1 <= num <= MAX_POINTS:
            raise ConfigError(f"{where}.num = {num!r}: allowed range is [1, {MAX_POINTS}]")
        return [_tidy(v) for v in np.linspace(start, stop, num)] if num > 1 else [float(start)]
    step = r["step"]
    if step == 0 or (stop - start) / step < 0:
        raise ConfigError(f"{where}.step = {step!r}: must be nonzero and go from start to stop")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_POINTS:
        raise ConfigError(f"{where}: {n} values; allowed range is [1, {MAX_POINTS}]")
    return [start + k * step for k in range(n)] if ints else [_tidy(start + k * step) for k in range(n)]


# --------------------------------------------------------------------------------------------
# The design: axis values per point, then each point resolved and validated
# --------------------------------------------------------------------------------------------


def count(spec: SweepSpec) -> int:
    """Number of points of the design."""
    if spec.design.kind != "grid":
        return spec.design.size
    sizes = {}
    for a in spec.axes:
        name = a.group or f"\0{a.key}"
        if name in sizes and sizes[name] != len(a.values):
            raise ConfigError(f"sweep.axis ({a.key}): group {a.group!r} zips axes of "
                              f"{sizes[name]} and {len(a.values)} values; they must be equal")
        sizes[name] = len(a.values)
    return math.prod(sizes.values())


def design_values(spec: SweepSpec) -> list[dict[str, Any]]:
    """The axis values of every point, in order (grid: the first axis varies slowest)."""
    axes, d = spec.axes, spec.design
    if d.kind == "grid":
        count(spec)  # checks the groups
        groups: dict[str, list[Axis]] = {}
        for a in axes:
            groups.setdefault(a.group or f"\0{a.key}", []).append(a)
        rows = []
        for combo in itertools.product(*(range(len(g[0].values)) for g in groups.values())):
            row = {}
            for g, k in zip(groups.values(), combo):
                row.update({a.key: a.values[k] for a in g})
            rows.append({a.key: row[a.key] for a in axes})
        return rows
    n = d.size
    u = np.empty((n, len(axes)))
    for j, a in enumerate(axes):
        # one stream per axis key: adding, removing or reordering axes keeps the others' draws
        rng = np.random.default_rng([d.seed, zlib.crc32(a.key.encode())])
        if d.kind == "lhs":
            u[:, j] = (rng.permutation(n) + rng.random(n)) / n
        else:
            u[:, j] = rng.random(n)
    return [{a.key: _draw(a, u[i, j]) for j, a in enumerate(axes)} for i in range(n)]


def _draw(axis: Axis, u: float) -> Any:
    """The value at quantile ``u`` in [0, 1) of an axis of a random / lhs design."""
    if axis.values is not None:
        return axis.values[min(int(u * len(axis.values)), len(axis.values) - 1)]
    if axis.log:
        return float(math.exp(math.log(axis.low) + u * (math.log(axis.high) - math.log(axis.low))))
    return float(axis.low + u * (axis.high - axis.low))


def points(spec: SweepSpec, variant: Variant | None = None) -> list[Point]:
    """Every point of the design, resolved and validated (ConfigError naming the point, and
    the variant when one is given: its keys applied to the base before the axes)."""
    base = cfg.to_dict(spec.base)
    n_robots = spec.base.n_robots
    for key, value in variant.settings if variant is not None else ():
        _assign(base, key, value, n_robots, f"sweep.variant ({variant.name}) ({key})")
    what = f"sweep variant {variant.name} point" if variant is not None else "sweep point"
    types = {a.key: _check_key(a.key, a.key).type for a in spec.axes}
    out = []
    for i, values in enumerate(design_values(spec)):
        data = copy.deepcopy(base)
        shown = {}
        # plain axes first, then the coupled ones (which read the point's other values)
        for a in sorted(spec.axes, key=lambda a: a.scale_of is not None):
            v = values[a.key]
            if types[a.key] is int and a.scale_of is None:
                v = _round(v)
            elif (types[a.key] is float or a.scale_of is not None) and isinstance(v, int) \
                    and not isinstance(v, bool):
                v = float(v)   # a number axis holds one type: its table column too
            shown[a.key] = v
            if a.scale_of is not None:
                _assign_scaled(data, a, v, types[a.key] is int, n_robots)
            else:
                _assign(data, a.key, v, n_robots, f"{what} {i}")
        shown = {a.key: shown[a.key] for a in spec.axes}
        try:
            sc = cfg.from_dict(data)
        except ConfigError as exc:
            desc = ", ".join(f"{k}={_fmt(v)}" for k, v in shown.items())
            raise ConfigError(f"{what} {i} ({desc}): {exc}") from None
        for plant in spec.plants if sc.faults else ():
            try:
                check_plant(sc, plant)
            except ConfigError as exc:
                desc = ", ".join(f"{k}={_fmt(v)}" for k, v in shown.items())
                raise ConfigError(f"{what} {i} ({desc}): {exc}") from None
        out.append(Point(i, shown, sc))
    return out


def _assign_scaled(data: dict, axis: Axis, factor: float, is_int: bool, n_robots: int) -> None:
    """``axis.key`` = factor * ``axis.scale_of``; a ``[*]`` scale_of is read robot by robot."""
    m, ref = _ROBOT_KEY.match(axis.key), _ROBOT_KEY.match(axis.scale_of)
    if m and ref and ref[1] == "*":
        robots = data["formation"]["robots"]
        for i in _robot_indices(m[1], n_robots, axis.key):
            v = factor * robots[i][ref[2]]
            robots[i][m[2]] = _round(v) if is_int else v
        return
    v = factor * _get(data, axis.scale_of)
    _assign(data, axis.key, _round(v) if is_int else v, n_robots, axis.key)


def to_dict(spec: SweepSpec) -> dict[str, Any]:
    """The sweep as plain data (``sweep.json``): name, plants, design, criteria, axes, the
    base scenario's TOML text; and ``variants`` (name, set, baseline) when it has any."""
    out = {"name": spec.name, "plants": list(spec.plants),
            "design": dataclasses.asdict(spec.design), "criteria": dataclasses.asdict(spec.criteria),
            "axes": [{k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in dataclasses.asdict(a).items() if v is not None and v is not False}
                     for a in spec.axes],
            "base_scenario": cfg.dumps_toml(spec.base),
            "source": str(spec.source) if spec.source else None}
    if spec.variants:
        out["variants"] = [{"name": v.name, "set": dict(v.settings), "baseline": v.baseline,
                            **({"calibrate": v.calibrate.as_dict()} if v.calibrate else {}),
                            **({"plants": list(v.plants)} if v.plants else {}),
                            **({"convergence": False} if not v.convergence else {})}
                           for v in spec.variants]
    return out
