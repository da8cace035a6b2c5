"""Scenario configuration: frozen dataclasses, TOML loading and the one validation step.

This module owns every number a run depends on. The defaults are the values of the paper's
section 8 (see ``docs/NOTES.md``); the values the paper leaves out are chosen here,
explained in docs/scenarios.md ("Choices the paper leaves open") and configurable.

Each field is declared once: ``param(default, unit=..., gt/ge/lt/le=...)`` holds its unit and
range (:mod:`snake_mj.core.params`), a ``Literal[...]`` type its choices, the docstring under it
what it means. Simplified-model quantities follow the paper: ``phi`` and the gait amplitude are
*metres* (transversal link displacement); angles in TOML are in degrees only where the name
says ``_deg``.

Loading is strict: unknown keys, wrong types, NaN/inf and out-of-range values raise
:class:`ConfigError` with a message naming the dotted field, the value and the allowed range;
the rules between fields are :func:`_cross_checks`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from snake_mj.core import params
from snake_mj.core.fault_config import POSITION_MAX, FaultConfig, check_faults, describe_faults
from snake_mj.core.params import ConfigError, FieldSpec, Range, param, to_dict

__all__ = [
    "ConfigError", "FieldSpec", "Range", "param", "to_dict", "RobotConfig", "GaitConfig",
    "GainsConfig", "GuidanceConfig", "FilterConfig", "RobotInit", "FormationConfig", "StartupConfig",
    "SimulationConfig", "MujocoConfig", "ModelConfig", "FaultConfig", "Scenario", "DEFAULT_CONTROLLER",
    "field_specs", "from_dict", "validate", "load",
    "read_toml", "dumps_toml",
]


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotConfig:
    """The simplified snake model's parameters (paper section 2, eqs 1-9)."""

    n_links: int = param(10, unit="-", ge=2, le=1000)
    """N, number of links."""
    link_length: float = param(0.14, unit="m", gt=0)
    """l, length of one link."""
    link_mass: float = param(1.0, unit="kg", gt=0)
    """m, mass of one link."""
    c_t: float = param(1.0, unit="kg/s", gt=0)
    """Viscous friction coefficient along a link."""
    c_n: float = param(3.0, unit="kg/s", gt=0)
    """Viscous friction coefficient across a link; must exceed c_t."""
    lambda1: float = param(0.5, unit="1/s", gt=0)
    """λ1, rotational damping of the simplified heading dynamics (7)."""
    lambda2: float = param(20.0, unit="1/(m s)", gt=0)
    """λ2, gain from joint offset to turning in (7)."""
    sway_sin: float = param(0.0, unit="rad/m", ge=-1000, le=1000)
    """Heading sway beyond the paper (docs/calibration.md), with ``sway_cos``: the simplified
    plant reports its heading as θ + sway_sin f_sin(φ) + sway_cos f_cos(φ), where (f_sin,
    f_cos) are the joint wave's sine and cosine amplitudes
    (:func:`snake_mj.core.simplified_model.wave_features`; α sin λ and α cos λ for the gait
    (10)), and v_θ with its rate. 0 (both): the paper's model. The MuJoCo plant
    ignores it: its snake sways by its own physics, which ``snake-mj calibrate`` measures."""
    sway_cos: float = param(0.0, unit="rad/m", ge=-1000, le=1000)
    """See ``sway_sin``."""


MODEL_FIELDS = ("c_t", "c_n", "lambda1", "lambda2")
"""The fields of :class:`RobotConfig` a ``[model]`` may set for the controller."""


def _robot_values(*names: str):
    """Class decorator: a field per name of :class:`RobotConfig`, of its type and unit, default
    0 (meaning "the robot's value") and range [0, inf): the fields are declared once, on
    the robot."""
    robot = {f.name: f for f in dataclasses.fields(RobotConfig)}

    def add(cls: type) -> type:
        for name in names:
            cls.__annotations__[name] = robot[name].type
            setattr(cls, name, param(0.0, unit=robot[name].metadata["unit"], ge=0))
        return cls
    return add


