"""The paper's controller, assembled: gait (10), joint control (12), LOS (14), static
compensator (17), reference filter (19), backstepping (21)-(35), formation law (51).

:class:`PaperController` is written once against :class:`~snake_mj.core.interface.ReducedState` and is
used unchanged on every plant. :class:`OpenLoopGait` is the gait alone (fixed frequency, no
heading or speed control) for open-loop gait studies.

Per control period ``dt`` the controller evaluates its laws on the current reduced state, then
advances its internal states exactly under zero-order hold (λ̈ = u_λ held; the linear
filters through their matrix exponentials; p_t,ref with v_t,ref held).

Internal states, each (R,): λ [rad], λ̇ [rad/s], the φ_o filter (19), the δ2 derivative filter,
p_t,ref [m] and, with ``guidance.reference_derivatives = "filter"``, the θ_ref filter.
"""

from __future__ import annotations

import numpy as np

from snake_mj.core.config import Scenario
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.control.base import ControlOutput
from snake_mj.control.filters import DirtyDerivative, SecondOrderReference
from snake_mj.control.formation import FormationLaw
from snake_mj.control.gait import gait_phases, gait_reference, gait_vectors
from snake_mj.control.guidance import los_heading, static_compensator
from snake_mj.control.speed import compensator_input, speed_terms


