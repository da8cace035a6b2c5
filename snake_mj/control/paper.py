"""The paper's controller, assembled: gait (10), joint control (12), LOS (14), static
compensator (17), reference filter (19), backstepping (21)-(35), formation law (51).

:class:`PaperController` is written once against :class:`~snake_mj.core.interface.ReducedState` and is
used unchanged on every plant. :class:`OpenLoopGait` is the gait alone (fixed frequency, no
heading or speed control) for open-loop gait studies.

Per control period ``dt`` the controller evaluates its laws on the current reduced state, then
advances its internal states exactly under zero-order hold (λ̈ = u_λ held; the linear
filters through their matrix exponentials; p_t,ref with v_t,ref held). All of it is one
compiled call, :func:`paper_step`, which calls the laws' own kernels (``*_at`` in gait,
guidance, speed, formation, filters) robot by robot; its parameters are packed once
(:meth:`PaperController.reset`) and its state lives in one preallocated (10, R) array.

Internal states, each (R,): λ [rad], λ̇ [rad/s], the φ_o filter (19), the δ2 derivative filter,
p_t,ref [m], with ``guidance.reference_derivatives = "filter"`` the θ_ref filter, and the
soft start's v_0 and clock (``[startup]``, beyond the paper: off by default).
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from snake_mj.core.compiled import indices, njit, pack, params, unpack, warm
from snake_mj.core.config import GainsConfig, Scenario
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.control.base import ControlOutput
from snake_mj.control.filters import (dirty_advance_at, dirty_coefficients, dirty_derivative_at,
                                      reference_accel_at, reference_advance_at,
                                      reference_coefficients, reference_jerk_at)
from snake_mj.control.formation import FormationLaw, formation_reference_at, soft_start_at
from snake_mj.control.gait import (gait_reference, gait_reference_at, gait_vectors,
                                   gait_vectors_at, scenario_phases)
from snake_mj.control.guidance import los_angle_at, los_heading_at, static_compensator_at
from snake_mj.control.speed import compensator_input_at, speed_terms_at

SIGNALS = ("theta_ref", "theta_ref_dot", "theta_los", "vt_ref", "vt_ref_dot", "pt_ref", "lambda",
           "lambda_dot", "u_lambda", "phi_o", "phi_o_cmd", "delta1", "delta2", "z1", "z2")
"""The float signals :func:`paper_step` writes, one row each of its (15, R) output."""
FLAGS = ("vt_guard", "delta1_guard")
"""The boolean signals, rows of its (2, R) output: the guards of (17) and (29) were active."""
STATES = ("lambda", "lambda_dot", "pt_ref", "phi_o", "phi_o_dot", "delta2_lag", "theta_ref",
          "theta_ref_dot", "vt_start", "periods")
"""Rows of the controller's (10, R) internal state (``vt_start``: v_0 of the soft start, set at
reset; ``periods``: control periods since reset)."""
SIG, FLAG = indices("SignalRows", SIGNALS), indices("FlagRows", FLAGS)
X = indices("StateRows", STATES)
"""The rows of ``sig``, ``flags``, ``x`` by name (``x[X.theta_ref, r]``; ``X.lambda_``)."""

PaperParams = params("PaperParams", (
    *(f.name for f in fields(GainsConfig)),     # [gains], every one: a new gain is here by itself
    "dt", "eps", "look_ahead", "alpha", "lambda1", "lambda2", "n_links", "vt_min", "m", "c_t",
    "c_p", "delta1_min", "v_d", "a",
    "ramp_time", "ramp_cosine",                 # [startup]'s soft start of v_t,ref (beyond the paper)
    # the reference filters (19) of φ_o (po_) and θ_ref (th_): (ω_n, ψ), ZOH coefficients
    "po_omega", "po_damping", "po_a00", "po_a01", "po_a10", "po_a11", "po_b0", "po_b1",
    "th_omega", "th_damping", "th_a00", "th_a01", "th_a10", "th_a11", "th_b0", "th_b1",
    "d2_gain", "d2_decay"))                     # the dirty derivative of δ2 in (35)
"""The parameters :func:`paper_step` reads, by name (``p.k_theta``): the one declaration of
them. Built by :func:`paper_params`, crossing into the kernel as :func:`~snake_mj.core.compiled.pack`'s
vector."""


def paper_params(scenario: Scenario, model: SimplifiedModel, law: FormationLaw) -> PaperParams:
    """:data:`PaperParams` of ``scenario`` with the controller's ``model`` and formation ``law``
    (by keyword: a field left out or unknown raises TypeError)."""
    sc, mdl, flt, dt = scenario, model, scenario.filter, scenario.simulation.dt
    values = {f.name: getattr(sc.gains, f.name) for f in fields(GainsConfig)}
    values.update(
        dt=dt, eps=mdl.eps, look_ahead=sc.guidance.look_ahead, alpha=sc.gait.amplitude,
        lambda1=mdl.lambda1, lambda2=mdl.lambda2, n_links=mdl.n, vt_min=sc.guidance.vt_min,
        m=mdl.m, c_t=mdl.c_t, c_p=mdl.c_p, delta1_min=flt.delta1_min, v_d=law.v_d, a=law.a,
        ramp_time=sc.startup.ramp_time, ramp_cosine=sc.startup.ramp_shape == "cosine")
    th_omega = sc.guidance.derivative_filter_omega
    for prefix, omega, damping in (("po", flt.omega_n, flt.damping), ("th", th_omega, 1.0)):
        coef = reference_coefficients(omega, damping, dt)
        values.update({f"{prefix}_omega": omega, f"{prefix}_damping": damping})
        values.update(zip((f"{prefix}_{c}" for c in ("a00", "a01", "a10", "a11", "b0", "b1")),
                          coef))
    values["d2_gain"], values["d2_decay"] = dirty_coefficients(flt.delta2_tau, dt)
    return PaperParams(**{k: float(v) for k, v in values.items()})


_FIELDS = ("phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt")


@njit
def paper_step(first, filter_mode, p_vec, A_Dbar, laplacian, offsets, y_path, phases,
               phi, v_phi, theta, v_theta, px, py, vt, vn, pt, vt_dot, vbar_n_dot,
               x, sig, flags, cmd):
    """One control period of :class:`PaperController` for every robot.

    Evaluates the laws on the reduced state (phi ... pt), writes the signals ``sig`` (15, R)
    and ``flags`` (2, R) (:data:`SIGNALS`, :data:`FLAGS`) and the command ``cmd`` (4, R, N-1)
    = (φ_ref, φ̇_ref, φ̈_ref, φ⃛_ref), then advances the state ``x`` (10, R) (:data:`STATES`)
    in place by one period. ``p_vec``: :data:`PaperParams`, packed. ``first``: the δ2 and
    θ_ref filters start at their first input. ``filter_mode``: θ̇_ref, θ̈_ref from the θ_ref
    filter; otherwise from (14) through ``vt_dot`` = v̇_t and ``vbar_n_dot`` = d v̄_n/dt of the
    simplified model (R,).
    """
    p = unpack(PaperParams, p_vec)
    n, k = theta.shape[0], phases.shape[0]
    dt, eps, alpha = p.dt, p.eps, p.alpha
    cos_t, sin_t, px_dot = np.empty(n), np.empty(n), np.empty(n)
    for r in range(n):
        cos_t[r], sin_t[r] = math.cos(theta[r]), math.sin(theta[r])
        px_dot[r] = vt[r] * cos_t[r] - vn[r] * sin_t[r]
    S, C, phi_ref = np.empty(k), np.empty(k), np.empty(k)
    for r in range(n):
        c, s = cos_t[r], sin_t[r]
        # heading reference (14), θ̇_ref, θ̈_ref
        e = py[r] + eps * s - y_path[r]                 # p̄_y - y_path
        if filter_mode:
            theta_los = los_angle_at(e, p)
            if first:
                x[X.theta_ref, r], x[X.theta_ref_dot, r] = theta_los, 0.0
            theta_ref, theta_ref_dot = x[X.theta_ref, r], x[X.theta_ref_dot, r]
            theta_ref_ddot = reference_accel_at(theta_ref, theta_ref_dot, theta_los, p.th_omega,
                                                p.th_damping)
        else:       # differentiate p̄_y through the simplified model on the reduced state
            vbar_n = vn[r] + eps * v_theta[r]
            e_dot = vt[r] * s + vbar_n * c
            e_ddot = (vt_dot[r] * s + vbar_n_dot[r] * c
                      + v_theta[r] * (vt[r] * c - vbar_n * s))
            theta_ref, theta_ref_dot, theta_ref_ddot = los_heading_at(e, e_dot, e_ddot, p)
            theta_los = theta_ref
        # gait (10) at the current λ, static compensator (17), its filter (19)
        lam, lam_dot = x[X.lambda_, r], x[X.lambda_dot, r]
        S_sum = 0.0
        for i in range(k):
            S[i], C[i] = gait_vectors_at(lam, alpha, phases[i])
            S_sum += S[i]
        phi_o_cmd, vt_guard = static_compensator_at(
            theta[r] - theta_ref, theta_ref_dot, theta_ref_ddot, vt[r], S_sum, p)
        phi_o, phi_o_dot = x[X.phi_o, r], x[X.phi_o_dot, r]
        phi_o_ddot = reference_accel_at(phi_o, phi_o_dot, phi_o_cmd, p.po_omega, p.po_damping)
        # formation (51), speed (24)-(30), compensator (35) with the dirty derivative of δ2
        vt_ref, vt_ref_dot, _ = formation_reference_at(r, px, px_dot, laplacian, offsets, p)
        vt_ref, vt_ref_dot = soft_start_at(x[X.periods, r] * dt, x[X.vt_start, r], vt_ref,
                                           vt_ref_dot, p)
        for i in range(k):
            phi_ref[i] = S[i] + phi_o
        pt_ref = x[X.pt_ref, r]
        pt_err, vt_err, z1, delta1, delta2, delta1_guard = speed_terms_at(
            pt[r], pt_ref, vt[r], vn[r], vt_ref, vt_ref_dot, phi_ref, C, phi_o_dot, A_Dbar, p)
        if first:
            x[X.delta2_lag, r] = delta2
        delta2_dot = dirty_derivative_at(delta2, x[X.delta2_lag, r], p.d2_gain)
        u_lam, z2 = compensator_input_at(z1, delta1, lam_dot, delta2, delta2_dot, p)
        # the command: φ_ref (10) and its derivatives
        phi_o_dddot = reference_jerk_at(phi_o_dot, phi_o_ddot, p.po_omega, p.po_damping)
        for i in range(k):
            cmd[0, r, i], cmd[1, r, i], cmd[2, r, i], cmd[3, r, i] = gait_reference_at(
                S[i], C[i], lam_dot, u_lam, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot)
        sig[SIG.theta_ref, r], sig[SIG.theta_ref_dot, r], sig[SIG.theta_los, r] = \
            theta_ref, theta_ref_dot, theta_los
        sig[SIG.vt_ref, r], sig[SIG.vt_ref_dot, r] = vt_ref, vt_ref_dot
        sig[SIG.pt_ref, r], sig[SIG.lambda_, r], sig[SIG.lambda_dot, r] = pt_ref, lam, lam_dot
        sig[SIG.u_lambda, r], sig[SIG.phi_o, r], sig[SIG.phi_o_cmd, r] = u_lam, phi_o, phi_o_cmd
        sig[SIG.delta1, r], sig[SIG.delta2, r] = delta1, delta2
        sig[SIG.z1, r], sig[SIG.z2, r] = z1, z2
        flags[FLAG.vt_guard, r], flags[FLAG.delta1_guard, r] = vt_guard, delta1_guard
        # advance the internal states over one period, inputs held
        x[X.lambda_, r] = lam + lam_dot * dt + 0.5 * u_lam * dt * dt
        x[X.lambda_dot, r] = lam_dot + u_lam * dt
        x[X.pt_ref, r] = pt_ref + vt_ref * dt
        x[X.periods, r] += 1.0
        x[X.phi_o, r], x[X.phi_o_dot, r] = reference_advance_at(
            phi_o, phi_o_dot, phi_o_cmd, p.po_a00, p.po_a01, p.po_a10, p.po_a11, p.po_b0,
            p.po_b1)
        x[X.delta2_lag, r] = dirty_advance_at(delta2, x[X.delta2_lag, r], p.d2_decay)
        if filter_mode:
            x[X.theta_ref, r], x[X.theta_ref_dot, r] = reference_advance_at(
                theta_ref, theta_ref_dot, theta_los, p.th_a00, p.th_a01, p.th_a10, p.th_a11,
                p.th_b0, p.th_b1)


class PaperController:
    """The maneuvering controller of sections 4-6 for every robot, coupled by (51).

    Its model (ε, λ1, λ2, c_t, c_p, A D̄) is the one the controller believes,
    :meth:`~snake_mj.core.config.Scenario.controller_model` (``[robot]`` with ``[model]``'s
    overrides), not necessarily the plant's."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = SimplifiedModel.from_config(scenario.controller_model())
        self.dt = scenario.simulation.dt
        self._phases = scenario_phases(scenario)
        self.y_path = np.array([rb.y_path for rb in scenario.formation.robots])
        self.formation = FormationLaw.from_scenario(scenario)
        self._filter_mode = scenario.guidance.reference_derivatives == "filter"
        self._k_p, self._k_d = float(scenario.gains.k_p), float(scenario.gains.k_d)
        self._x = np.zeros((len(STATES), scenario.n_robots))
        self._pack()
        self._first = True

    def _pack(self) -> None:
        """The parameters (:func:`paper_params`) and matrices of :func:`paper_step`, from the
        scenario, the model and :attr:`formation` (read at every reset)."""
        mdl, law = self.model, self.formation
        self.params = paper_params(self.scenario, mdl, law)
        self._p = pack(self.params)
        self._A_Dbar = np.ascontiguousarray(mdl.A_Dbar, dtype=float)
        self._laplacian = np.ascontiguousarray(law.laplacian, dtype=float)
        self._offsets = np.ascontiguousarray(law.offsets, dtype=float)
        self._y_path = np.ascontiguousarray(self.y_path, dtype=float)
        self._phases_c = self._phases
        self._none = np.zeros(len(self._y_path))

    def reset(self, state: ReducedState) -> None:
        """All compensator states zero (section 8: "all the other states were set to zero")."""
        self._pack()
        self._x = np.zeros((len(STATES), state.n_robots))
        self._x[X.pt_ref] = state.pt
        if self.scenario.startup.ramp_from == "initial":
            self._x[X.vt_start] = state.vt
        self._first = True  # δ2 and θ_ref filters start at their first input
        # compile (or load from the cache) for this plant's array layouts, timed once per process
        layout = "".join("C" if getattr(state, f).flags.c_contiguous else "A" for f in _FIELDS)
        warm(f"control.paper_step[{layout}]", lambda: self._outputs(state, self._x.copy()))

    def _model_rates(self, state: ReducedState) -> tuple[np.ndarray, np.ndarray]:
        """(v̇_t, d v̄_n/dt) of the simplified model (8), (9) on the reduced state."""
        mdl = self.model
        vt_dot = mdl.tangential_accel(state.vt, state.vn, state.phi.sum(-1),
                                      mdl.coupling(state.phi, state.v_phi))
        vbar_n = state.vn + mdl.eps * state.v_theta
        return (np.ascontiguousarray(vt_dot, dtype=float),
                np.ascontiguousarray(mdl.vbar_n_rate(state.v_theta, vbar_n), dtype=float))

    def _outputs(self, state: ReducedState, x: np.ndarray):
        """(signals (15, R), flags (2, R), command (4, R, N-1)) of one :func:`paper_step` on
        ``state`` that advances ``x``."""
        n, k = state.phi.shape
        if n != self._y_path.shape[0] or k != self._phases_c.shape[0]:
            raise ValueError(f"state for {n} robots with {k} joints; the scenario has "
                             f"{self._y_path.shape[0]} robots with {self._phases_c.shape[0]}")
        sig = np.empty((len(SIGNALS), n))
        flags = np.empty((len(FLAGS), n), dtype=np.bool_)
        cmd = np.empty((4, n, k))
        if self._filter_mode:
            vt_dot = vbar_n_dot = self._none
        else:
            vt_dot, vbar_n_dot = self._model_rates(state)
        paper_step(self._first, self._filter_mode, self._p, self._A_Dbar, self._laplacian,
                   self._offsets, self._y_path, self._phases_c, state.phi, state.v_phi,
                   state.theta, state.v_theta, state.px, state.py, state.vt, state.vn, state.pt,
                   vt_dot, vbar_n_dot, x, sig, flags, cmd)
        return sig, flags, cmd

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        sig, flags, cmd = self._outputs(state, self._x)
        self._first = False
        signals = dict(zip(SIGNALS, sig))
        signals["vt_guard"], signals["delta1_guard"] = flags
        return ControlOutput(JointCommand(cmd[0], cmd[1], cmd[2], cmd[3], self._k_p, self._k_d),
                             signals)

    def period_end(self) -> tuple[np.ndarray, np.ndarray]:
        """(φ_o [m], λ̇ [rad/s]), each (R,): the joint offset and gait frequency the last
        :meth:`step` reaches at the end of its control period (copies of the controller's
        state; snake_mj.envs' gait-level policy acts with them)."""
        return self._x[X.phi_o].copy(), self._x[X.lambda_dot].copy()


