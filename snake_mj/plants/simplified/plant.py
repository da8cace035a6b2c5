"""The simplified plant: the paper's model (1)-(9) advanced over each control period.

Within a period the joints obey (6) under the joint law (12), evaluated on the command's
reference φ_ref(τ) (see :class:`~snake_mj.core.interface.JointCommand`; the one definition of
(12) is :func:`snake_mj.core.interface.joint_control`). For a plain JointCommand the joint
error φ̃ = φ - φ_ref(τ) then satisfies the linear equation (13) exactly, so the joint states
are advanced in closed form (the 2x2 matrix exponential of (13): a specialised form of (12),
tested against ``joint_control`` in tests/test_joint_law.py). The remaining states
(θ, v_θ, p_x, p_y, v_t, v_n, p_t), which see the joints only through ēᵀφ and φᵀA D̄ v_φ, are
integrated with RK4 (or Euler) using the joint states at the stage times, in
``simulation.substeps`` RK4 steps per control period (1 by default).

A command of any other type (a JointCommand subclass with its own law:
:func:`snake_mj.core.interface.evaluated_literally`) is evaluated literally, as on the MuJoCo
plant: under rk4 the whole packed state takes ``simulation.substeps`` classical RK4 steps of
:func:`snake_mj.core.simplified_model.derivatives` with ū = ``command.accel(τ, φ, v_φ)`` at
each stage time τ (:meth:`SimplifiedPlant._literal_rk4`), so the plant runs the law the
runner records.

One control period is one call of the compiled kernel :func:`advance`
(:mod:`snake_mj.core.compiled`); the body rates in it are the model's own kernels
(:func:`snake_mj.core.simplified_model.body_rates`, :func:`~snake_mj.core.simplified_model.coupling_row`),
the code that tests/test_model.py checks against the paper's equations.

``simulation.integrator = "euler"`` integrates the whole packed state of
:func:`snake_mj.core.simplified_model.pack` with one explicit Euler step of :meth:`SimplifiedModel.derivatives`
on ``command.accel(0, φ, v_φ)`` (for comparison; it is first-order accurate).

Beyond the paper, ``robot.sway_sin`` / ``robot.sway_cos`` (0 by default: the paper's model, and
the plant's output bit for bit) make :meth:`SimplifiedPlant.state` report the heading with the
gait-locked sway k·φ the rigid snake's mean link angle shows (docs/calibration.md): θ + k·φ
and v_θ + k·v_φ (v_t, v_n stay along the model's heading: the frame's effect on them is of
second order in k·φ); the model's own state is unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from snake_mj.core.compiled import njit, warm
from snake_mj.core.config import ConfigError, Scenario
from snake_mj.core.ground import patch_index
from snake_mj.core.simplified_model import (SimplifiedModel, body_rates, coupling_row,
                                             derivatives, gait_phases, pack, sway_weights)
from snake_mj.core.interface import InitialState, JointCommand, ReducedState, evaluated_literally
from snake_mj.plants import fault_checks as checks
from snake_mj.plants.base import PlantDiverged, merged_friction, per_robot
from snake_mj.plants.simplified.fault_state import COAST, GAIN, NOMINAL, SimplifiedFaults


OK, DOMAIN, NON_FINITE, SHAPE = 0, 1, 2, 3
"""Status codes of :func:`advance`: stepped; a stage heading was ±inf (its cos/sin are
undefined: "math domain error"); a value of the new state is not finite; a command array is
not (R, N-1)."""


@lru_cache(maxsize=64)
def _period_table(k_p: float, k_d: float, dt: float, substeps: int = 1) -> np.ndarray:
    """(2 substeps, 7): per RK4 stage time τ = h/2, h, 3h/2, ..., dt (h = dt / substeps) the
    row τ, τ²/2, τ³/6, and the entries e00, e01, e10, e11 of exp(A τ) for (13) written as
    d/dt (φ̃, φ̃̇) = A (φ̃, φ̃̇), A = [[0, 1], [-k_p, -k_d]]."""
    taus = np.arange(1, 2 * substeps + 1) * (0.5 * dt / substeps)
    props = np.stack([expm(np.array([[0.0, 1.0], [-k_p, -k_d]]) * tau) for tau in taus])
    return np.ascontiguousarray(np.stack(
        [taus, taus**2 / 2, taus**3 / 6, props[:, 0, 0], props[:, 0, 1], props[:, 1, 0],
         props[:, 1, 1]], axis=1), dtype=float)


@njit
def _rk4_body(y, s0, sh, s1, c0, ch, c1, dt, coef, fx, fy, inm):
    """One RK4 step of y = (θ, v_θ, p_x, p_y, v_t, v_n, p_t) (a 7-tuple) under
    :func:`body_rates`, given ēᵀφ (s0, sh, s1) and φᵀ A D̄ v_φ (c0, ch, c1) at 0, dt/2, dt,
    with the force (fx, fy) [N] (world x-y) on the centre of mass (``inm`` = 1/(N m) [1/kg]):
    F·(cos θ, sin θ) / (N m) added to v̇_t and F·(-sin θ, cos θ) / (N m) to v̇_n.
    Returns (ok, y): ok is False when a stage heading is ±inf."""
    th, vth, px, py, vt, vn, pt = y
    h = 0.5 * dt
    if math.isinf(th):
        return False, y
    a = _pushed_rates(th, vth, vt, vn, s0, c0, coef, fx, fy, inm)
    tb = th + h * a[0]
    if math.isinf(tb):
        return False, y
    b = _pushed_rates(tb, vth + h * a[1], vt + h * a[4], vn + h * a[5], sh, ch, coef, fx, fy, inm)
    tc = th + h * b[0]
    if math.isinf(tc):
        return False, y
    c = _pushed_rates(tc, vth + h * b[1], vt + h * b[4], vn + h * b[5], sh, ch, coef, fx, fy, inm)
    td = th + dt * c[0]
    if math.isinf(td):
        return False, y
    d = _pushed_rates(td, vth + dt * c[1], vt + dt * c[4], vn + dt * c[5], s1, c1, coef, fx, fy, inm)
    w = dt / 6.0
    return True, (th + w * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
                  vth + w * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
                  px + w * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
                  py + w * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
                  vt + w * (a[4] + 2.0 * (b[4] + c[4]) + d[4]),
                  vn + w * (a[5] + 2.0 * (b[5] + c[5]) + d[5]),
                  pt + w * (a[6] + 2.0 * (b[6] + c[6]) + d[6]))


@njit
def _pushed_rates(th, vth, vt, vn, sg, coupling, coef, fx, fy, inm):
    """:func:`body_rates` (given ēᵀφ ``sg`` and φᵀ A D̄ v_φ ``coupling``) with the force
    (fx, fy) [N] on the centre of mass (``inm`` = 1/(N m))."""
    r = body_rates(th, vth, vt, vn, sg, coupling, coef)
    if fx == 0.0 and fy == 0.0:
        return r
    c, s = math.cos(th), math.sin(th)
    return (r[0], r[1], r[2], r[3], r[4] + inm * (fx * c + fy * s),
            r[5] + inm * (fy * c - fx * s), r[6])


@njit
def advance(x, phi_ref, phi_dot_ref, phi_ddot_ref, phi_dddot_ref, table, k_p, k_d,
            mode, gain, gtab, lock_phi, coef, a_dbar, push, inm, dt):
    """One control period of the packed state x (R, 2(N-1) + 7): (status, new x).

    Per robot: the joint states at the stage times of ``table`` (:func:`_period_table`, 2
    substeps rows) from the command's reference φ_ref(τ) plus the error of (13) from x (the
    closed form of (6) under the joint law (12) of a plain JointCommand,
    :func:`snake_mj.core.interface.joint_control`); ēᵀφ and φᵀ A D̄ v_φ there; then
    ``substeps`` RK4 steps of the body states (:func:`_rk4_body`).
    ``status`` is one of :data:`OK`, :data:`DOMAIN`, :data:`NON_FINITE`, :data:`SHAPE`.

    Per joint, ``mode`` (R, N-1) (:mod:`snake_mj.plants.simplified.fault_state`): NOMINAL, the
    closed form of (13); GAIN, φ̈ = g ū with g = ``gain`` (exp(A_g τ) entries in ``gtab``
    (R, N-1, 2 substeps, 4); the particular solution of the ramped φ̈_ref in closed form);
    COAST, g = 0 (φ̈ = 0); LOCKED, φ = ``lock_phi``, φ̇ = 0. Per robot: ``coef`` (R, 6) its
    rate coefficients (SimplifiedModel.coefficients: its link mass, the ground under it),
    ``push`` (R, 2) a force [N] on its centre of mass, ``inm`` (R,) 1/(N m) [1/kg]. A healthy
    plant passes NOMINAL everywhere and no push: the terms vanish exactly.
    """
    n_r, w = x.shape
    k = (w - 7) // 2
    out = np.empty((n_r, w))
    if not (phi_ref.shape == phi_dot_ref.shape == phi_ddot_ref.shape == phi_dddot_ref.shape
            == (n_r, k)):
        return SHAPE, out
    n_stage = table.shape[0]
    sg = np.empty(n_stage + 1)
    coupling = np.empty(n_stage + 1)          # φᵀ A D̄ v_φ at the stage times
    phi = np.empty(k)
    v_phi = np.empty(k)
    h = dt / (n_stage // 2)
    for r in range(n_r):
        s = 0.0
        for i in range(k):
            s += x[r, i]
        sg[0] = s
        coupling[0] = coupling_row(x[r, :k], x[r, k:2 * k], a_dbar)
        for st in range(n_stage):
            t1, t2, t3 = table[st, 0], table[st, 1], table[st, 2]
            s = 0.0
            for i in range(k):
                mo = mode[r, i]
                p, pd, a, j = phi_ref[r, i], phi_dot_ref[r, i], phi_ddot_ref[r, i], phi_dddot_ref[r, i]
                if mo == NOMINAL:
                    e00, e01, e10, e11 = table[st, 3], table[st, 4], table[st, 5], table[st, 6]
                    e0, ed0 = x[r, i] - p, x[r, k + i] - pd
                    phi[i] = p + t1 * pd + t2 * a + t3 * j + e00 * e0 + e01 * ed0
                    v_phi[i] = pd + t1 * a + t2 * j + e10 * e0 + e11 * ed0
                elif mo == GAIN:
                    g = gain[r, i]
                    gkp = g * k_p
                    beta = (g - 1.0) * j / gkp
                    alpha = ((g - 1.0) * a - g * k_d * beta) / gkp
                    e00, e01, e10, e11 = gtab[r, i, st, 0], gtab[r, i, st, 1], gtab[r, i, st, 2], gtab[r, i, st, 3]
                    e0, ed0 = x[r, i] - p - alpha, x[r, k + i] - pd - beta
                    phi[i] = (p + t1 * pd + t2 * a + t3 * j + alpha + beta * t1
                              + e00 * e0 + e01 * ed0)
                    v_phi[i] = pd + t1 * a + t2 * j + beta + e10 * e0 + e11 * ed0
                elif mo == COAST:
                    phi[i] = x[r, i] + t1 * x[r, k + i]
                    v_phi[i] = x[r, k + i]
                else:
                    phi[i] = lock_phi[r, i]
                    v_phi[i] = 0.0
                s += phi[i]
            sg[st + 1] = s
            coupling[st + 1] = coupling_row(phi, v_phi, a_dbar)
        for i in range(k):
            out[r, i] = phi[i]
            out[r, k + i] = v_phi[i]
        b = 2 * k
        y = (x[r, b], x[r, b + 1], x[r, b + 2], x[r, b + 3], x[r, b + 4], x[r, b + 5], x[r, b + 6])
        fx, fy = push[r, 0], push[r, 1]
        for st in range(0, n_stage, 2):
            ok, y = _rk4_body(y, sg[st], sg[st + 1], sg[st + 2], coupling[st], coupling[st + 1],
                              coupling[st + 2], h, coef[r], fx, fy, inm[r])
            if not ok:
                return DOMAIN, out
        for i in range(7):
            out[r, b + i] = y[i]
    for r in range(n_r):
        for i in range(w):
            if not math.isfinite(out[r, i]):
                return NON_FINITE, out
    return OK, out


@njit
def euler(x, u_bar, coef, a_dbar, dt):
    """One explicit Euler step of the packed state x under ū (R, N-1): (status, new x), status
    :data:`OK` or :data:`NON_FINITE` (:func:`snake_mj.core.simplified_model.derivatives`)."""
    out = x + dt * derivatives(x, u_bar, coef, a_dbar)
    for r in range(out.shape[0]):
        for i in range(out.shape[1]):
            if not math.isfinite(out[r, i]):
                return NON_FINITE, out
    return OK, out


class SimplifiedPlant:
    """``R`` robots of the simplified model; the state is ``x``, (R, 2(N-1) + 7), packed."""

    name = "simplified"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = SimplifiedModel.from_config(scenario.robot)
        self._k = scenario.robot.n_links - 1
        self._rk4 = scenario.simulation.integrator == "rk4"
        self._substeps = scenario.simulation.substeps
        self._coef = self.model.coefficients
        self._a_dbar = np.ascontiguousarray(self.model.A_Dbar)
        self._convert = False
        self._coefs = None   # (R, 6) per robot when their link masses differ (set_link_mass)
        self._mass = np.full(len(scenario.formation.robots), float(self.model.m))
        self.time = 0.0
        self.x = self._initial()
        self._faults = SimplifiedFaults(self.x.shape[0], self._k)
        self._patch_coef, self._patch_key = np.zeros((0, 0, 6)), None
        self._fault_coef = np.zeros((self.x.shape[0], 6))    # each robot's, on its ground
        self._gtab0 = np.zeros(self._faults.shape + (2 * self._substeps, 4))   # no gain faults
        self._refresh_coefficients()
        r = scenario.robot
        self._sway = None if r.sway_sin == 0 and r.sway_cos == 0 else sway_weights(
            gait_phases(self._k, scenario.gait.phase_shift), r.sway_sin, r.sway_cos)
        """(N-1,) k of the heading sway k·φ the plant reports (robot.sway_*); None: none."""
        z = np.zeros((self.x.shape[0], self._k))   # compile (or load) the kernel in use now
        warm(f"simplified plant ({scenario.simulation.integrator})",
             lambda: self._kernel(z, z, z, z, 1.0, 1.0, 0.01) if self._rk4
             else euler(self.x, z, self._coef, self._a_dbar, 0.01))

    def _initial(self) -> np.ndarray:
        robots = self.scenario.formation.robots
        r, k = len(robots), self._k
        z = np.zeros(r)
        return pack(np.zeros((r, k)), np.zeros((r, k)),
                    np.array([np.radians(rb.theta0_deg) for rb in robots]), z,
                    np.array([rb.x0 for rb in robots]), np.array([rb.y0 for rb in robots]),
                    np.array([rb.vt0 for rb in robots]), z.copy(), z.copy())

    def reset(self, initial: InitialState | None = None) -> ReducedState:
        """The scenario's start (straight, at rest, v_t0 along the heading) or ``initial``
        (:class:`~snake_mj.core.interface.InitialState`, exactly), p_t = 0, t = 0."""
        self.time = 0.0
        if initial is None:
            self.x = self._initial()
        else:
            s = initial.resolved(self.x.shape[0], self._k)
            theta, v_theta = s.theta, s.v_theta
            if self._sway is not None:       # the reported heading's, the model's state
                theta, v_theta = theta - s.phi @ self._sway, v_theta - s.v_phi @ self._sway
            self.x = pack(s.phi, s.v_phi, theta, v_theta, s.px, s.py, s.vt, s.vn,
                          np.zeros(self.x.shape[0]))
        self._faults.clear()
        return self.state()

    @property
    def link_mass(self) -> np.ndarray:
        """(R,) each robot's link mass m [kg] now."""
        return self._mass.copy()

    def set_link_mass(self, mass) -> None:
        """Change the link mass m [kg] (a number: every robot; (R,): per robot) from the next
        step on; it stays over :meth:`reset`. The kernels read the model's coefficients
        (c_t/m, c_n/m, c_p/(N m): no recompile); robots of different masses are stepped one
        by one. The controller's model keeps its own m. ConfigError unless finite, > 0, and
        a number or (R,) (the model has one mass per robot)."""
        m = per_robot("set_link_mass", "mass", mass, self.x.shape[0], "kg")
        self._mass = m
        self.model = dataclasses.replace(self.model, m=float(m[0]))
        self._refresh_coefficients()

    def _refresh_coefficients(self) -> None:
        """The kernels' coefficients from the model (friction) and the link masses: ``_coef``
        (6,) the model's, ``_coef_rows`` (R, 6) each robot's (``_coefs`` too when masses
        differ), ``_inm`` (R,) 1/(N m)."""
        self._coef = self.model.coefficients
        if np.all(self._mass == self._mass[0]):
            self._coefs = None
            self._coef_rows = np.ascontiguousarray(np.tile(self._coef, (self.x.shape[0], 1)))
        else:
            self._coefs = np.stack([dataclasses.replace(self.model, m=float(m)).coefficients
                                    for m in self._mass])
            self._coef_rows = np.ascontiguousarray(self._coefs)
        self._inm = 1.0 / (self.model.n * self._mass)

    @property
    def ground_friction(self) -> dict[str, float]:
        """The ground's viscous friction now, {"c_t": .., "c_n": ..} [kg/s]."""
        return {"c_t": self.model.c_t, "c_n": self.model.c_n}

    def set_friction(self, *, c_t: float | None = None, c_n: float | None = None) -> None:
        """Change the viscous friction c_t, c_n [kg/s] (None: keep) from the next step on; it
        stays over :meth:`reset`. Nothing is recompiled: the kernels read the model's
        coefficients (c_p, ε follow). ConfigError unless c_n > c_t > 0."""
        new = merged_friction(self.ground_friction, {"c_t": c_t, "c_n": c_n})
        self.model = dataclasses.replace(self.model, **new)
        self._refresh_coefficients()

    def state(self) -> ReducedState:
        x, k = self.x, self._k
        # the body columns x[:, 2k + i] as the rows of x.T (views, unpacked in one go)
        theta, v_theta, px, py, vt, vn, pt = x.T[2 * k:]
        phi, v_phi = x[:, :k], x[:, k:2 * k]
        if self._sway is not None:   # the heading sway (robot.sway_*): θ + k·φ, v_θ + k·v_φ
            theta, v_theta = theta + phi @ self._sway, v_theta + v_phi @ self._sway
        return ReducedState(phi, v_phi, theta, v_theta, px, py, vt, vn, pt)

    def _kernel(self, phi_ref, phi_dot_ref, phi_ddot_ref, phi_dddot_ref, k_p: float, k_d: float,
                dt: float):
        """(status, new x) of :func:`advance` for a reference and gains, healthy or with the
        faults set (their per-joint modes, per-robot ground and pushes)."""
        f = self._faults
        table = _period_table(k_p, k_d, dt, self._substeps)
        if f.active:
            coef = self._faulted_coefficients()
            gtab = f.gain_tables(_period_table, k_p, k_d, dt, self._substeps)
        else:
            coef, gtab = self._coef_rows, self._gtab0
        return advance(self.x, phi_ref, phi_dot_ref, phi_ddot_ref, phi_dddot_ref, table, k_p, k_d,
                       f.mode, f.gain, gtab, f.lock_phi, coef, self._a_dbar, f.push, self._inm, dt)

    def _advance(self, command: JointCommand, dt: float):
        """(status, new x) of :func:`advance` for ``command``'s reference and gains."""
        refs = (command.phi_ref, command.phi_dot_ref, command.phi_ddot_ref, command.phi_dddot_ref)
        k_p, k_d = float(command.k_p), float(command.k_d)
        if not self._convert:
            try:
                out = self._kernel(*refs, k_p, k_d, dt)
            except Exception:  # noqa: BLE001 - not arrays the kernel takes (lists, ...)
                self._convert = True   # convert from now on (a failed typing is not cached)
            else:
                if out[0] != SHAPE:
                    return out
        # as numpy arithmetic would: any array-like, broadcast to (R, N-1) (or ValueError)
        shape = (self.x.shape[0], self._k)
        refs = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(r, dtype=float), shape))
                     for r in refs)
        return self._kernel(*refs, k_p, k_d, dt)

    def _euler_each_robot(self, u: np.ndarray, dt: float):
        """(status, new x) of :func:`euler` run robot by robot with each robot's coefficients
        (link masses that differ)."""
        u = np.ascontiguousarray(np.broadcast_to(np.asarray(u, dtype=float), (self.x.shape[0], self._k)))
        out, status = np.empty_like(self.x), OK
        for r, coef in enumerate(self._coefs):
            code, out[r:r + 1] = euler(self.x[r:r + 1], u[r:r + 1], coef, self._a_dbar, dt)
            status = code if code != OK else status
        return status, out

    def step(self, command: JointCommand, dt: float) -> None:
        if self._rk4 and evaluated_literally(command):
            status, x = self._literal_rk4(command, dt)
        elif self._rk4:
            status, x = self._advance(command, dt)
        elif self._faults.active:
            status, x = self._euler_faults(command, dt)
        else:   # the command's own law, literally (any JointCommand subclass)
            k = self._k
            u = np.asarray(command.accel(0.0, self.x[:, :k], self.x[:, k:2 * k]), dtype=float)
            if u.shape != (self.x.shape[0], k):
                u = np.broadcast_to(u, (self.x.shape[0], k))
            status, x = (euler(self.x, np.ascontiguousarray(u), self._coef, self._a_dbar, dt)
                         if self._coefs is None else self._euler_each_robot(u, dt))
        if status == DOMAIN:
            raise PlantDiverged(self.time + dt, "simplified state", "overflow (math domain error)")
        self.time += dt
        if status == NON_FINITE:
            raise PlantDiverged(self.time, "simplified state", "non-finite value after the step")
        self.x = x

    # -- faults (the contract of issue 14: docs/plant_faults.md) ------------------------------

    def set_actuator_faults(self, *, gain, limit, limp) -> None:
        """``gain`` (R, N-1) [-] multiplies each joint's ū (φ̈ = g ū) from the next period on.
        The model has no torques: a finite ``limit`` or a True ``limp`` is a ConfigError."""
        gain, limit, limp = checks.actuator_faults(gain, limit, limp, self._faults.shape)
        for name, bad in (("limit", np.isfinite(limit)), ("limp", limp)):
            if bad.any():
                raise ConfigError(f"set_actuator_faults({name}): a joint torque {name} has no "
                                  "meaning on the simplified plant (its joints have no torques); "
                                  "it takes gain only")
        self._faults.gain[:] = gain
        self._faults.update()

    def lock_joints(self, locked) -> None:
        """Hold the True joints (R, N-1) at their φ now (φ̇ set to 0, φ̈ = 0), release the
        False ones (their law acts again from the held state); locked joints keep their angle."""
        f, k = self._faults, self._k
        locked = checks.joint_array("lock_joints(locked)", locked, f.shape, dtype=bool)
        new = locked & ~f.locked
        f.lock_phi[new] = self.x[:, :k][new]
        v = self.x[:, k:2 * k]
        v[new] = 0.0
        f.locked[:] = locked
        f.update()

    def set_ground_patches(self, patches) -> None:
        """Ground patches (core.ground.GroundPatch, friction {"c_t", "c_n"} [kg/s]): a robot
        whose centre of mass p is in one at a period's start is advanced with the model's
        coefficients for that c_t, c_n (the last listed wins); empty: uniform ground."""
        f = self._faults
        f.patches = checks.ground_patches(patches, ("c_t", "c_n"), "simplified")
        self._patch_key = None                 # the patches' coefficients: _patch_coefficients
        self._update_patches()
        f.update()

    def ground_patch_of(self) -> np.ndarray:
        """(R, 1) index of the patch under each robot's centre of mass this period (-1: none)."""
        return self._faults.patch_of.copy()

    def set_push(self, force, link=None) -> None:
        """Hold the force (R, 2) [N] (world x-y) on each robot's centre of mass from the next
        period on (zeros: none); ``link`` is ignored (the model has no links)."""
        force, _ = checks.push(force, np.zeros(self._faults.shape[0], dtype=np.int64),
                               self._faults.shape[0], 1)
        self._faults.push[:] = force
        self._faults.update()

    def _patch_coefficients(self) -> np.ndarray:
        """(P, R, 6): the model's rate coefficients on each patch for each robot (its link
        mass, the patch's c_t, c_n), recomputed when the patches or the masses change."""
        key = (self._faults.patches, self._mass.tobytes())
        if key != self._patch_key:
            self._patch_coef = np.array([[dataclasses.replace(
                self.model, m=float(m), c_t=float(p.friction["c_t"]),
                c_n=float(p.friction["c_n"])).coefficients for m in self._mass]
                for p in self._faults.patches]).reshape(-1, self.x.shape[0], 6)
            self._patch_key = key
        return self._patch_coef

    def _update_patches(self) -> None:
        f, b = self._faults, 2 * self._k
        f.patch_of[:, 0] = (patch_index(f.patches, self.x[:, b + 2], self.x[:, b + 3])
                            if f.patches else -1)

    def _faulted_coefficients(self) -> np.ndarray:
        """(R, 6) each robot's coefficients on the ground under its centre of mass now."""
        f = self._faults
        self._update_patches()
        coef = self._fault_coef
        coef[:] = self._coef_rows
        if f.patches:
            on = np.nonzero(f.patch_of[:, 0] >= 0)[0]
            coef[on] = self._patch_coefficients()[f.patch_of[on, 0], on]
        return coef

    def _faulted_rate(self, x: np.ndarray, u: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """Rate of the packed state x under ū = ``u`` (R, N-1) with the faults set (numpy):
        :func:`derivatives` per robot on its coefficients ``coef`` (R, 6), φ̈ = g ū on the
        joints (0 where locked), the pushes added to v̇_t, v̇_n."""
        f, k, inm = self._faults, self._k, self._inm
        u = np.broadcast_to(u, f.shape) * f.gain
        u = np.where(f.locked, 0.0, u)
        rate = np.concatenate([derivatives(x[r:r + 1], np.ascontiguousarray(u[r:r + 1]),
                                           coef[r], self._a_dbar) for r in range(f.shape[0])])
        th = x[:, 2 * k]
        rate[:, 2 * k + 4] += inm * (f.push[:, 0] * np.cos(th) + f.push[:, 1] * np.sin(th))
        rate[:, 2 * k + 5] += inm * (f.push[:, 1] * np.cos(th) - f.push[:, 0] * np.sin(th))
        return rate

    def _euler_faults(self, command: JointCommand, dt: float):
        """(status, new x) of one Euler period with the faults set (numpy)."""
        f, k = self._faults, self._k
        u = np.asarray(command.accel(0.0, self.x[:, :k], self.x[:, k:2 * k]), dtype=float)
        x = self.x + dt * self._faulted_rate(self.x, u, self._faulted_coefficients())
        x[:, :k][f.locked], x[:, k:2 * k][f.locked] = f.lock_phi[f.locked], 0.0
        return (OK if np.isfinite(x).all() else NON_FINITE), x

    def _literal_rk4(self, command: JointCommand, dt: float):
        """(status, new x) of one period for a command evaluated literally (not exactly a
        JointCommand): ``simulation.substeps`` classical RK4 steps of the whole packed state
        under the model's :func:`derivatives` (the faults' rate, :meth:`_faulted_rate`, while
        any is set) with ū = ``command.accel(τ, φ, v_φ)`` at each stage time τ into the period
        and the stage's joint state. The body states then see the joints through the same
        stages as :func:`advance`; the joints follow the command's own law, whatever it is."""
        k, shape, f = self._k, (self.x.shape[0], self._k), self._faults
        if f.active:
            coef = self._faulted_coefficients()    # the ground under each robot at the start
            rate = lambda x, u: self._faulted_rate(x, u, coef)  # noqa: E731
        elif self._coefs is None:
            rate = lambda x, u: derivatives(x, u, self._coef, self._a_dbar)  # noqa: E731
        else:
            rate = lambda x, u: np.concatenate([derivatives(  # noqa: E731
                x[r:r + 1], u[r:r + 1], c, self._a_dbar) for r, c in enumerate(self._coefs)])

        def f_(tau: float, x: np.ndarray) -> np.ndarray:
            u = np.asarray(command.accel(tau, x[:, :k], x[:, k:2 * k]), dtype=float)
            return rate(x, np.ascontiguousarray(np.broadcast_to(u, shape)))

        h = dt / self._substeps
        x = self.x
        for i in range(self._substeps):
            t = i * h
            a = f_(t, x)
            b = f_(t + 0.5 * h, x + (0.5 * h) * a)
            c = f_(t + 0.5 * h, x + (0.5 * h) * b)
            d = f_(t + h, x + h * c)
            x = x + (h / 6.0) * (a + 2.0 * (b + c) + d)
        if f.active:
            x[:, :k][f.locked], x[:, k:2 * k][f.locked] = f.lock_phi[f.locked], 0.0
        return (OK if np.isfinite(x).all() else NON_FINITE), x

    def close(self) -> None:
        pass