@dataclass(frozen=True)
@_robot_values(*MODEL_FIELDS)
class ModelConfig:
    """What the controller believes: the simplified model's parameters where they differ from
    the plant's (a calibrated model). Its fields are :data:`MODEL_FIELDS` of
    :class:`RobotConfig` (c_t, c_n [kg/s], λ1 [1/s], λ2 [1/(m s)]); a field left at 0 means
    "the robot's value"; the resolved c_n must exceed the resolved c_t. The plants always use
    ``[robot]`` (:meth:`Scenario.controller_model` gives the controller's robot)."""


@dataclass(frozen=True)
class GaitConfig:
    """Lateral-undulation gait, the virtual holonomic constraint (10)."""

    amplitude: float = param(0.045, unit="m", ge=0)
    """α, joint oscillation amplitude (simplified coordinates)."""
    phase_shift_deg: float = param(40.0, unit="deg", ge=-360, le=360)
    """δ, phase shift between consecutive joints."""

    @property
    def phase_shift(self) -> float:
        """δ in radians."""
        return math.radians(self.phase_shift_deg)


@dataclass(frozen=True)
class GainsConfig:
    """Controller gains of section 8."""

    k_p: float = param(20.0, unit="1/s^2", gt=0)
    """Joint position gain in (12)."""
    k_d: float = param(5.0, unit="1/s", gt=0)
    """Joint velocity gain in (12)."""
    k_theta: float = param(0.1, unit="1/s^2", gt=0)
    """Heading gain in (17)."""
    k_z0: float = param(5.0, unit="1/s", gt=0)
    """Tangential position gain in (23)."""
    k_z1: float = param(0.5, unit="1/s", gt=0)
    """Backstepping gain in (29)."""
    k_z2: float = param(0.1, unit="1/s", gt=0)
    """Backstepping gain in (35)."""


@dataclass(frozen=True)
class GuidanceConfig:
    """Line-of-sight guidance (14) and the guards of the static compensator (17)."""

    look_ahead: float = param(2.8, unit="m", gt=0)
    """Δ, look-ahead distance."""
    reference_derivatives: Literal["model", "filter"] = "filter"
    """How θ̇_ref and θ̈_ref are obtained: ``"filter"`` passes θ_ref through a second-order
    reference model (natural frequency ``derivative_filter_omega``, damping 1) and uses its
    states; ``"model"`` differentiates (14) analytically through the simplified model's
    d p̄_y/dt and d² p̄_y/dt² evaluated on the reduced state. "filter" is the default because it
    transfers: on a rotational snake the estimated v_θ and v_n sway with the gait, and "model"
    leaves a heading bias there (docs/transfer.md says why)."""
    derivative_filter_omega: float = param(2.0, unit="rad/s", gt=0, le=1e4)
    """Natural frequency of the θ_ref reference model when ``reference_derivatives="filter"``."""
    vt_min: float = param(0.05, unit="m/s", gt=0)
    """Singularity guard of (17): v_t is replaced by max(v_t, vt_min) in the division."""


@dataclass(frozen=True)
class FilterConfig:
    """Reference filter (19) for φ_o and the other derivative estimates the paper leaves open."""

    omega_n: float = param(4.0, unit="rad/s", gt=0, le=1e4)
    """ω_n, natural frequency of the φ_o reference filter (19)."""
    damping: float = param(1.0, unit="-", gt=0)
    """ψ_f, damping ratio of (19)."""
    delta2_tau: float = param(0.1, unit="s", gt=0)
    """Time constant of the dirty-derivative filter that gives δ̇2 for (35)."""
    delta1_min: float = param(1e-4, unit="m/s^2 per rad/s", gt=0)
    """Singularity guard of (29): |δ1| is kept >= delta1_min (its sign kept)."""


