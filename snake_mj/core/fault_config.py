"""Faults and disturbances of a scenario: the ``[[faults]]`` entries, declared and checked once.

Each entry is one :class:`FaultConfig`: a ``kind``, a window [``start_s``, ``end_s``) (``end_s``
0: never ends), a ``robot`` and a ``joint`` (1-based, 0 = all) and the fields of its kind
(:data:`KIND_FIELDS`). A field that has no meaning for the entry's kind must keep its default.
:func:`check_faults` holds the entries to the rules between fields (run by the scenario's one
validation step); :func:`check_plant` refuses, before a run starts, a fault that has no meaning
on the plant it would run on. :func:`ground_patches` resolves ``ground`` entries to the
:class:`~snake_mj.core.ground.GroundPatch` values the plants take. What each kind does on each
plant, the seed and the record: docs/faults.md. The runtime is snake_mj.simulation.fault_runtime.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from snake_mj.core.ground import GroundPatch
from snake_mj.core.params import ConfigError, param

FaultKind = Literal["noise", "bias", "quantise", "delay", "drop", "jitter", "lock", "limp",
                    "torque_limit", "gain_loss", "ground", "push", "stop"]
StateField = Literal["phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt"]

FIELD_UNITS = {"phi": "m", "v_phi": "m/s", "theta": "rad", "v_theta": "rad/s", "px": "m",
               "py": "m", "vt": "m/s", "vn": "m/s", "pt": "m"}
"""The unit of each ReducedState field (the unit of sigma, value and step on that field)."""
JOINT_FIELDS = ("phi", "v_phi")
MEASUREMENT = ("noise", "bias", "quantise")
ACTUATOR = ("limp", "torque_limit", "gain_loss")
RANDOM = ("noise", "drop", "jitter")
"""The kinds that draw from the run's generator (seeded by simulation.seed)."""
POSITION_MAX = 1e4
"""Bound of the world-frame positions and offsets a scenario gives [m] (paths, formation
offsets, starts: snake_mj.core.config; a ground patch's x, y range): 10 km, far beyond any
formation, and small enough that sums, squares and products stay finite (1e308 overflowed)."""
FORCE_MAX = 1e4
"""Bound of a push's force components [N]: a thousand times a 1 kg link's weight, far beyond
anything the snakes survive; it keeps the plants' arithmetic finite (1e308 overflowed)."""
IMPULSE_MAX = 1e3
"""Bound of a push's impulse components [N s] (applied as impulse/dt: 1e5 N at dt = 0.01 s)."""


@dataclass(frozen=True)
class FaultConfig:
    """One fault: what (``kind``), when (``start_s`` .. ``end_s``), where (``robot``, ``joint``)
    and how much (the fields of its kind). Units of sigma, value and step are those of
    ``field``: m (phi, px, py, pt), rad (theta), m/s (v_phi, vt, vn), rad/s (v_theta)."""

    kind: FaultKind
    """noise, bias, quantise (measurement); delay, drop, jitter (timing); lock, limp,
    torque_limit, gain_loss (actuators); ground (a friction patch); push; stop (formation)."""
    start_s: float = param(0.0, unit="s", ge=0)
    """Time the fault begins."""
    end_s: float = param(0.0, unit="s", ge=0)
    """Time it ends (exclusive); 0: never ends. Must exceed start_s otherwise."""
    robot: int = param(0, unit="-", ge=0)
    """1-based robot the fault acts on; 0: every robot."""
    joint: int = param(0, unit="-", ge=0)
    """1-based joint (1..N-1) for joint faults and the joint fields phi, v_phi; 0: every joint."""
    field: StateField = "theta"
    """The reduced-state field a noise, bias or quantise fault corrupts (as the controller reads it)."""
    sigma: float = param(0.0, unit="unit of field", ge=0)
    """noise: standard deviation of the Gaussian noise added each control period."""
    value: float = param(0.0, unit="unit of field")
    """bias: constant added to the field."""
    step: float = param(0.0, unit="unit of field", ge=0)
    """quantise: the field is rounded to a multiple of step (must be > 0)."""
    periods: int = param(0, unit="control periods", ge=0, le=100_000)
    """delay: the controller reads the state of this many control periods ago."""
    probability: float = param(0.0, unit="-", ge=0, le=1)
    """drop: chance that a control update is lost each period (the last command is held)."""
    max_s: float = param(0.0, unit="s", ge=0)
    """jitter: each command takes effect δ ~ U(0, max_s) late (max_s < simulation.dt)."""
    gain: float = param(1.0, unit="-", ge=0)
    """gain_loss: factor on the joint's actuator effort (1 healthy)."""
    limit_nm: float = param(0.0, unit="N m", ge=0)
    """torque_limit: hinge torque saturated to ±limit_nm (must be > 0; MuJoCo only)."""
    x_min: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """ground: the patch's x range [x_min, x_max] (world frame)."""
    x_max: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    y_min: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    """ground: the patch's y range [y_min, y_max]."""
    y_max: float = param(0.0, unit="m", ge=-POSITION_MAX, le=POSITION_MAX)
    c_t: float = param(0.0, unit="kg/s", ge=0)
    """ground: viscous c_t on the patch (viscous ground: simplified, MuJoCo viscous); 0: robot.c_t."""
    c_n: float = param(0.0, unit="kg/s", ge=0)
    """ground: viscous c_n on the patch; 0: robot.c_n."""
    mu_t: float = param(0.0, unit="-", ge=0)
    """ground: Coulomb μ_t on the patch (MuJoCo coulomb); 0: mujoco.mu_t."""
    mu_n: float = param(0.0, unit="-", ge=0)
    """ground: Coulomb μ_n on the patch; 0: mujoco.mu_n."""
    force_x_n: float = param(0.0, unit="N", ge=-FORCE_MAX, le=FORCE_MAX)
    """push: world-x force held over the window."""
    force_y_n: float = param(0.0, unit="N", ge=-FORCE_MAX, le=FORCE_MAX)
    """push: world-y force held over the window."""
    impulse_x_ns: float = param(0.0, unit="N s", ge=-IMPULSE_MAX, le=IMPULSE_MAX)
    """push: world-x impulse, applied as impulse/dt over the control period starting at start_s."""
    impulse_y_ns: float = param(0.0, unit="N s", ge=-IMPULSE_MAX, le=IMPULSE_MAX)
    """push: world-y impulse (as impulse_x_ns)."""
    link: int = param(0, unit="-", ge=0)
    """push: 1-based link it acts on (MuJoCo; the simplified plant pushes the centre of mass);
    0: the middle link, (N + 1) // 2."""

    @property
    def impulse(self) -> bool:
        return self.impulse_x_ns != 0 or self.impulse_y_ns != 0

    def active(self, t: float, dt: float) -> bool:
        """Whether the fault acts in the control period starting at ``t`` [s] (period ``dt``):
        from start_s until end_s (exclusive; 0: never ends), an impulse in one period only.
        Times within 1e-9 s of an edge count as on it (t = k dt is not exact in floats)."""
        if self.kind == "push" and self.impulse:
            return self.start_s - 1e-9 <= t < self.start_s + dt - 1e-9
        return t >= self.start_s - 1e-9 and (self.end_s == 0 or t < self.end_s - 1e-9)

    def label(self, i: int) -> str:
        """``faults[i] (kind)``, how errors and records name the entry."""
        return f"faults[{i}] ({self.kind})"


