"""Scenario configuration: frozen dataclasses, TOML loading and the one validation step.

This module owns every number a run depends on. The defaults are the values of the paper's
section 8 (see ``../shared/paper/NOTES.md``); the values the paper leaves out are chosen here,
explained in README.md ("Choices the paper leaves open") and configurable.

Units are in the field names' docstrings. Simplified-model quantities follow the paper:
``phi`` and the gait amplitude are *metres* (transversal link displacement), angles in TOML
are given in degrees only where the name says ``_deg``.

Loading is strict: unknown keys, wrong types, NaN/inf and out-of-range values raise
:class:`ConfigError` with a message naming the dotted field, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A scenario value is invalid. The message names the field, the value and what is allowed."""


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotConfig:
    """The simplified snake model's parameters (paper section 2, eqs 1-9)."""

    n_links: int = 10
    """N, number of links (>= 2)."""
    link_length: float = 0.14
    """l, length of one link [m]."""
    link_mass: float = 1.0
    """m, mass of one link [kg]."""
    c_t: float = 1.0
    """Viscous friction coefficient along a link [kg/s]."""
    c_n: float = 3.0
    """Viscous friction coefficient across a link [kg/s]; must exceed c_t."""
    lambda1: float = 0.5
    """λ1, rotational damping of the simplified heading dynamics (7) [1/s]."""
    lambda2: float = 20.0
    """λ2, gain from joint offset to turning in (7) [1/(m s)]."""


@dataclass(frozen=True)
class GaitConfig:
    """Lateral-undulation gait, the virtual holonomic constraint (10)."""

    amplitude: float = 0.045
    """α, joint oscillation amplitude [m] (simplified coordinates)."""
    phase_shift_deg: float = 40.0
    """δ, phase shift between consecutive joints [deg]."""

    @property
    def phase_shift(self) -> float:
        """δ in radians."""
        return math.radians(self.phase_shift_deg)


@dataclass(frozen=True)
class GainsConfig:
    """Controller gains of section 8."""

    k_p: float = 20.0
    """Joint position gain in (12) [1/s^2]."""
    k_d: float = 5.0
    """Joint velocity gain in (12) [1/s]."""
    k_theta: float = 0.1
    """Heading gain in (17) [1/s^2]."""
    k_z0: float = 5.0
    """Tangential position gain in (23) [1/s]."""
    k_z1: float = 0.5
    """Backstepping gain in (29) [1/s]."""
    k_z2: float = 0.1
    """Backstepping gain in (35) [1/s]."""


@dataclass(frozen=True)
class GuidanceConfig:
    """Line-of-sight guidance (14) and the guards of the static compensator (17)."""

    look_ahead: float = 2.8
    """Δ, look-ahead distance [m]."""
    reference_derivatives: str = "filter"
    """How θ̇_ref and θ̈_ref are obtained: ``"filter"`` passes θ_ref through a second-order
    reference model (natural frequency ``derivative_filter_omega``, damping 1) and uses its
    states; ``"model"`` differentiates (14) analytically through the simplified model's
    d p̄_y/dt and d² p̄_y/dt² evaluated on the reduced state. "filter" is the default because it
    transfers: on a rotational snake the estimated v_θ and v_n sway with the gait, and "model"
    leaves a heading bias there (README "Transfer" says why)."""
    derivative_filter_omega: float = 2.0
    """Natural frequency of the θ_ref reference model when ``reference_derivatives="filter"`` [rad/s]."""
    vt_min: float = 0.05
    """Singularity guard of (17): v_t is replaced by max(v_t, vt_min) in the division [m/s]."""


@dataclass(frozen=True)
class FilterConfig:
    """Reference filter (19) for φ_o and the other derivative estimates the paper leaves open."""

    omega_n: float = 4.0
    """ω_n, natural frequency of the φ_o reference filter (19) [rad/s]."""
    damping: float = 1.0
    """ψ_f, damping ratio of (19) [-]."""
    delta2_tau: float = 0.1
    """Time constant of the dirty-derivative filter that gives δ̇2 for (35) [s]."""
    delta1_min: float = 1e-4
    """Singularity guard of (29): |δ1| is kept >= delta1_min (its sign kept) [m/s^2 per rad/s]."""


