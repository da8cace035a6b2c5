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
(:meth:`PaperController.reset`) and its state lives in one preallocated (8, R) array.

Internal states, each (R,): λ [rad], λ̇ [rad/s], the φ_o filter (19), the δ2 derivative filter,
p_t,ref [m] and, with ``guidance.reference_derivatives = "filter"``, the θ_ref filter.
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit, warm
from snake_mj.core.config import Scenario
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.control.base import ControlOutput
from snake_mj.control.filters import (dirty_advance_at, dirty_coefficients, dirty_derivative_at,
                                      reference_accel_at, reference_advance_at,
                                      reference_coefficients, reference_jerk_at)
from snake_mj.control.formation import FormationLaw, formation_reference_at
from snake_mj.control.gait import (gait_phases, gait_reference, gait_reference_at,
                                   gait_vectors, gait_vectors_at)
from snake_mj.control.guidance import los_angle_at, los_heading_at, static_compensator_at
from snake_mj.control.speed import compensator_input_at, speed_terms_at

SIGNALS = ("theta_ref", "theta_ref_dot", "theta_los", "vt_ref", "vt_ref_dot", "pt_ref", "lambda",
           "lambda_dot", "u_lambda", "phi_o", "phi_o_cmd", "delta1", "delta2", "z1", "z2")
"""The float signals :func:`paper_step` writes, one row each of its (15, R) output."""
FLAGS = ("vt_guard", "delta1_guard")
"""The boolean signals, rows of its (2, R) output: the guards of (17) and (29) were active."""
(THETA_REF, THETA_REF_DOT, THETA_LOS, VT_REF, VT_REF_DOT, PT_REF_S, LAMBDA, LAMBDA_DOT, U_LAMBDA,
 PHI_O, PHI_O_CMD, DELTA1, DELTA2, Z1, Z2) = range(len(SIGNALS))
STATES = ("lambda", "lambda_dot", "pt_ref", "phi_o", "phi_o_dot", "delta2_lag", "theta_ref",
          "theta_ref_dot")
"""Rows of the controller's (8, R) internal state."""
LAM, LAM_DOT, PT_REF, PO_Y, PO_YD, D2_XF, TH_Y, TH_YD = range(len(STATES))
PARAMS = ("dt", "eps", "look_ahead", "alpha", "lambda1", "lambda2", "n_links", "k_theta",
          "vt_min", "m", "c_t", "c_p", "k_z0", "k_z1", "k_z2", "delta1_min", "v_d", "a",
          "po_omega", "po_damping", "po_a00", "po_a01", "po_a10", "po_a11", "po_b0", "po_b1",
          "d2_gain", "d2_decay", "th_omega", "th_damping", "th_a00", "th_a01", "th_a10",
          "th_a11", "th_b0", "th_b1")
"""Entries of the packed parameter vector of :func:`paper_step`."""
(DT, EPS, LOOK_AHEAD, ALPHA, LAMBDA1, LAMBDA2, N_LINKS, K_THETA, VT_MIN, M, C_T, C_P, K_Z0, K_Z1,
 K_Z2, DELTA1_MIN, V_D, A, PO_W, PO_Z, PO_A00, PO_A01, PO_A10, PO_A11, PO_B0, PO_B1, D2_GAIN,
 D2_DECAY, TH_W, TH_Z, TH_A00, TH_A01, TH_A10, TH_A11, TH_B0, TH_B1) = range(len(PARAMS))
_FIELDS = ("phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt")