class OpenLoopGait:
    """The gait (10) at a fixed frequency ω with joint control (12): no heading or speed control.

    λ = ω t and a constant joint offset φ_o [m] (0 by default; a constant φ_o turns the snake,
    which measures a plant's turning gain), at the amplitude α [m] (default the scenario's
    ``gait.amplitude``). Each of ``omega``, ``phi_o`` and ``amplitude`` is a number (every
    robot alike) or one value per robot, (R,): the robots are not coupled, so one run can hold
    R independent open-loop experiments (the calibration fit runs its candidates so). Used by
    ``snake-mj gait`` to measure what a gait does on a plant.
    """

    def __init__(self, scenario: Scenario, *, omega, phi_o=0.0, amplitude=None):
        self.scenario = scenario
        n = scenario.n_robots
        alpha = scenario.gait.amplitude if amplitude is None else amplitude
        self.omega = _per_robot("omega", omega, n)
        """(R,) ω [rad/s] per robot."""
        self._alpha = _per_robot("amplitude", alpha, n)
        self._phi_o = _per_robot("phi_o", phi_o, n)
        self._phases = scenario_phases(scenario)
        self._zero = np.zeros(n)

    def reset(self, state: ReducedState) -> None:
        pass

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        sc = self.scenario
        lam = self.omega * t
        lam_dot = self.omega
        S, C = gait_vectors(lam, self._alpha, self._phases)
        zero, phi_o = self._zero, self._phi_o
        refs = gait_reference(S, C, lam_dot, zero, phi_o, zero, zero, zero)
        return ControlOutput(JointCommand(*refs, sc.gains.k_p, sc.gains.k_d),
                             {"lambda": lam, "lambda_dot": lam_dot, "phi_o": phi_o})


def _per_robot(name: str, value, n: int) -> np.ndarray:
    """``value`` (a number or (n,)) as a new contiguous float (n,) array; ValueError otherwise."""
    a = np.asarray(value, dtype=float)
    if a.shape not in ((), (n,)):
        raise ValueError(f"OpenLoopGait {name}: a number or one per robot, ({n},); got shape "
                         f"{a.shape}")
    return np.array(np.broadcast_to(a, (n,)), dtype=float)