@dataclass(frozen=True)
class RobotInit:
    """One robot of the formation: its path, its place in the formation and its initial state."""

    id: int = param(unit="-")
    """1-based robot number, as in the paper (required; 1, 2, ..., n in order)."""
    y_path: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """The robot's straight path is y = y_path."""
    offset_x: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """D_x, desired along-path position in the formation; d_ji = D_xj - D_xi."""
    x0: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """Initial centre-of-mass x."""
    y0: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """Initial centre-of-mass y."""
    theta0_deg: float = param(0.0, unit="deg", ge=-360, le=360)
    """Initial heading."""
    vt0: float = param(0.1, unit="m/s", ge=-10, le=10)
    """Initial tangential velocity (the paper uses 0.1 to avoid the singularity of (17)); at
    most 10 m/s either way, fifty times the paper's v_d."""


@dataclass(frozen=True)
class FormationConfig:
    """Formation law (51) in NOTES.md's corrected form."""

    v_d: float = param(0.2, unit="m/s", gt=0)
    """Desired speed of the formation reference point."""
    a: float = param(0.1, unit="m/s", gt=0)
    """Bound of g: g(x) = (2a/π) atan(x) ∈ (-a, a)."""
    gamma: float | tuple[tuple[float, ...], ...] = param(1.0, unit="-", ge=0)
    """Linkage γ_ij: a number (every pair linked with that weight) or a symmetric matrix with
    zero diagonal (the range holds for every entry)."""
    robots: tuple[RobotInit, ...] = (RobotInit(id=1, y_path=1.0),)
    """The robots, numbered 1..n in order."""

    def gamma_matrix(self) -> tuple[tuple[float, ...], ...]:
        """γ as an n x n matrix (zero diagonal)."""
        n = len(self.robots)
        if isinstance(self.gamma, (int, float)):
            return tuple(tuple(0.0 if i == j else float(self.gamma) for j in range(n)) for i in range(n))
        return self.gamma


@dataclass(frozen=True)
class StartupConfig:
    """Start-up options of the paper's controller, beyond the paper (docs/transfer_envelope.md,
    "Soft start"); the defaults are off, the paper's controller bit for bit."""

    ramp_time: float = param(0.0, unit="s", ge=0, le=1e6)
    """T, soft start of v_t,ref: over 0 <= t < T it goes from ``ramp_from`` to (51)'s value,
    v_t,ref = v_0 + s(t/T) (v_(51) - v_0), the ramp's derivative included in v̇_t,ref; (51)
    itself from T on. 0: off."""
    ramp_shape: Literal["cosine", "linear"] = "cosine"
    """s(u) of the soft start: ``"cosine"`` (1 - cos πu)/2 (no step in v̇_t,ref at 0 and T) or
    ``"linear"`` u."""
    ramp_from: Literal["initial", "zero"] = "initial"
    """v_0 of the soft start: each robot's v_t at reset (``"initial"``) or 0 (``"zero"``)."""


@dataclass(frozen=True)
class SimulationConfig:
    """Time axis of a run."""

    duration: float = param(60.0, unit="s", gt=0, le=1e6)
    """Simulated time (a whole number of control periods)."""
    dt: float = param(0.01, unit="s", gt=0, le=1.0)
    """Control period: the controller is evaluated every dt and its output held (zero-order
    hold) on both plants. The simplified plant is integrated with ``integrator`` at this step."""
    integrator: Literal["rk4", "euler"] = "rk4"
    """Integrator of the simplified plant over one control period."""
    substeps: int = param(1, unit="-", ge=1, le=1000)
    """RK4 steps per control period on the simplified plant (the MuJoCo plant's step is
    ``mujoco.timestep``)."""
    seed: int = param(0, unit="-", ge=0, le=2**32 - 1)
    """Seed of the run's one random generator (numpy ``default_rng(seed)``), from which every
    random fault (noise, drop, jitter) draws in a fixed order: the same seed gives a
    bit-identical run, another seed another draw. Recorded with the run; without random
    faults nothing draws from it."""
    record_every: int = param(1, unit="-", ge=1, le=10**6)
    """Record every k-th control step, and the last one: long runs fit in memory (the
    controller still runs every step; metrics and sinks read the recorded samples)."""


