"""The tasks: path following for one snake (``Track``) and the paper's triangle (``Formation``).

Both are :class:`dm_control.rl.control.Task` subclasses over :class:`SnakePhysics`; they share
the action spec, the observations and the reward of :class:`PathTask` and differ in the
scenario and in the synchronisation terms :class:`Formation` adds.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from dm_control.rl import control
from dm_env import specs

from snake_mj.control.formation import FormationLaw
from snake_mj.core.config import ConfigError
from snake_mj.core.interface import InitialState
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.envs.physics import SnakePhysics, exact_shape

PHI_O_MAX = 0.05
"""Bound of the joint offset action |φ_o| [m]: about the gait amplitude α = 0.045 m, so
|φ_ref| = |α sin(.) + φ_o| stays below 0.1 m (0.7 of a 0.14 m link). Through this env the
paper's controller (:class:`~snake_mj.envs.policy.PaperPolicy`) asks for |φ_o| <= 0.028 m
in the first 10 s (either task, either plant)."""
LAMBDA_DOT_MAX = 40.0
"""Upper bound of the gait frequency action λ̇ [rad/s] (lower bound 0: a forward gait only).
The paper's controller asks for λ̇ up to 18-20 rad/s (track) and 22-27 rad/s (formation) in
the first 10 s (simplified-MuJoCo); 40 rad/s leaves room for faster gaits, and uniformly
random actions in these bounds run 20 s on MuJoCo without tripping mujoco.max_torque
(tests/test_envs.py)."""


ACTIONS = ("gait", "joints")
"""The action specs: gait-level (φ_o, λ̇ per robot) or joint-level (φ_ref per joint)."""
PHI_REF_MARGIN = 0.05
"""Bound of the joint-level action |φ_ref| [m] beyond the gait amplitude: |φ_ref| <= α +
PHI_REF_MARGIN (0.095 m for α = 0.045 m, 0.7 of a 0.14 m link), the largest |α sin(.) +
φ_o| the gait-level spec allows, so both specs reach the same joint range."""


REWARD_TERMS = (("cross_track", 0.05, 1.0), ("speed_error", 0.02, 0.2), ("sync_error", 0.05, 1.0))
"""(error, half-width b of the bounds (-b, b), margin) of each reward factor (the last for
``formation`` only): :class:`PathTask`'s reward table."""
REWARD_RANGE = (0.0, 1.0)
"""Bounds of the reward (a mean of products of tolerances): the environment's
``reward_spec()``."""
OBSERVATION_BOUNDS = {"gait_phase": (-1.0, 1.0)}
"""The observations bounded by construction, (min, max): a ``BoundedArray`` in the
observation spec; every other key is an unbounded ``Array`` (the state and the errors have no
physical bound: positions grow along the path, θ is continuous, speeds and joint rates are
whatever the plant does)."""
_HALF_WIDTH = np.array([[b] for _, b, _ in REWARD_TERMS])
_MARGIN = np.array([[m] for _, _, m in REWARD_TERMS])
_GAUSSIAN_SCALE = math.sqrt(-2.0 * math.log(0.1))
"""dm_control's gaussian sigmoid scale for value 0.1 at the margin."""


def tolerance(x: np.ndarray, half_width, margin) -> np.ndarray:
    """dm_control's ``rewards.tolerance(x, bounds=(-b, b), margin, sigmoid="gaussian",
    value_at_margin=0.1)`` on arrays, bit for bit (``b``, ``margin`` broadcast against ``x``):
    1 inside the bounds, exp(-(d s)²/2) at the distance d / margin beyond them, s² = -2 ln 0.1.
    One vectorised call for all factors: dm_control's three calls were most of a step's
    reward cost (experiments/bench_env_step.py)."""
    d = np.maximum(np.abs(x) - half_width, 0.0) / margin     # 0 inside: exp(-0) = 1 exactly
    return np.exp(-0.5 * (d * _GAUSSIAN_SCALE) ** 2)