@dataclass(frozen=True)
class RobotInit:
    """One robot of the formation: its path, its place in the formation and its initial state."""

    id: int
    """1-based robot number, as in the paper."""
    y_path: float = 0.0
    """The robot's straight path is y = y_path [m]."""
    offset_x: float = 0.0
    """D_x, desired along-path position in the formation [m]; d_ji = D_xj - D_xi."""
    x0: float = 0.0
    """Initial centre-of-mass x [m]."""
    y0: float = 0.0
    """Initial centre-of-mass y [m]."""
    theta0_deg: float = 0.0
    """Initial heading [deg]."""
    vt0: float = 0.1
    """Initial tangential velocity [m/s] (the paper uses 0.1 to avoid the singularity of (17))."""


@dataclass(frozen=True)
class FormationConfig:
    """Formation law (51) in NOTES.md's corrected form."""

    v_d: float = 0.2
    """Desired speed of the formation reference point [m/s]."""
    a: float = 0.1
    """Bound of g: g(x) = (2a/π) atan(x) ∈ (-a, a) [m/s]."""
    gamma: float | tuple[tuple[float, ...], ...] = 1.0
    """Linkage γ_ij [-]: a number (every pair linked with that weight) or a symmetric matrix
    with zero diagonal."""
    robots: tuple[RobotInit, ...] = (RobotInit(id=1, y_path=1.0),)
    """The robots, numbered 1..n in order."""

    def gamma_matrix(self) -> tuple[tuple[float, ...], ...]:
        """γ as an n x n matrix (zero diagonal)."""
        n = len(self.robots)
        if isinstance(self.gamma, (int, float)):
            return tuple(tuple(0.0 if i == j else float(self.gamma) for j in range(n)) for i in range(n))
        return self.gamma


@dataclass(frozen=True)
class SimulationConfig:
    """Time axis of a run."""

    duration: float = 60.0
    """Simulated time [s]."""
    dt: float = 0.01
    """Control period [s]: the controller is evaluated every dt and its output held (zero-order
    hold) on both plants. The simplified plant is integrated with ``integrator`` at this step."""
    integrator: str = "rk4"
    """Integrator of the simplified plant over one control period: ``"rk4"`` or ``"euler"``."""
    substeps: int = 1
    """RK4 steps per control period on the simplified plant [-] (the MuJoCo plant's step is
    ``mujoco.timestep``)."""
    seed: int = 0
    """Seed recorded with the run (the simulation itself is deterministic)."""
    record_every: int = 1
    """Record every k-th control step, and the last one [-]: long runs fit in memory (the
    controller still runs every step; metrics and sinks read the recorded samples)."""


@dataclass(frozen=True)
class MujocoConfig:
    """The full-dynamics MuJoCo plant (friction model, actuation, joint map)."""

    friction: str = "viscous"
    """``"viscous"`` (the paper's per-link linear anisotropic drag, applied as forces) or
    ``"coulomb"`` (anisotropic Coulomb friction through capsule-floor contact pairs, gravity on)."""
    actuation: str = "computed_torque"
    """``"computed_torque"`` (collocated partial feedback linearisation, the joints follow ū) or
    ``"servo"`` (torque-limited PD position servos, MuJoCo actuators integrated implicitly, with
    velocity feedforward, tracking the set point ``servo_setpoint``)."""
    timestep: float = 0.001
    """Physics step [s]; simulation.dt must be an integer multiple of it."""
    link_radius: float = 0.02
    """Capsule radius of a link [m]."""
    joint_map: str = "linear"
    """Map between simplified coordinates φ [m] and joint angles q [rad]: ``"linear"`` is
    q = φ / joint_map_length (NOTES.md: angle ≈ φ / link length)."""
    joint_map_length: float = 0.0
    """Length of the joint map [m]; 0 means the robot's link length."""
    mu_t: float = 0.1
    """Coulomb friction coefficient along a link (coulomb mode) [-]."""
    mu_n: float = 0.3
    """Coulomb friction coefficient across a link (coulomb mode) [-]."""
    servo_kp: float = 3000.0
    """Servo position gain k_p [N m/rad] (servo actuation; default sized in
    snake_mj/plants/mujoco/actuation.py: first bending mode of the servoed body at 88 rad/s,
    8x the gait frequency)."""
    servo_kd: float = 20.0
    """Servo velocity gain k_v [N m s/rad], on the velocity error q̇_set - q̇ (velocity
    feedforward); MuJoCo integrates it implicitly, so it is not bounded by the physics step."""
    torque_limit: float = 80.0
    """Servo torque limit [N m] (the gait needs about 8 N m in steady state and up to 54 N m in
    the triangle's start-up, measured in computed-torque mode)."""
    servo_setpoint: str = "joint_law"
    """What the servos track: ``"joint_law"`` (the joint trajectory that the joint law (12)
    commands: the set point integrates ū from the joints' state at the start, so its error to
    φ_ref decays as (13), as under computed torque) or ``"reference"`` (φ_ref(τ) itself, which
    steps the joints onto the gait at the start)."""
    max_torque: float = 1e3
    """Divergence guard: a commanded joint torque beyond this stops the run [N m]."""