@dataclass(frozen=True)
class MujocoConfig:
    """The full-dynamics MuJoCo plant (friction model, actuation, joint map)."""

    friction: Literal["viscous", "coulomb"] = "viscous"
    """``"viscous"`` (the paper's per-link linear anisotropic drag, applied as forces) or
    ``"coulomb"`` (anisotropic Coulomb friction through capsule-floor contact pairs, gravity on)."""
    actuation: Literal["computed_torque", "servo"] = "computed_torque"
    """``"computed_torque"`` (collocated partial feedback linearisation, the joints follow ū) or
    ``"servo"`` (torque-limited PD position servos, MuJoCo actuators integrated implicitly, with
    velocity feedforward, tracking the set point ``servo_setpoint``)."""
    timestep: float = param(0.001, unit="s", gt=0, le=0.1)
    """Physics step; simulation.dt must be an integer multiple of it."""
    link_radius: float = param(0.02, unit="m", gt=0)
    """Capsule radius of a link; below half the link length."""
    joint_map: Literal["linear"] = "linear"
    """Map between simplified coordinates φ [m] and joint angles q [rad]: ``"linear"`` is
    q = φ / joint_map_length (NOTES.md: angle ≈ φ / link length)."""
    joint_map_length: float = param(0.0, unit="m", ge=0)
    """Length of the joint map; 0 means the robot's link length."""
    mu_t: float = param(0.1, unit="-", gt=0)
    """Coulomb friction coefficient along a link (coulomb mode)."""
    mu_n: float = param(0.3, unit="-", gt=0)
    """Coulomb friction coefficient across a link (coulomb mode); must exceed mu_t."""
    servo_kp: float = param(3000.0, unit="N m/rad", gt=0)
    """Servo position gain k_p (servo actuation; default sized in
    snake_mj/plants/mujoco/actuation.py: first bending mode of the servoed body at 88 rad/s,
    8x the gait frequency)."""
    servo_kd: float = param(20.0, unit="N m s/rad", ge=0)
    """Servo velocity gain k_v, on the velocity error q̇_set - q̇ (velocity feedforward);
    MuJoCo integrates it implicitly, so it is not bounded by the physics step."""
    torque_limit: float = param(80.0, unit="N m", gt=0)
    """Servo torque limit, at most max_torque (the gait needs about 8 N m in steady state and
    up to 54 N m in the triangle's start-up, measured in computed-torque mode)."""
    servo_setpoint: Literal["joint_law", "reference"] = "joint_law"
    """What the servos track: ``"joint_law"`` (the joint trajectory that the joint law (12)
    commands: the set point integrates ū from the joints' state at the start, so its error to
    φ_ref decays as (13), as under computed torque) or ``"reference"`` (φ_ref(τ) itself, which
    steps the joints onto the gait at the start)."""
    max_torque: float = param(1e3, unit="N m", gt=0)
    """Divergence guard: a commanded joint torque beyond this stops the run."""


DEFAULT_CONTROLLER = "snake_mj.control.paper:PaperController"
"""``Scenario.controller`` when none is named: the paper's controller."""


