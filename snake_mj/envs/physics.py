"""The dm_control ``Physics`` over a snake_mj plant, with the gait (10) as its actuator.

:class:`SnakePhysics` wraps either plant (:func:`snake_mj.plants.make_plant`) behind
:class:`dm_control.rl.control.Physics`. Its control is gait-level: per robot a joint offset
φ_o [m] and a gait frequency λ̇ [rad/s], the values to reach at the end of the control period;
over the period both ramp linearly from their current values (first-order hold: λ̈ and φ̇_o
held). Each period it evaluates the gait (10) at the current gait phase λ with the functions
:class:`OpenLoopGait` uses (:func:`~snake_mj.control.gait.gait_vectors_at`,
:func:`~snake_mj.control.gait.gait_reference_at`, here with that λ̈ and φ̇_o, in one compiled
call: :func:`~snake_mj.control.gait.gait_ramp_reference`), hands the plant
that :class:`JointCommand` (the plant evaluates the joint law (12) on it), then advances
λ by λ̇ dt + λ̈ dt²/2. One physics step is one control period ``scenario.simulation.dt``.

Why a ramp, not a held λ̇: holding λ̇ drops the λ̈ C term of φ̈_ref, the feedforward through
which the paper's speed law acts; the joints then follow through (13) alone (ω_n = √k_p) and
the paper's controller driven through held values oscillated within 1.5 s on both plants
(docs/architecture.md). The ramp gives it back exactly when the action is the
controller's own λ̇ at the period's end.

Joint-level control (:meth:`set_joint_control`, the tasks' ``action="joints"``): the action is
φ_ref per robot and joint reached at the end of the period, ramped linearly from the previous
action (at an episode start: the straight joints, 0): the command is φ_ref = previous action,
φ̇_ref = the finite difference (action - previous) / dt, φ̈_ref = φ⃛_ref = 0, the exact
reference of that ramp; λ stays 0 (no gait).

Resetting never rebuilds the plant: the MuJoCo scene is compiled once, and a reset is
``plant.reset()`` plus ``set_robot``/``sync`` on the same MjModel for a perturbed start, or
``plant.reset(initial)`` for a given full state (:meth:`reset_to`). Ground friction, link
masses and servo gains change on the same model too (:meth:`set_friction`,
:meth:`set_link_mass`, :meth:`set_servo_gains`); N, the friction kind and the actuation kind
are the scene's structure (a new env: ``load(..., scenario=...)`` compiles once).

Pixels: :meth:`render` like dm_control's ``Physics.render``, drawn by the video's renderer
(:mod:`snake_mj.envs.pixels`); :meth:`free` releases its OpenGL contexts.

Divergence: a :class:`~snake_mj.plants.base.PlantDiverged` in a step is kept in
:attr:`diverged` (the plant's state stays at the last valid period), further steps do nothing,
and :meth:`check_divergence` raises it as a :class:`dm_control.rl.control.PhysicsError`. The
tasks end the episode there (discount 0), as ``control.Environment`` itself catches nothing.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from dm_control.rl import control

from snake_mj.control.gait import gait_ramp_reference, scenario_phases
from snake_mj.core.config import ConfigError, Scenario
from snake_mj.core.interface import InitialState, JointCommand, ReducedState
from snake_mj.plants import make_plant
from snake_mj.plants.base import PlantDiverged
from snake_mj.presentation.video.gl import select_gl_backend


def exact_shape(what: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape``; ConfigError naming the expected
    shape otherwise. Nothing is reshaped: a flat array of the right size is refused too (its
    order, robot-major or not, would be a guess). The one check of an action's shape: the
    tasks' ``before_step`` (so the Gymnasium adapter's ``step`` too) and
    :meth:`SnakePhysics.set_control`, :meth:`SnakePhysics.set_joint_control`."""
    shape = tuple(shape)
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} = {value!r}: expected a numeric array of shape "
                          f"{shape}") from None
    if a.shape != shape:
        raise ConfigError(f"{what} has shape {a.shape}: expected shape {shape}")
    return a