_COMMON = ("kind", "start_s", "end_s", "robot")
KIND_FIELDS: dict[str, tuple[str, ...]] = {
    "noise": ("joint", "field", "sigma"),
    "bias": ("joint", "field", "value"),
    "quantise": ("joint", "field", "step"),
    "delay": ("periods",),
    "drop": ("probability",),
    "jitter": ("max_s",),
    "lock": ("joint",),
    "limp": ("joint",),
    "torque_limit": ("joint", "limit_nm"),
    "gain_loss": ("joint", "gain"),
    "ground": ("x_min", "x_max", "y_min", "y_max", "c_t", "c_n", "mu_t", "mu_n"),
    "push": ("force_x_n", "force_y_n", "impulse_x_ns", "impulse_y_ns", "link"),
    "stop": (),
}
"""The fields meaningful for each kind besides kind, start_s, end_s and robot."""
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(FaultConfig)}


def check_faults(faults: tuple[FaultConfig, ...], *, n_robots: int, n_links: int, dt: float,
                 robot_friction: tuple[float, float], coulomb: tuple[float, float]) -> None:
    """The rules of each fault entry no declaration states (ConfigError naming the dotted field
    and the allowed range). ``robot_friction``: (robot.c_t, robot.c_n); ``coulomb``: (mu_t, mu_n)."""
    for i, f in enumerate(faults):
        at = f"faults[{i}]"
        allowed = _COMMON + KIND_FIELDS[f.kind]
        for name, default in _DEFAULTS.items():
            if name not in allowed and getattr(f, name) != default:
                raise ConfigError(f"{at}.{name} = {getattr(f, name)!r}: has no meaning for kind = "
                                  f"{f.kind!r} (its fields: {', '.join(allowed)})")
        if f.end_s != 0 and f.end_s <= f.start_s:
            raise ConfigError(f"{at}.end_s = {f.end_s!r}: must be greater than {at}.start_s = "
                              f"{f.start_s!r} (0: never ends)")
        if f.robot > n_robots:
            raise ConfigError(f"{at}.robot = {f.robot}: allowed range is [0, {n_robots}] "
                              "(1-based robot, 0: every robot)")
        if f.joint > n_links - 1:
            raise ConfigError(f"{at}.joint = {f.joint}: allowed range is [0, {n_links - 1}] "
                              "(1-based joint, 0: every joint)")
        if f.kind in MEASUREMENT and f.joint != 0 and f.field not in JOINT_FIELDS:
            raise ConfigError(f"{at}.joint = {f.joint}: {at}.field = {f.field!r} has no joints "
                              "(joint applies to phi and v_phi; 0 otherwise)")
        if f.kind == "quantise" and f.step <= 0:
            raise ConfigError(f"{at}.step = {f.step!r}: allowed range is (0, inf) "
                              f"[{FIELD_UNITS[f.field]}]")
        if f.kind == "jitter":
            if f.robot != 0:
                raise ConfigError(f"{at}.robot = {f.robot}: a jitter delays the whole plant's "
                                  "command; allowed value is 0")
            if f.max_s >= dt:
                raise ConfigError(f"{at}.max_s = {f.max_s!r}: allowed range is [0, {dt:g}) "
                                  "(below simulation.dt)")
        if f.kind == "torque_limit" and f.limit_nm <= 0:
            raise ConfigError(f"{at}.limit_nm = {f.limit_nm!r}: allowed range is (0, inf) [N m]")
        if f.kind == "ground":
            _check_ground(f, at, robot_friction, coulomb)
        if f.kind == "push":
            if f.link > n_links:
                raise ConfigError(f"{at}.link = {f.link}: allowed range is [0, {n_links}] "
                                  "(1-based link, 0: the middle link)")
            force = f.force_x_n != 0 or f.force_y_n != 0
            if force and f.impulse:
                raise ConfigError(f"{at}.impulse_x_ns: give a force or an impulse, not both")
            if f.impulse and f.end_s != 0:
                raise ConfigError(f"{at}.end_s = {f.end_s!r}: an impulse acts over one control "
                                  "period from start_s; leave end_s at 0")
        if f.kind == "stop" and f.robot == 0:
            raise ConfigError(f"{at}.robot = 0: a stop names the robot that stops; allowed "
                              f"range is [1, {n_robots}]")