@dataclass(frozen=True)
class Scenario:
    """A complete scenario: everything a run depends on."""

    name: str = "scenario"
    controller: str = "snake_mj.control.paper:PaperController"
    """The controller class, ``"package.module:Class"``, built as ``Class(scenario)`` and
    implementing :class:`snake_mj.control.base.Controller`. The paper's is the default."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)

    @property
    def n_robots(self) -> int:
        return len(self.formation.robots)

    def replace(self, **sections: Any) -> "Scenario":
        """A copy with whole sections or dotted fields replaced, validated.

        ``scenario.replace(**{"simulation.duration": 5.0})`` or ``replace(gains=GainsConfig())``.
        """
        data = to_dict(self)
        for key, value in sections.items():
            if dataclasses.is_dataclass(value):
                value = to_dict(value)
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = value
        return from_dict(data)


# --------------------------------------------------------------------------------------------
# Validation rules: one table, checked in one place.
# --------------------------------------------------------------------------------------------

_POSITIVE = (0.0, math.inf, False, False)  # (low, high, low inclusive, high inclusive)
_NONNEG = (0.0, math.inf, True, False)  # inf is never a valid value (module docstring)

_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "robot.n_links": (2, 1000, True, True),
    "robot.link_length": _POSITIVE,
    "robot.link_mass": _POSITIVE,
    "robot.c_t": _POSITIVE,
    "robot.c_n": _POSITIVE,
    "robot.lambda1": _POSITIVE,
    "robot.lambda2": _POSITIVE,
    "gait.amplitude": _NONNEG,
    "gait.phase_shift_deg": (-360.0, 360.0, True, True),
    "gains.k_p": _POSITIVE,
    "gains.k_d": _POSITIVE,
    "gains.k_theta": _POSITIVE,
    "gains.k_z0": _POSITIVE,
    "gains.k_z1": _POSITIVE,
    "gains.k_z2": _POSITIVE,
    "guidance.look_ahead": _POSITIVE,
    "guidance.derivative_filter_omega": (0.0, 1e4, False, True),
    "guidance.vt_min": _POSITIVE,
    "filter.omega_n": (0.0, 1e4, False, True),
    "filter.damping": _POSITIVE,
    "filter.delta2_tau": _POSITIVE,
    "filter.delta1_min": _POSITIVE,
    "formation.v_d": _POSITIVE,
    "formation.a": _POSITIVE,
    "formation.robots.vt0": (-math.inf, math.inf, False, False),
    "simulation.duration": (0.0, 1e6, False, True),
    "simulation.dt": (0.0, 1.0, False, True),
    "simulation.seed": (0, 2**32 - 1, True, True),
    "simulation.substeps": (1, 1000, True, True),
    "simulation.record_every": (1, 10**6, True, True),
    "mujoco.timestep": (0.0, 0.1, False, True),
    "mujoco.link_radius": _POSITIVE,
    "mujoco.joint_map_length": _NONNEG,
    "mujoco.mu_t": _POSITIVE,
    "mujoco.mu_n": _POSITIVE,
    "mujoco.servo_kp": _POSITIVE,
    "mujoco.servo_kd": _NONNEG,
    "mujoco.torque_limit": _POSITIVE,
    "mujoco.max_torque": _POSITIVE,
}

_CHOICES: dict[str, tuple[str, ...]] = {
    "guidance.reference_derivatives": ("model", "filter"),
    "simulation.integrator": ("rk4", "euler"),
    "mujoco.friction": ("viscous", "coulomb"),
    "mujoco.actuation": ("computed_torque", "servo"),
    "mujoco.servo_setpoint": ("joint_law", "reference"),
    "mujoco.joint_map": ("linear",),
}


def _describe(rng: tuple[float, float, bool, bool]) -> str:
    lo, hi, lo_inc, hi_inc = rng
    left = "[" if lo_inc else "("
    right = "]" if hi_inc else ")"
    return f"{left}{lo:g}, {hi:g}{right}"


def _check_range(key: str, value: float, name: str | None = None) -> None:
    """Check ``value`` against the range of table key ``key``; messages say ``name``."""
    name = name or key
    rng = _RANGES.get(key)
    if rng is None or rng[:2] == (-math.inf, math.inf):
        if not math.isfinite(value):
            raise ConfigError(f"{name} = {value!r}: must be a finite number")
        return
    lo, hi, lo_inc, hi_inc = rng
    ok = math.isfinite(value) or (value == hi == math.inf)
    ok = ok and (value > lo or (lo_inc and value == lo)) and (value < hi or (hi_inc and value == hi))
    if not ok:
        raise ConfigError(f"{name} = {value!r}: allowed range is {_describe(rng)}")


def _validate(sc: Scenario) -> None:
    """Cross-field rules that the per-field ranges cannot express."""
    r = sc.robot
    if r.c_n <= r.c_t:
        raise ConfigError(
            f"robot.c_n = {r.c_n!r}: must be greater than robot.c_t = {r.c_t!r} "
            "(the gait propels the snake only when c_n > c_t)"
        )
    robots = sc.formation.robots
    if not robots:
        raise ConfigError("formation.robots = []: at least one robot is required")
    ids = [rb.id for rb in robots]
    if ids != list(range(1, len(robots) + 1)):
        raise ConfigError(f"formation.robots.id = {ids}: ids must be 1, 2, ..., n in order")
    n = len(robots)
    gamma = sc.formation.gamma
    if isinstance(gamma, (int, float)):
        if not (math.isfinite(gamma) and gamma >= 0):
            raise ConfigError(f"formation.gamma = {gamma!r}: allowed range is [0, inf)")
        if n > 1 and gamma == 0:
            raise ConfigError("formation.gamma = 0: robots must be linked (gamma > 0) when n > 1")
    else:
        if len(gamma) != n or any(len(row) != n for row in gamma):
            raise ConfigError(f"formation.gamma: must be a {n}x{n} matrix (one row per robot)")
        for i in range(n):
            for j in range(n):
                g = gamma[i][j]
                if not (math.isfinite(g) and g >= 0):
                    raise ConfigError(f"formation.gamma[{i}][{j}] = {g!r}: allowed range is [0, inf)")
                if i == j and g != 0:
                    raise ConfigError(f"formation.gamma[{i}][{i}] = {g!r}: the diagonal must be 0")
                if gamma[i][j] != gamma[j][i]:
                    raise ConfigError(f"formation.gamma[{i}][{j}] = {g!r}: the matrix must be symmetric")
        if n > 1 and not _connected(gamma):
            raise ConfigError("formation.gamma: the linkage graph must be connected "
                              "(zero eigenvalue of Γ of multiplicity one, Theorem 3)")
    sim = sc.simulation
    if sim.dt > sim.duration:
        raise ConfigError(f"simulation.dt = {sim.dt!r}: must not exceed simulation.duration = {sim.duration!r}")
    mj = sc.mujoco
    ratio = sim.dt / mj.timestep
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ConfigError(
            f"simulation.dt = {sim.dt!r}: the control period must be an integer multiple of "
            f"mujoco.timestep = {mj.timestep!r}"
        )
    if mj.mu_n <= mj.mu_t:
        raise ConfigError(f"mujoco.mu_n = {mj.mu_n!r}: must be greater than mujoco.mu_t = {mj.mu_t!r}")
    if mj.torque_limit > mj.max_torque:
        raise ConfigError(
            f"mujoco.torque_limit = {mj.torque_limit!r}: must not exceed mujoco.max_torque = "
            f"{mj.max_torque!r} (a saturated servo would trip the divergence guard)"
        )
    if mj.link_radius * 2 >= r.link_length:
        raise ConfigError(
            f"mujoco.link_radius = {mj.link_radius!r}: allowed range is (0, {r.link_length / 2:g}) "
            "(capsules must be shorter than a link)"
        )
    periods = sim.duration / sim.dt
    if abs(periods - round(periods)) > 1e-6 * max(1.0, periods):
        raise ConfigError(f"simulation.duration = {sim.duration!r}: must be a whole number of "
                          f"control periods (simulation.dt = {sim.dt!r})")


def _connected(gamma: tuple[tuple[float, ...], ...]) -> bool:
    n = len(gamma)
    seen, stack = {0}, [0]
    while stack:
        i = stack.pop()
        for j in range(n):
            if gamma[i][j] > 0 and j not in seen:
                seen.add(j)
                stack.append(j)
    return len(seen) == n


# --------------------------------------------------------------------------------------------
# dict <-> dataclass
# --------------------------------------------------------------------------------------------


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'scenario'}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ConfigError(
            f"{where}{unknown[0]}: unknown key (allowed keys: {', '.join(sorted(names))})"
        )
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{prefix}.{f.name}: required key is missing")
            continue
        kwargs[f.name] = _convert(hints[f.name], data[f.name], f"{prefix}.{f.name}" if prefix else f.name)
    return cls(**kwargs)


def _convert(tp: Any, value: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, name)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        # float | matrix (formation.gamma)
        if isinstance(value, (list, tuple)):
            rows = []
            for i, row in enumerate(value):
                if not isinstance(row, (list, tuple)):
                    raise ConfigError(f"{name}[{i}] = {row!r}: expected a list of numbers")
                rows.append(tuple(_convert(float, v, f"{name}[{i}][{j}]") for j, v in enumerate(row)))
            return tuple(rows)
        return _convert(next(a for a in args if a is float), value, name)
    if origin is tuple:
        (item,) = typing.get_args(tp)[:1]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} = {value!r}: expected a list")
        out = []
        for i, v in enumerate(value):
            out.append(_convert(item, v, f"{name}[{i}]"))
        return tuple(out)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} = {value!r}: expected an integer")
        _check_range(_range_key(name), value, name)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} = {value!r}: expected a number")
        value = float(value)
        _check_range(_range_key(name), value, name)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: expected a string")
        choices = _CHOICES.get(name)
        if choices is not None and value not in choices:
            raise ConfigError(f"{name} = {value!r}: allowed values are {', '.join(map(repr, choices))}")
        return value
    raise TypeError(f"unsupported config type {tp!r} for {name}")  # programming error


def _range_key(name: str) -> str:
    """The range table's key of a field: formation.robots[1].x0 -> formation.robots.x0."""
    return re.sub(r"\[\d+\]", "", name)