class SnakePhysics(control.Physics):
    """``R`` snakes of ``scenario`` on the plant ``plant`` ("simplified" or "mujoco").

    Attributes:
      plant: the snake_mj plant (built once).
      lam: (R,) gait phase λ [rad]; phi_o: (R,) joint offset [m]; lam_dot: (R,) gait
      frequency [rad/s], at the start of the period; phi_o_end, lam_dot_end: the action.
      diverged: the PlantDiverged of this episode, or None.
      episode: counts the resets.
    """

    def __init__(self, scenario: Scenario, plant: str = "simplified"):
        if "mujoco" not in sys.modules:   # MUJOCO_GL is read once, at mujoco's import
            select_gl_backend()
        self.scenario = scenario
        self.plant = make_plant(scenario, plant)
        self.dt = float(scenario.simulation.dt)
        n = scenario.n_robots
        self._phases = scenario_phases(scenario)
        self._alpha = np.full(n, float(scenario.gait.amplitude))   # (R,): no copy per period
        self._k_p, self._k_d = float(scenario.gains.k_p), float(scenario.gains.k_d)
        self._zero = np.zeros(n)
        self.lam, self.phi_o, self.lam_dot = np.zeros(n), np.zeros(n), np.zeros(n)
        self.phi_o_end, self.lam_dot_end = np.zeros(n), np.zeros(n)
        self.diverged: PlantDiverged | None = None
        self._perturbed = False
        self.joint_level = False
        self.generation = 0
        """Counts the changes of the plant's state (steps, resets): what the tasks' per-step
        values (errors) are cached on."""
        self.episode = 0
        self._views: dict = {}
        """:class:`~snake_mj.envs.pixels.LiveView` per (height, width, camera, caption)."""
        k = scenario.robot.n_links - 1
        self.phi_ref, self.phi_ref_end = np.zeros((n, k)), np.zeros((n, k))

    @property
    def n_robots(self) -> int:
        return self.scenario.n_robots

    # -- dm_control's Physics interface ------------------------------------------------------

    def reset(self) -> None:
        self._reset(None)

    def reset_to(self, initial: InitialState) -> None:
        """Start the episode from ``initial`` (every robot's heading, CM position and
        velocity, heading rate, joints and joint rates; p_t = 0) on the same plant: call inside
        ``reset_context`` (the tasks' ``initial`` does). The gait phase λ starts at 0; the
        joint-level ramp starts from the initial joints."""
        self._reset(initial)
        self.phi_ref[:] = self.plant.state().phi
        self.phi_ref_end[:] = self.phi_ref

    def _reset(self, initial: InitialState | None) -> None:
        self.plant.reset(initial)
        self.generation += 1
        self.episode += 1
        n = self.n_robots
        self.lam, self.phi_o, self.lam_dot = np.zeros(n), np.zeros(n), np.zeros(n)
        self.phi_o_end, self.lam_dot_end = np.zeros(n), np.zeros(n)
        self.diverged = None
        self._perturbed = False
        self.phi_ref, self.phi_ref_end = np.zeros_like(self.phi_ref), np.zeros_like(self.phi_ref)

    def after_reset(self) -> None:
        if self._perturbed and self.plant.name == "mujoco":
            self.plant.sync()
        self._perturbed = False
        self.generation += 1

    def set_control(self, control_: np.ndarray) -> None:
        """``control_`` (R, 2): per robot (φ_o [m], λ̇ [rad/s]) to reach at the end of the
        next period (and held after it, for further sub-steps)."""
        c = exact_shape("set_control: control", control_, (self.n_robots, 2))
        self.phi_o_end, self.lam_dot_end = c[:, 0].copy(), c[:, 1].copy()
        self.joint_level = False

    def set_joint_control(self, phi_ref: np.ndarray) -> None:
        """``phi_ref`` (R, N-1) [m]: the joint references to reach at the end of the next
        period along a ramp from the previous ones (module docstring); no gait below."""
        self.phi_ref_end = exact_shape("set_joint_control: phi_ref", phi_ref,
                                       self.phi_ref.shape).copy()
        self.joint_level = True

    def command(self) -> tuple[JointCommand, np.ndarray]:
        """(the gait (10) at the current λ ramping φ_o, λ̇ to the action over the period, λ̈);
        joint-level: (the ramp of φ_ref to the action, λ̈ = 0)."""
        if self.joint_level:
            z = np.zeros_like(self.phi_ref)
            ramp = (self.phi_ref_end - self.phi_ref) / self.dt
            return JointCommand(self.phi_ref, ramp, z, z, self._k_p, self._k_d), self._zero
        refs, lam_ddot = gait_ramp_reference(self.lam, self._alpha, self._phases, self.lam_dot,
                                             self.lam_dot_end, self.phi_o, self.phi_o_end,
                                             self.dt)
        return JointCommand(refs[0], refs[1], refs[2], refs[3], self._k_p, self._k_d), lam_ddot

    def step(self, n_sub_steps: int = 1) -> None:
        for _ in range(n_sub_steps):
            if self.diverged is not None:
                return
            command, lam_ddot = self.command()
            self.generation += 1
            try:
                self.plant.step(command, self.dt)
            except PlantDiverged as exc:
                self.diverged = exc
                return
            if self.joint_level:
                self.phi_ref = self.phi_ref_end.copy()
                continue
            self.lam = self.lam + self.lam_dot * self.dt + 0.5 * lam_ddot * self.dt ** 2
            self.lam_dot, self.phi_o = self.lam_dot_end.copy(), self.phi_o_end.copy()

    def time(self) -> float:
        return float(self.plant.time)

    def timestep(self) -> float:
        return self.dt

    def check_divergence(self) -> None:
        if self.diverged is not None:
            raise control.PhysicsError(str(self.diverged)) from self.diverged

    def render(self, height: int = 240, width: int = 320, camera_id: int | str = 0, *,
               caption: bool = False) -> np.ndarray:
        """The current state drawn offscreen: (height, width, 3) uint8 RGB, top row first, a
        new array, as dm_control's ``Physics.render`` returns (so
        ``dm_control.suite.wrappers.pixels.Wrapper`` works). ``camera_id``: 0 or ``"track"``
        (the video's tracking camera, -70 deg; -1, dm_control's default, is 0), 1 or ``"top"``
        (straight down); both follow the formation (:mod:`snake_mj.envs.pixels`).
        ``caption``: the video's captions. The first call for a size and camera builds its
        scene and OpenGL context (kept until :meth:`free`). Headless: the physics chose
        ``MUJOCO_GL`` as the videos do (EGL, else OSMesa) if it was built before anything
        imported mujoco; otherwise set ``MUJOCO_GL=egl`` (or osmesa) yourself first.

        Raises:
          ConfigError: a size outside [16, 8192] px or an unknown camera.
          RuntimeError: no offscreen OpenGL context (the message says what headless
            rendering needs).
        """
        from snake_mj.envs.pixels import LiveView, check_render_args

        key = (*check_render_args(height, width, camera_id), bool(caption))
        view = self._views.get(key)
        if view is None:
            view = self._views[key] = LiveView(self, *key[:3], caption=key[3])
        return view.draw(self)

    def free(self) -> None:
        """Release the OpenGL contexts of :meth:`render` (harmless when there are none; a
        later render makes them again)."""
        views, self._views = self._views, {}
        for view in views.values():
            view.close()

    # -- snake_mj ----------------------------------------------------------------------------

    def state(self) -> ReducedState:
        return self.plant.state()

    def nominal_friction(self) -> dict[str, float]:
        """The scenario's ground friction in the plant's kind: {"c_t", "c_n"} [kg/s] (viscous:
        the simplified plant, MuJoCo ``"viscous"``) or {"mu_t", "mu_n"} [-] (MuJoCo
        ``"coulomb"``)."""
        sc = self.scenario
        if self.plant.name == "mujoco" and sc.mujoco.friction == "coulomb":
            return {"mu_t": float(sc.mujoco.mu_t), "mu_n": float(sc.mujoco.mu_n)}
        return {"c_t": float(sc.robot.c_t), "c_n": float(sc.robot.c_n)}

    def set_friction(self, **coefficients: float) -> None:
        """The plant's ``set_friction`` (same model, nothing recompiled); it stays over resets."""
        self.plant.set_friction(**coefficients)

    def nominal_link_mass(self) -> float:
        """The scenario's link mass [kg] (``robot.link_mass``)."""
        return float(self.scenario.robot.link_mass)

    def set_link_mass(self, mass) -> None:
        """The plant's ``set_link_mass`` [kg] (a number or (R,); MuJoCo also (R, N)): same
        model, nothing recompiled; it stays over resets. The controller's model keeps m."""
        self.plant.set_link_mass(mass)

    def nominal_servo_gains(self) -> dict[str, float]:
        """The scenario's servo gains {"kp" [N m/rad], "kd" [N m s/rad]}."""
        mj = self.scenario.mujoco
        return {"kp": float(mj.servo_kp), "kd": float(mj.servo_kd)}

    def set_servo_gains(self, **gains) -> None:
        """The MuJoCo plant's ``set_servo_gains(kp=, kd=)`` (``mujoco.actuation = "servo"``)."""
        if self.plant.name != "mujoco":
            raise ConfigError("set_servo_gains: needs plant = 'mujoco' with mujoco.actuation = "
                              "'servo' (the simplified plant has no servos)")
        self.plant.set_servo_gains(**gains)

    def perturb_start(self, *, heading: np.ndarray, lateral: np.ndarray) -> None:
        """Start every robot rotated by ``heading`` [rad] and moved by ``lateral`` [m] in y
        from its scenario pose (R,), joints straight, v_t0 along the new heading. Call inside
        ``reset_context`` (after :meth:`reset`); the MuJoCo scene is not rebuilt."""
        robots = self.scenario.formation.robots
        plant = self.plant
        if plant.name == "simplified":
            k = self.scenario.robot.n_links - 1
            x = plant.x.copy()
            x[:, 2 * k] += heading           # θ
            x[:, 2 * k + 3] += lateral       # p_y
            plant.x = x
        else:
            from snake_mj.plants.mujoco.mjcf import tail_pose
            q = np.zeros(plant.layout.n_joints)
            for r, rb in enumerate(robots):
                th = math.radians(rb.theta0_deg) + float(heading[r])
                plant.set_robot(r, tail_xy=tail_pose(plant.geometry, rb.x0,
                                                     rb.y0 + float(lateral[r]), th),
                                yaw=th, q=q, v_tail=(rb.vt0 * math.cos(th), rb.vt0 * math.sin(th)))
        self._perturbed = True