@njit
def paper_step(first, filter_mode, p, A_Dbar, laplacian, offsets, y_path, phases,
               phi, v_phi, theta, v_theta, px, py, vt, vn, pt, vt_dot, vbar_n_dot,
               x, sig, flags, cmd):
    """One control period of :class:`PaperController` for every robot.

    Evaluates the laws on the reduced state (phi ... pt), writes the signals ``sig`` (15, R)
    and ``flags`` (2, R) (:data:`SIGNALS`, :data:`FLAGS`) and the command ``cmd`` (4, R, N-1)
    = (φ_ref, φ̇_ref, φ̈_ref, φ⃛_ref), then advances the state ``x`` (8, R) (:data:`STATES`)
    in place by one period. ``first``: the δ2 and θ_ref filters start at their first input.
    ``filter_mode``: θ̇_ref, θ̈_ref from the θ_ref filter; otherwise from (14) through
    ``vt_dot`` = v̇_t and ``vbar_n_dot`` = d v̄_n/dt of the simplified model (R,).
    """
    n, k = theta.shape[0], phases.shape[0]
    dt, eps, look_ahead, alpha = p[DT], p[EPS], p[LOOK_AHEAD], p[ALPHA]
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
            theta_los = los_angle_at(e, look_ahead)
            if first:
                x[TH_Y, r], x[TH_YD, r] = theta_los, 0.0
            theta_ref, theta_ref_dot = x[TH_Y, r], x[TH_YD, r]
            theta_ref_ddot = reference_accel_at(theta_ref, theta_ref_dot, theta_los, p[TH_W],
                                                p[TH_Z])
        else:       # differentiate p̄_y through the simplified model on the reduced state
            vbar_n = vn[r] + eps * v_theta[r]
            e_dot = vt[r] * s + vbar_n * c
            e_ddot = (vt_dot[r] * s + vbar_n_dot[r] * c
                      + v_theta[r] * (vt[r] * c - vbar_n * s))
            theta_ref, theta_ref_dot, theta_ref_ddot = los_heading_at(e, e_dot, e_ddot,
                                                                      look_ahead)
            theta_los = theta_ref
        # gait (10) at the current λ, static compensator (17), its filter (19)
        lam, lam_dot = x[LAM, r], x[LAM_DOT, r]
        S_sum = 0.0
        for i in range(k):
            S[i], C[i] = gait_vectors_at(lam, alpha, phases[i])
            S_sum += S[i]
        phi_o_cmd, vt_guard = static_compensator_at(
            theta[r] - theta_ref, theta_ref_dot, theta_ref_ddot, vt[r], S_sum, p[LAMBDA1],
            p[LAMBDA2], p[N_LINKS], p[K_THETA], p[VT_MIN])
        phi_o, phi_o_dot = x[PO_Y, r], x[PO_YD, r]
        phi_o_ddot = reference_accel_at(phi_o, phi_o_dot, phi_o_cmd, p[PO_W], p[PO_Z])
        # formation (51), speed (24)-(30), compensator (35) with the dirty derivative of δ2
        vt_ref, vt_ref_dot, _ = formation_reference_at(r, laplacian, offsets, p[V_D], p[A],
                                                       px, px_dot)
        for i in range(k):
            phi_ref[i] = S[i] + phi_o
        pt_ref = x[PT_REF, r]
        pt_err, vt_err, z1, delta1, delta2, delta1_guard = speed_terms_at(
            phi_ref, C, A_Dbar, pt[r], pt_ref, vt[r], vn[r], vt_ref, vt_ref_dot, phi_o_dot,
            p[M], p[N_LINKS], p[C_T], p[C_P], p[K_Z0], p[K_Z1], p[DELTA1_MIN])
        if first:
            x[D2_XF, r] = delta2
        delta2_dot = dirty_derivative_at(delta2, x[D2_XF, r], p[D2_GAIN])
        u_lam, z2 = compensator_input_at(z1, delta1, lam_dot, delta2, delta2_dot, p[K_Z2])
        # the command: φ_ref (10) and its derivatives
        phi_o_dddot = reference_jerk_at(phi_o_dot, phi_o_ddot, p[PO_W], p[PO_Z])
        for i in range(k):
            cmd[0, r, i], cmd[1, r, i], cmd[2, r, i], cmd[3, r, i] = gait_reference_at(
                S[i], C[i], lam_dot, u_lam, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot)
        sig[THETA_REF, r], sig[THETA_REF_DOT, r], sig[THETA_LOS, r] = \
            theta_ref, theta_ref_dot, theta_los
        sig[VT_REF, r], sig[VT_REF_DOT, r], sig[PT_REF_S, r] = vt_ref, vt_ref_dot, pt_ref
        sig[LAMBDA, r], sig[LAMBDA_DOT, r], sig[U_LAMBDA, r] = lam, lam_dot, u_lam
        sig[PHI_O, r], sig[PHI_O_CMD, r] = phi_o, phi_o_cmd
        sig[DELTA1, r], sig[DELTA2, r], sig[Z1, r], sig[Z2, r] = delta1, delta2, z1, z2
        flags[0, r], flags[1, r] = vt_guard, delta1_guard
        # advance the internal states over one period, inputs held
        x[LAM, r] = lam + lam_dot * dt + 0.5 * u_lam * dt * dt
        x[LAM_DOT, r] = lam_dot + u_lam * dt
        x[PT_REF, r] = pt_ref + vt_ref * dt
        x[PO_Y, r], x[PO_YD, r] = reference_advance_at(
            phi_o, phi_o_dot, phi_o_cmd, p[PO_A00], p[PO_A01], p[PO_A10], p[PO_A11], p[PO_B0],
            p[PO_B1])
        x[D2_XF, r] = dirty_advance_at(delta2, x[D2_XF, r], p[D2_DECAY])
        if filter_mode:
            x[TH_Y, r], x[TH_YD, r] = reference_advance_at(
                theta_ref, theta_ref_dot, theta_los, p[TH_A00], p[TH_A01], p[TH_A10],
                p[TH_A11], p[TH_B0], p[TH_B1])