class PathTask(control.Task):
    """Follow the straight paths y = y_path at the speed v_d, gait-level actions.

    Action (R, 2), :class:`dm_env.specs.BoundedArray`, per robot:

    ====  =========  ======================  =========================================
    col   name       range                   meaning
    ====  =========  ======================  =========================================
    0     φ_o [m]    [-PHI_O_MAX, PHI_O_MAX]  joint offset of the gait (10) (turns)
    1     λ̇ [rad/s]  [0, LAMBDA_DOT_MAX]      gait frequency; the env integrates λ
    ====  =========  ======================  =========================================

    Both are the values reached at the end of the step: the env ramps to them linearly
    (:class:`~snake_mj.envs.physics.SnakePhysics` says why). Actions are clipped to these
    bounds; the joint law (12) runs below them. An action of another shape (a flat one of
    the right size included) is a ConfigError naming the expected shape.

    With ``action="joints"`` the action is instead φ_ref (R, N-1) [m] in ±(α +
    :data:`PHI_REF_MARGIN`), α = ``gait.amplitude``: the joint references reached at the end of
    the step along a linear ramp (φ̇_ref the finite difference of successive actions, φ̈_ref
    = 0; :class:`~snake_mj.envs.physics.SnakePhysics`), clipped, the joint law (12) below.

    Observation (OrderedDict of float64 arrays, R robots, N-1 joints):

    ================  ========  ========  ==================================================
    key               shape     unit      meaning
    ================  ========  ========  ==================================================
    phi, v_phi        (R, N-1)  m, m/s    joint coordinates and rates (ReducedState)
    theta, v_theta    (R,)      rad, 1/s  heading (continuous) and its rate
    px, py            (R,)      m         centre-of-mass position
    vt, vn            (R,)      m/s       velocity along / across the heading
    pt                (R,)      m         tangential position, the integral of v_t
    gait_phase        (R, 2)    -         (cos λ, sin λ) of the env's gait phase
    cross_track       (R,)      m         p̄_y - y_path (p̄_y = p_y + ε sin θ)
    heading_error     (R,)      rad       θ - θ_los, θ_los = -atan(cross_track / Δ) (14)
    speed_error       (R,)      m/s       v_t - v_d
    sync_error        (R,)      m         (Γ(p_x - D_x))_j of (51) (``formation`` only)
    ================  ========  ========  ==================================================

    Only ``gait_phase`` is bounded (:data:`OBSERVATION_BOUNDS`: a ``BoundedArray`` in
    [-1, 1] in the observation spec); the others are unbounded ``Array`` specs.

    Reward in [0, 1] (``reward_spec()``: a bounded scalar), the mean over robots of the product of
    ``tolerance(cross_track, bounds=(-0.05, 0.05), margin=1.0)`` (within 5 cm: 1; 1 m off
    beyond that: 0.1) and ``tolerance(speed_error, bounds=(-0.02, 0.02), margin=0.2)``
    (gaussian sigmoids, value 0.1 at the margin), and for ``formation`` of
    ``tolerance(sync_error, bounds=(-0.05, 0.05), margin=1.0)``. 0 in a diverged step.

    Episode start (from ``random``, drawn in this order): every robot's heading turned by
    U(±heading_range) [rad] (default 10°) and its y moved by U(±lateral_range) [m] (default
    0.1 m) from the scenario's pose; with ``friction_range`` = r > 0 (default 0: off) the
    ground's tangential and normal friction coefficients each scaled by an independent
    U(1 - r, 1 + r) from the scenario's (c_t, c_n on the simplified plant and MuJoCo viscous,
    μ_t, μ_n on MuJoCo Coulomb; the same ground for every robot), set through the plant's
    ``set_friction`` without recompiling; r must keep normal > tangential in every draw. The
    drawn values are in :attr:`friction`. With ``mass_range`` = r > 0 (default 0: off) each
    robot's link mass is the scenario's ``robot.link_mass`` times an independent U(1 - r, 1 + r)
    (drawn next, R values; in :attr:`link_mass` [kg]); with ``servo_gain_range`` = r > 0
    (default 0: off; MuJoCo with ``mujoco.actuation = "servo"`` only) each robot's servo k_p
    and k_d are the scenario's ``servo_kp``, ``servo_kd`` times independent U(1 - r, 1 + r)
    (drawn last, R k_p factors then R k_d factors; in :attr:`servo_gains`). Both through the
    plant's setters, on the same model. The controller's model, and the observed cross-track
    error, keep the scenario's values (ε).

    ``initial`` (an :class:`~snake_mj.core.interface.InitialState`, also settable as the
    attribute before a reset) replaces the scenario's start: every robot at that heading, CM
    position and velocity, heading rate, joints and joint rates (p_t = 0), the heading and
    lateral draws applied on top (θ + Δθ with (v_t, v_n) kept in the heading frame, p_y + Δy;
    ``heading_range=0, lateral_range=0`` to start exactly there).
    Termination: a diverged plant (discount 0); otherwise the time limit.
    """

    sync = False

    def __init__(self, *, random=None, heading_range: float = np.radians(10.0),
                 lateral_range: float = 0.1, friction_range: float = 0.0,
                 mass_range: float = 0.0, servo_gain_range: float = 0.0,
                 initial: InitialState | None = None, action: str = "gait"):
        super().__init__()
        if action not in ACTIONS:
            raise ConfigError(f"action = {action!r}: allowed values are "
                              f"{', '.join(map(repr, ACTIONS))}")
        self.action = action
        if not 0.0 <= friction_range < 1.0:
            raise ConfigError(f"friction_range = {friction_range!r}: must be in [0, 1) "
                              "(a relative range, 0.2: ±20 %)")
        self.friction_range = float(friction_range)
        self.friction: dict[str, float] | None = None
        for name, r in (("mass_range", mass_range), ("servo_gain_range", servo_gain_range)):
            if not 0.0 <= r < 1.0:
                raise ConfigError(f"{name} = {r!r}: must be in [0, 1) (a relative range, 0.2: ±20 %)")
        self.mass_range, self.servo_gain_range = float(mass_range), float(servo_gain_range)
        self.link_mass: np.ndarray | None = None
        self.servo_gains: dict[str, np.ndarray] | None = None
        if initial is not None and not isinstance(initial, InitialState):
            raise ConfigError(f"initial = {initial!r}: must be an InitialState or None")
        self.initial = initial
        if not isinstance(random, np.random.RandomState):
            random = np.random.RandomState(random)
        self.random = random
        self.heading_range, self.lateral_range = float(heading_range), float(lateral_range)

    def _setup(self, physics: SnakePhysics):
        """Constants of the scenario, cached on first use."""
        sc = physics.scenario
        if getattr(self, "_scenario", None) is not sc:
            robots = sc.formation.robots
            self._scenario = sc
            self._eps = SimplifiedModel.from_config(sc.robot).eps
            self._y_path = np.array([rb.y_path for rb in robots])
            self._look_ahead = float(sc.guidance.look_ahead)
            self._v_d = float(sc.formation.v_d)
            self._law = FormationLaw.from_scenario(sc)
            self._friction0 = physics.nominal_friction()
            (t, n), r = self._friction0.values(), self.friction_range
            if not n * (1 - r) > t * (1 + r):
                raise ConfigError(
                    f"friction_range = {r!r}: the normal friction {n:g} x (1 - r) must exceed "
                    f"the tangential {t:g} x (1 + r) (r < {(n - t) / (n + t):.3g} here)")
            if self.servo_gain_range > 0 and (physics.plant.name != "mujoco"
                                              or sc.mujoco.actuation != "servo"):
                raise ConfigError(f"servo_gain_range = {self.servo_gain_range!r}: needs plant = "
                                  "'mujoco' with mujoco.actuation = 'servo'")

    def initialize_episode(self, physics: SnakePhysics) -> None:
        self._setup(physics)
        n, rand = physics.n_robots, self.random
        heading = rand.uniform(-1, 1, n) * self.heading_range
        lateral = rand.uniform(-1, 1, n) * self.lateral_range
        if self.friction_range > 0:
            r = self.friction_range
            scale = rand.uniform(1 - r, 1 + r, 2)
            self.friction = {k: float(v * f) for (k, v), f in zip(self._friction0.items(), scale)}
            physics.set_friction(**self.friction)
        if self.mass_range > 0:
            r = self.mass_range
            self.link_mass = physics.nominal_link_mass() * rand.uniform(1 - r, 1 + r, n)
            physics.set_link_mass(self.link_mass)
        if self.servo_gain_range > 0:
            r, g = self.servo_gain_range, physics.nominal_servo_gains()
            scale = rand.uniform(1 - r, 1 + r, (2, n))
            self.servo_gains = {"kp": g["kp"] * scale[0], "kd": g["kd"] * scale[1]}
            physics.set_servo_gains(**self.servo_gains)
        if self.initial is None:
            physics.perturb_start(heading=heading, lateral=lateral)
        else:
            s = self.initial.resolved(n, physics.scenario.robot.n_links - 1)
            physics.reset_to(dataclasses.replace(s, theta=s.theta + heading, py=s.py + lateral))

    def action_spec(self, physics: SnakePhysics) -> specs.BoundedArray:
        """A new spec (its bound arrays are the caller's; ``before_step`` keeps its own)."""
        n = physics.n_robots
        if self.action == "joints":
            k = physics.scenario.robot.n_links - 1
            b = np.full((n, k), physics.scenario.gait.amplitude + PHI_REF_MARGIN)
            return specs.BoundedArray((n, k), np.float64, -b, b, name="phi_ref")
        lo = np.tile([-PHI_O_MAX, 0.0], (n, 1))
        hi = np.tile([PHI_O_MAX, LAMBDA_DOT_MAX], (n, 1))
        return specs.BoundedArray((n, 2), np.float64, lo, hi, name="phi_o, lambda_dot")

    def observation_spec(self, physics: SnakePhysics) -> collections.OrderedDict:
        """The spec of :meth:`get_observation`: float64 arrays of its shapes, bounded where
        :data:`OBSERVATION_BOUNDS` says."""
        out = collections.OrderedDict()
        for key, value in self.get_observation(physics).items():
            if key in OBSERVATION_BOUNDS:
                lo, hi = OBSERVATION_BOUNDS[key]
                out[key] = specs.BoundedArray(value.shape, np.float64, lo, hi, name=key)
            else:
                out[key] = specs.Array(value.shape, np.float64, name=key)
        return out

    def before_step(self, action, physics: SnakePhysics) -> None:
        if getattr(self, "_spec_of", None) is not physics or self._spec_action != self.action:
            self._spec, self._spec_of, self._spec_action = self.action_spec(physics), physics, self.action
        spec = self._spec
        a = exact_shape(f"action ({spec.name})", action, spec.shape)
        a = np.minimum(np.maximum(a, spec.minimum), spec.maximum)   # out of bounds is clipped
        if self.action == "joints":
            physics.set_joint_control(a)
        else:
            physics.set_control(a)

    def errors(self, physics: SnakePhysics) -> dict[str, np.ndarray]:
        """cross_track, heading_error, speed_error (and sync_error) of the current state
        (computed once per state of a :class:`SnakePhysics`: the reward and the observation of
        a step share them; read-only)."""
        key = (physics, getattr(physics, "generation", None))
        if key[1] is not None and getattr(self, "_errors_key", None) == key:
            return self._errors
        out = self._errors_of(physics)
        self._errors_key, self._errors = key, out
        return out

    def _errors_of(self, physics: SnakePhysics) -> dict[str, np.ndarray]:
        self._setup(physics)
        s = physics.state()
        ct = s.py + self._eps * np.sin(s.theta) - self._y_path
        out = {"cross_track": ct,
               "heading_error": s.theta + np.arctan(ct / self._look_ahead),
               "speed_error": s.vt - self._v_d}
        if self.sync:
            out["sync_error"] = self._law.sync_error(s.px)
        return out

    def get_observation(self, physics: SnakePhysics) -> collections.OrderedDict:
        s = physics.state()
        obs = collections.OrderedDict(
            (name, np.array(getattr(s, name), dtype=np.float64))
            for name in ("phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt"))
        phase = obs["gait_phase"] = np.empty((physics.n_robots, 2))
        np.cos(physics.lam, out=phase[:, 0])
        np.sin(physics.lam, out=phase[:, 1])
        obs.update((k, np.array(v, dtype=np.float64)) for k, v in self.errors(physics).items())
        return obs

    def get_reward(self, physics: SnakePhysics) -> float:
        if physics.diverged is not None:
            return 0.0
        e = self.errors(physics)
        terms = REWARD_TERMS if self.sync else REWARD_TERMS[:2]
        x = np.empty((len(terms), physics.n_robots))
        for i, (name, _, _) in enumerate(terms):
            x[i] = e[name]
        f = tolerance(x, _HALF_WIDTH[:len(terms)], _MARGIN[:len(terms)])
        r = f[0] * f[1]
        if self.sync:
            r = r * f[2]
        return float(r.sum() / r.size)   # the mean over robots

    def get_termination(self, physics: SnakePhysics):
        return 0.0 if physics.diverged is not None else None


class Track(PathTask):
    """One snake on the path y = 1 (experiments/paper_single.toml); see :class:`PathTask`."""


class Formation(PathTask):
    """The paper's triangle (experiments/paper_formation.toml) with the synchronisation error
    of (51) observed and rewarded; see :class:`PathTask`."""

    sync = True