@dataclass(frozen=True)
class Scenario:
    """A complete scenario: everything a run depends on."""

    name: str = "scenario"
    controller: str = DEFAULT_CONTROLLER
    """The controller class, ``"package.module:Class"``, built as ``Class(scenario)`` and
    implementing :class:`snake_mj.control.base.Controller`. The paper's is the default
    (:data:`DEFAULT_CONTROLLER`, imported directly, not through this string)."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    startup: StartupConfig = field(default_factory=StartupConfig)
    """Start-up options beyond the paper (``[startup]``; off by default)."""
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    """The controller's model where it is not the robot's (``[model]``; defaults: the robot's)."""
    faults: tuple[FaultConfig, ...] = ()
    """Faults and disturbances (``[[faults]]``, snake_mj.core.fault_config; docs/faults.md); none by
    default."""

    @property
    def n_robots(self) -> int:
        return len(self.formation.robots)

    def controller_model(self) -> RobotConfig:
        """The robot the controller believes: ``robot`` with the nonzero ``[model]`` fields in
        place of its c_t, c_n, λ1, λ2 (the plants use ``robot`` itself)."""
        overrides = {name: getattr(self.model, name) for name in MODEL_FIELDS
                     if getattr(self.model, name) != 0}
        return dataclasses.replace(self.robot, **overrides) if overrides else self.robot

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


def field_specs() -> list[FieldSpec]:
    """Every leaf setting of a scenario as declared: dotted path (``formation.robots[].x0`` for
    each robot's), type, default, unit, range and choices."""
    return list(params.describe(Scenario))


def field_range(path: str) -> Range:
    """The declared range of the leaf setting ``path`` (e.g. ``simulation.duration``), for the
    checks of values that reach it by another way (a CLI flag): they state the same range."""
    for spec in params.describe(Scenario):
        if spec.path == path and spec.range is not None:
            return spec.range
    raise KeyError(path)  # programming error: no such numeric field


# --------------------------------------------------------------------------------------------
# Validation: the per-field rules of the declarations, then the rules between fields.
# --------------------------------------------------------------------------------------------


def _cross_checks(sc: Scenario) -> None:
    """The rules between fields (and of the whole formation) that no declaration can state.

    Runs after :func:`params.check`, so every value has its type and range here.
    """
    r = sc.robot
    if r.c_n <= r.c_t:
        raise ConfigError(
            f"robot.c_n = {r.c_n!r}: must be greater than robot.c_t = {r.c_t!r} "
            "(the gait propels the snake only when c_n > c_t)"
        )
    believed = sc.controller_model()
    if believed is not r and believed.c_n <= believed.c_t:
        raise ConfigError(
            f"model.c_n = {sc.model.c_n!r} (0: robot.c_n): the controller's c_n = {believed.c_n!r} "
            f"must be greater than its c_t = {believed.c_t!r} (model.c_t = {sc.model.c_t!r}, "
            "0: robot.c_t)"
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
        if n > 1 and gamma == 0:
            raise ConfigError("formation.gamma = 0: robots must be linked (gamma > 0) when n > 1")
    else:
        if len(gamma) != n or any(len(row) != n for row in gamma):
            raise ConfigError(f"formation.gamma: must be a {n}x{n} matrix (one row per robot)")
        for i in range(n):
            for j in range(n):
                g = gamma[i][j]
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
    if sc.faults:
        check_faults(sc.faults, n_robots=n, n_links=r.n_links, dt=sim.dt,
                     robot_friction=(r.c_t, r.c_n), coulomb=(mj.mu_t, mj.mu_n))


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
# Loading and writing
# --------------------------------------------------------------------------------------------


def from_dict(data: dict[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from nested dictionaries (as TOML gives)."""
    return validate(params.build(Scenario, data))


def validate(sc: Scenario) -> Scenario:
    """Check a scenario (loaded or built in Python) against every rule; returns it."""
    params.check(sc)
    _cross_checks(sc)
    return sc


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
    """The resolved scenario as TOML text (every field, defaults included; ``faults`` only
    when there are some, so a fault-free scenario's text is what it was before faults)."""
    data = to_dict(sc)
    if data["faults"]:   # each entry with the fields of its kind
        data["faults"] = [{k: v for k, v in d.items() if k != "index"}
                          for d in describe_faults(sc.faults)]
    else:
        del data["faults"]
    return params.dumps_toml(data)