class PaperController:
    """The maneuvering controller of sections 4-6 for every robot, coupled by (51)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = SimplifiedModel.from_config(scenario.robot)
        self._A_Dbar = self.model.A_Dbar
        n_robots = scenario.n_robots
        self.dt = scenario.simulation.dt
        self._phases = gait_phases(scenario.robot.n_links - 1, scenario.gait.phase_shift)
        robots = scenario.formation.robots
        self.y_path = np.array([rb.y_path for rb in robots])
        self.formation = FormationLaw(scenario.formation.gamma_matrix(),
                                      [rb.offset_x for rb in robots],
                                      scenario.formation.v_d, scenario.formation.a)
        flt = scenario.filter
        self.phi_o_filter = SecondOrderReference(flt.omega_n, flt.damping, self.dt, n_robots)
        self.delta2_filter = DirtyDerivative(flt.delta2_tau, self.dt, n_robots)
        self.theta_filter = (SecondOrderReference(scenario.guidance.derivative_filter_omega, 1.0,
                                                  self.dt, n_robots)
                             if scenario.guidance.reference_derivatives == "filter" else None)
        self.lam = np.zeros(n_robots)
        self.lam_dot = np.zeros(n_robots)
        self.pt_ref = np.zeros(n_robots)
        self._first = True

    def reset(self, state: ReducedState) -> None:
        """All compensator states zero (section 8: "all the other states were set to zero")."""
        n = state.n_robots
        self.lam = np.zeros(n)
        self.lam_dot = np.zeros(n)
        self.pt_ref = np.array(state.pt, dtype=float)
        self.phi_o_filter.reset(np.zeros(n))
        self._first = True  # δ2 and θ_ref filters start at their first input

    # -- the laws, evaluated on one reduced state ---------------------------------------------

    def _heading_reference(self, state: ReducedState, c: np.ndarray, s: np.ndarray):
        """θ_ref, θ̇_ref, θ̈_ref from (14) and p̄_y (R,) with the configured derivative source.
        ``c``, ``s``: cos θ and sin θ."""
        mdl = self.model
        eps = mdl.eps
        e = state.py + eps * s - self.y_path          # p̄_y - y_path
        vbar_n = state.vn + eps * state.v_theta
        if self.theta_filter is None:
            # "model": differentiate p̄_y through the simplified model on the reduced state.
            e_dot = state.vt * s + vbar_n * c
            vt_dot = mdl.tangential_accel(state.vt, state.vn, state.phi.sum(-1),
                                          mdl.coupling(state.phi, state.v_phi))
            vbar_n_dot = mdl.vbar_n_rate(state.v_theta, vbar_n)
            e_ddot = vt_dot * s + vbar_n_dot * c + state.v_theta * (state.vt * c - vbar_n * s)
            theta_ref, theta_ref_dot, theta_ref_ddot = los_heading(
                e, e_dot, e_ddot, self.scenario.guidance.look_ahead)
            raw = theta_ref
        else:
            raw = -np.arctan(e / self.scenario.guidance.look_ahead)
            if self._first:
                self.theta_filter.reset(raw)
            theta_ref = self.theta_filter.y
            theta_ref_dot = self.theta_filter.y_dot
            theta_ref_ddot = self.theta_filter.accel(raw)
        return raw, theta_ref, theta_ref_dot, theta_ref_ddot, e

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        sc, mdl = self.scenario, self.model
        g = sc.gains
        c, s = np.cos(state.theta), np.sin(state.theta)
        theta_los, theta_ref, theta_ref_dot, theta_ref_ddot, e = self._heading_reference(state, c, s)
        theta_err = state.theta - theta_ref

        S, C = gait_vectors(self.lam, sc.gait.amplitude, self._phases)
        phi_o_cmd, vt_guarded = static_compensator(
            theta_err, theta_ref_dot, theta_ref_ddot, state.vt, S.sum(-1),
            lambda1=mdl.lambda1, lambda2=mdl.lambda2, n_links=mdl.n, k_theta=g.k_theta,
            vt_min=sc.guidance.vt_min)
        flt = self.phi_o_filter
        phi_o, phi_o_dot, phi_o_ddot = flt.y, flt.y_dot, flt.accel(phi_o_cmd)

        px_dot = state.vt * c - state.vn * s
        vt_ref, vt_ref_dot, sync_err = self.formation.reference(state.px, px_dot)

        phi_ref_now = S + phi_o[:, None]
        terms = speed_terms(pt=state.pt, pt_ref=self.pt_ref, vt=state.vt, vn=state.vn,
                            vt_ref=vt_ref, vt_ref_dot=vt_ref_dot, phi_ref=phi_ref_now, C=C,
                            phi_o_dot=phi_o_dot, A_Dbar=self._A_Dbar, m=mdl.m, n_links=mdl.n,
                            c_t=mdl.c_t, c_p=mdl.c_p, k_z0=g.k_z0, k_z1=g.k_z1,
                            delta1_min=sc.filter.delta1_min)
        if self._first:
            self.delta2_filter.reset(terms.delta2)
            self._first = False
        delta2_dot = self.delta2_filter.derivative(terms.delta2)
        u_lam, z2 = compensator_input(terms.z1, terms.delta1, self.lam_dot, terms.delta2,
                                      delta2_dot, g.k_z2)

        refs = gait_reference(S, C, self.lam_dot, u_lam, phi_o, phi_o_dot, phi_o_ddot,
                              flt.jerk(phi_o_ddot))
        signals = {
            "theta_ref": theta_ref, "theta_ref_dot": theta_ref_dot, "theta_los": theta_los,
            "vt_ref": vt_ref, "vt_ref_dot": vt_ref_dot, "pt_ref": self.pt_ref,
            "lambda": self.lam, "lambda_dot": self.lam_dot, "u_lambda": u_lam,
            "phi_o": phi_o, "phi_o_cmd": phi_o_cmd, "delta1": terms.delta1,
            "delta2": terms.delta2, "z1": terms.z1, "z2": z2,
            "vt_guard": vt_guarded, "delta1_guard": terms.guarded,
        }

        # Advance the internal states over one period, inputs held (new arrays: the ones
        # returned in ``signals`` above stay valid).
        dt = self.dt
        self.lam = self.lam + self.lam_dot * dt + 0.5 * u_lam * dt * dt
        self.lam_dot = self.lam_dot + u_lam * dt
        self.pt_ref = self.pt_ref + vt_ref * dt
        flt.advance(phi_o_cmd)
        self.delta2_filter.advance(terms.delta2)
        if self.theta_filter is not None:
            self.theta_filter.advance(theta_los)
        return ControlOutput(JointCommand(*refs, g.k_p, g.k_d), signals)


class OpenLoopGait:
    """The gait (10) at a fixed frequency ω with joint control (12): no heading or speed control.

    λ = ω t and a constant joint offset φ_o [m] (0 by default; a constant φ_o turns the snake,
    which measures a plant's turning gain). Used by ``snake-mj gait`` to measure what a gait
    does on a plant.
    """

    def __init__(self, scenario: Scenario, *, omega: float, phi_o: float = 0.0):
        self.scenario = scenario
        self.omega = float(omega)
        self._phases = gait_phases(scenario.robot.n_links - 1, scenario.gait.phase_shift)
        self._zero = np.zeros(scenario.n_robots)
        self._phi_o = np.full(scenario.n_robots, float(phi_o))

    def reset(self, state: ReducedState) -> None:
        pass

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        sc = self.scenario
        lam = np.full(state.n_robots, self.omega * t)
        lam_dot = np.full(state.n_robots, self.omega)
        S, C = gait_vectors(lam, sc.gait.amplitude, self._phases)
        zero, phi_o = self._zero, self._phi_o
        refs = gait_reference(S, C, lam_dot, zero, phi_o, zero, zero, zero)
        return ControlOutput(JointCommand(*refs, sc.gains.k_p, sc.gains.k_d),
                             {"lambda": lam, "lambda_dot": lam_dot, "phi_o": phi_o})