def _check_ground(f: FaultConfig, at: str, viscous: tuple[float, float],
                  coulomb: tuple[float, float]) -> None:
    if f.robot != 0:
        raise ConfigError(f"{at}.robot = {f.robot}: a ground patch is for every robot; allowed value is 0")
    if not f.x_max > f.x_min:
        raise ConfigError(f"{at}.x_max = {f.x_max!r}: must be greater than {at}.x_min = {f.x_min!r}")
    if not f.y_max > f.y_min:
        raise ConfigError(f"{at}.y_max = {f.y_max!r}: must be greater than {at}.y_min = {f.y_min!r}")
    if not (f.c_t or f.c_n or f.mu_t or f.mu_n):
        raise ConfigError(f"{at}.c_t: a ground patch sets c_t, c_n (viscous) or mu_t, mu_n "
                          "(Coulomb); all are 0")
    for (t_name, n_name), nominal in ((("c_t", "c_n"), viscous), (("mu_t", "mu_n"), coulomb)):
        t = getattr(f, t_name) or nominal[0]
        n = getattr(f, n_name) or nominal[1]
        if (getattr(f, t_name) or getattr(f, n_name)) and not n > t:
            raise ConfigError(f"{at}.{n_name} = {n!r} (0: nominal): must be greater than "
                              f"{at}.{t_name} = {t!r} on the patch")


def plant_friction(scenario, plant: str) -> str:
    """``"viscous"`` or ``"coulomb"``: the kind of ground ``plant`` runs ``scenario`` on."""
    return "viscous" if plant == "simplified" else scenario.mujoco.friction


def check_plant(scenario, plant: str) -> None:
    """ConfigError naming the fault and the plant when a fault of ``scenario`` has no meaning
    on ``plant`` (``"simplified"`` or ``"mujoco"``); checked before a run starts."""
    ground = plant_friction(scenario, plant)
    for i, f in enumerate(scenario.faults):
        if plant == "simplified" and f.kind in ("limp", "torque_limit"):
            raise ConfigError(f"{f.label(i)}: has no meaning on the simplified plant (the model "
                              "has no joint torques); run it on mujoco")
        if f.kind == "ground":
            keys = ("c_t", "c_n") if ground == "viscous" else ("mu_t", "mu_n")
            if not any(getattr(f, k) for k in keys):
                what = "the simplified plant" if plant == "simplified" else \
                    f"the mujoco plant with mujoco.friction = {ground!r}"
                raise ConfigError(f"{f.label(i)}: sets no {' or '.join(keys)}, so it has no "
                                  f"meaning on {what} ({ground} ground)")


def ground_patch(f: FaultConfig, scenario, plant: str) -> GroundPatch:
    """The :class:`GroundPatch` of ``ground`` fault ``f`` on ``plant`` (0 fields: nominal)."""
    if plant_friction(scenario, plant) == "viscous":
        friction = {"c_t": f.c_t or scenario.robot.c_t, "c_n": f.c_n or scenario.robot.c_n}
    else:
        friction = {"mu_t": f.mu_t or scenario.mujoco.mu_t, "mu_n": f.mu_n or scenario.mujoco.mu_n}
    return GroundPatch(f.x_min, f.x_max, f.y_min, f.y_max, friction)


def describe_faults(faults: tuple[FaultConfig, ...]) -> list[dict]:
    """The fault list as plain data (record meta, metrics.json): each entry's index and the
    fields of its kind."""
    return [{"index": i, **{k: getattr(f, k) for k in _COMMON + KIND_FIELDS[f.kind]}}
            for i, f in enumerate(faults)]