def from_dict(data: dict[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from nested dictionaries (as TOML gives)."""
    sc = _build(Scenario, data, "")
    # Every field is range-checked on conversion; defaults are re-checked too by round-tripping
    # through to_dict, so a Scenario built from Python objects is held to the same rules.
    _check_all(sc)
    _validate(sc)
    return sc


def _check_all(obj: Any, prefix: str = "") -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value):
            _check_all(value, name)
        elif isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
            for i, v in enumerate(value):
                _check_all(v, f"{name}[{i}]")
        elif isinstance(value, bool):
            continue
        elif isinstance(value, (int, float)):
            _check_range(_range_key(name), value, name)
        elif isinstance(value, str) and name in _CHOICES and value not in _CHOICES[name]:
            raise ConfigError(f"{name} = {value!r}: allowed values are {', '.join(map(repr, _CHOICES[name]))}")


def validate(sc: Scenario) -> Scenario:
    """Check a scenario built in Python against the same rules as a loaded one."""
    _check_all(sc)
    _validate(sc)
    return sc


def to_dict(obj: Any) -> Any:
    """Nested plain data (TOML/JSON-ready) of a config dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def load(path: str | Path) -> Scenario:
    """Load and validate a scenario TOML file.

    Raises :class:`ConfigError` for a missing or malformed file and for any invalid value. The
    scenario's ``name`` defaults to the file's stem.
    """
    path = Path(path)
    data = read_toml(path)
    data.setdefault("name", path.stem)
    return from_dict(data)


def read_toml(path: Path, what: str = "scenario file") -> dict[str, Any]:
    """The TOML file's tables; a missing, unreadable or malformed file is a ConfigError."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML ({exc})") from None


def dumps_toml(sc: Scenario) -> str:
    """The resolved scenario as TOML text (every field, defaults included)."""
    data = to_dict(sc)
    # top-level keys (name, controller) must precede the first [section] table
    top = {key: value for key, value in data.items() if not isinstance(value, dict)}
    lines = [f"{key} = {_toml_value(value)}" for key, value in top.items()] + [""]
    for section, values in data.items():
        if section in top:
            continue
        robots = values.pop("robots", None) if section == "formation" else None
        lines.append(f"[{section}]")
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
        for rb in robots or ():
            lines.append(f"[[{section}.robots]]")
            for key, value in rb.items():
                lines.append(f"{key} = {_toml_value(value)}")
            lines.append("")
    return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)