class PaperController:
    """The maneuvering controller of sections 4-6 for every robot, coupled by (51).

    Its model (ε, λ1, λ2, c_t, c_p, A D̄) is the one the controller believes,
    :meth:`~snake_mj.core.config.Scenario.controller_model` (``[robot]`` with ``[model]``'s
    overrides), not necessarily the plant's."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = SimplifiedModel.from_config(scenario.controller_model())
        self.dt = scenario.simulation.dt
        self._phases = gait_phases(scenario.robot.n_links - 1, scenario.gait.phase_shift)
        robots = scenario.formation.robots
        self.y_path = np.array([rb.y_path for rb in robots])
        self.formation = FormationLaw(scenario.formation.gamma_matrix(),
                                      [rb.offset_x for rb in robots],
                                      scenario.formation.v_d, scenario.formation.a)
        self._filter_mode = scenario.guidance.reference_derivatives == "filter"
        self._k_p, self._k_d = float(scenario.gains.k_p), float(scenario.gains.k_d)
        self._x = np.zeros((len(STATES), scenario.n_robots))
        self._pack()
        self._first = True

    def _pack(self) -> None:
        """The parameter vector and matrices of :func:`paper_step`, from the scenario, the
        model and :attr:`formation` (read at every reset)."""
        sc, mdl, flt, g = self.scenario, self.model, self.scenario.filter, self.scenario.gains
        law = self.formation
        values = dict(
            dt=self.dt, eps=mdl.eps, look_ahead=sc.guidance.look_ahead, alpha=sc.gait.amplitude,
            lambda1=mdl.lambda1, lambda2=mdl.lambda2, n_links=mdl.n, k_theta=g.k_theta,
            vt_min=sc.guidance.vt_min, m=mdl.m, c_t=mdl.c_t, c_p=mdl.c_p, k_z0=g.k_z0,
            k_z1=g.k_z1, k_z2=g.k_z2, delta1_min=flt.delta1_min, v_d=law.v_d, a=law.a)
        # the reference filters (19) of φ_o and θ_ref: (ω_n, ψ) and their ZOH coefficients
        th_omega = sc.guidance.derivative_filter_omega
        for prefix, omega, damping in (("po", flt.omega_n, flt.damping), ("th", th_omega, 1.0)):
            coef = reference_coefficients(omega, damping, self.dt)
            values.update({f"{prefix}_omega": omega, f"{prefix}_damping": damping})
            values.update(zip((f"{prefix}_{c}" for c in ("a00", "a01", "a10", "a11", "b0", "b1")),
                              coef))
        # the dirty derivative of δ2 in (35)
        values["d2_gain"], values["d2_decay"] = dirty_coefficients(flt.delta2_tau, self.dt)
        self._p = np.array([float(values[name]) for name in PARAMS])
        self._A_Dbar = np.ascontiguousarray(mdl.A_Dbar, dtype=float)
        self._laplacian = np.ascontiguousarray(law.laplacian, dtype=float)
        self._offsets = np.ascontiguousarray(law.offsets, dtype=float)
        self._y_path = np.ascontiguousarray(self.y_path, dtype=float)
        self._phases_c = np.ascontiguousarray(self._phases, dtype=float)
        self._none = np.zeros(len(self._y_path))

    def reset(self, state: ReducedState) -> None:
        """All compensator states zero (section 8: "all the other states were set to zero")."""
        self._pack()
        self._x = np.zeros((len(STATES), state.n_robots))
        self._x[PT_REF] = state.pt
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
        return self._x[PO_Y].copy(), self._x[LAM_DOT].copy()


class OpenLoopGait:
    """The gait (10) at a fixed frequency ω with joint control (12): no heading or speed control.

    λ = ω t and a constant joint offset φ_o [m] (0 by default; a constant φ_o turns the snake,
    which measures a plant's turning gain). Used by ``snake-mj gait`` to measure what a gait
    does on a plant.
    """

    def __init__(self, scenario: Scenario, *, omega: float, phi_o: float = 0.0):
        self.scenario = scenario
        self.omega = float(omega)
        self._phases = np.ascontiguousarray(
            gait_phases(scenario.robot.n_links - 1, scenario.gait.phase_shift), dtype=float)
        self._zero = np.zeros(scenario.n_robots)
        self._phi_o = np.full(scenario.n_robots, float(phi_o))

    def reset(self, state: ReducedState) -> None:
        pass

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        sc = self.scenario
        lam = np.full(state.n_robots, self.omega * t)
        lam_dot = np.full(state.n_robots, self.omega)
        S, C = gait_vectors(lam, float(sc.gait.amplitude), self._phases)
        zero, phi_o = self._zero, self._phi_o
        refs = gait_reference(S, C, lam_dot, zero, phi_o, zero, zero, zero)
        return ControlOutput(JointCommand(*refs, sc.gains.k_p, sc.gains.k_d),
                             {"lambda": lam, "lambda_dot": lam_dot, "phi_o": phi_o})
