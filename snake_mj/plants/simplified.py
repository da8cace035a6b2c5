"""The simplified plant: the paper's model (1)-(9) advanced over each control period.

Within a period the joints obey (6) under the joint law (12), evaluated on the command's
reference φ_ref(τ) (see :class:`~snake_mj.core.interface.JointCommand`). The joint error
φ̃ = φ - φ_ref(τ) then satisfies the linear equation (13) exactly, so the joint states are
advanced in closed form (the 2x2 matrix exponential of (13)). The remaining states
(θ, v_θ, p_x, p_y, v_t, v_n, p_t), which see the joints only through ēᵀφ and φᵀA D̄ v_φ, are
integrated with RK4 (or Euler) using the joint states at the stage times, in
``simulation.substeps`` RK4 steps per control period (1 by default).

``simulation.integrator = "euler"`` integrates the whole packed state of
:func:`snake_mj.core.simplified_model.pack` with one explicit Euler step of :meth:`SimplifiedModel.derivatives`
(for comparison; it is first-order accurate).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from snake_mj.core.config import Scenario
from snake_mj.core.simplified_model import SimplifiedModel, pack
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.plants.base import PlantDiverged


@lru_cache(maxsize=64)
def _period_tables(k_p: float, k_d: float, dt: float, substeps: int = 1):
    """RK4 stage times τ = h/2, h, 3h/2, ..., dt (h = dt / substeps) as (2 substeps, 1, 1)
    arrays: τ, τ²/2, τ³/6 and the entries of exp(A τ) for (13) written as
    d/dt (φ̃, φ̃̇) = A (φ̃, φ̃̇), A = [[0, 1], [-k_p, -k_d]]."""
    taus = np.arange(1, 2 * substeps + 1) * (0.5 * dt / substeps)
    props = np.stack([expm(np.array([[0.0, 1.0], [-k_p, -k_d]]) * tau) for tau in taus])
    col = lambda v: np.asarray(v, dtype=float).reshape(-1, 1, 1)  # noqa: E731
    return (col(taus), col(taus**2 / 2), col(taus**3 / 6),
            col(props[:, 0, 0]), col(props[:, 0, 1]), col(props[:, 1, 0]), col(props[:, 1, 1]))


class SimplifiedPlant:
    """``R`` robots of the simplified model; the state is ``x``, (R, 2(N-1) + 7), packed."""

    name = "simplified"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.model = SimplifiedModel.from_config(scenario.robot)
        self._k = scenario.robot.n_links - 1
        self._rk4 = scenario.simulation.integrator == "rk4"
        self._substeps = scenario.simulation.substeps
        self.time = 0.0
        self.x = self._initial()

    def _initial(self) -> np.ndarray:
        robots = self.scenario.formation.robots
        r, k = len(robots), self._k
        z = np.zeros(r)
        return pack(np.zeros((r, k)), np.zeros((r, k)),
                    np.array([np.radians(rb.theta0_deg) for rb in robots]), z,
                    np.array([rb.x0 for rb in robots]), np.array([rb.y0 for rb in robots]),
                    np.array([rb.vt0 for rb in robots]), z.copy(), z.copy())

    def reset(self) -> ReducedState:
        self.time = 0.0
        self.x = self._initial()
        return self.state()

    def state(self) -> ReducedState:
        x, k = self.x, self._k
        return ReducedState(phi=x[:, :k], v_phi=x[:, k:2 * k], theta=x[:, 2 * k],
                            v_theta=x[:, 2 * k + 1], px=x[:, 2 * k + 2], py=x[:, 2 * k + 3],
                            vt=x[:, 2 * k + 4], vn=x[:, 2 * k + 5], pt=x[:, 2 * k + 6])

    def _joints_ahead(self, command: JointCommand, phi0: np.ndarray, v_phi0: np.ndarray, dt: float):
        """Joint states (φ, v_φ), each (2 substeps, R, N-1), at the RK4 stage times of
        :func:`_period_tables`: the command's reference φ_ref(τ) plus the error of (13)
        propagated from (phi0, v_phi0)."""
        t1, t2, t3, p00, p01, p10, p11 = _period_tables(command.k_p, command.k_d, dt,
                                                        self._substeps)
        r, rd, a, j = command.phi_ref, command.phi_dot_ref, command.phi_ddot_ref, command.phi_dddot_ref
        e0, ed0 = phi0 - r, v_phi0 - rd
        phi = r + t1 * rd + t2 * a + t3 * j + p00 * e0 + p01 * ed0
        v_phi = rd + t1 * a + t2 * j + p10 * e0 + p11 * ed0
        return phi, v_phi

    def _body_rk4(self, y: np.ndarray, sigma, kappa, dt: float) -> np.ndarray:
        """One RK4 step of y = (θ, v_θ, p_x, p_y, v_t, v_n, p_t), (R, 7), under eqs (2), (7),
        (4), (5), (8), (9), (3), given ēᵀφ (``sigma``) and φᵀA D̄ v_φ (``kappa``) at the stage
        times 0, dt/2, dt, each (3, R).

        The body is 7 scalars per robot: plain floats avoid numpy's per-call overhead, which
        dominates at this size (this loop is the simplified plant's hot path).
        """
        m = self.model
        l1, l2 = m.lambda1, m.lambda2 / (m.n - 1)
        ctm, cnm, b, cc = m.c_t / m.m, m.c_n / m.m, 2 * m.c_p / (m.n * m.m), m.c_p / (m.n * m.m)
        cos, sin = math.cos, math.sin

        def rate(th, vth, vt, vn, sg, kp):
            c, s = cos(th), sin(th)
            return (vth, l2 * vt * sg - l1 * vth, vt * c - vn * s, vt * s + vn * c,
                    b * vn * sg - ctm * vt - cc * kp, b * vt * sg - cnm * vn, vt)

        out = []
        h = 0.5 * dt
        for r, (th, vth, px, py, vt, vn, pt) in enumerate(y.tolist()):
            s0, sh, s1 = sigma[0][r], sigma[1][r], sigma[2][r]
            k0, kh, k1_ = kappa[0][r], kappa[1][r], kappa[2][r]
            a = rate(th, vth, vt, vn, s0, k0)
            b_ = rate(th + h * a[0], vth + h * a[1], vt + h * a[4], vn + h * a[5], sh, kh)
            c_ = rate(th + h * b_[0], vth + h * b_[1], vt + h * b_[4], vn + h * b_[5], sh, kh)
            d = rate(th + dt * c_[0], vth + dt * c_[1], vt + dt * c_[4], vn + dt * c_[5], s1, k1_)
            y0 = (th, vth, px, py, vt, vn, pt)
            out.append([y0[i] + dt / 6.0 * (a[i] + 2.0 * (b_[i] + c_[i]) + d[i]) for i in range(7)])
        return np.array(out)

    def step(self, command: JointCommand, dt: float) -> None:
        x, k = self.x, self._k
        if not self._rk4:
            u = command.accel(0.0, x[:, :k], x[:, k:2 * k])
            x = x + dt * self.model.derivatives(x, u)
        else:
            phi0, v_phi0 = x[:, :k], x[:, k:2 * k]
            phi, v_phi = self._joints_ahead(command, phi0, v_phi0, dt)
            sigma = np.array([phi0.sum(-1), *phi.sum(-1)]).tolist()
            kappa = np.array([self.model.coupling(phi0, v_phi0),
                              *self.model.coupling(phi, v_phi)]).tolist()
            y, n = x[:, 2 * k:], self._substeps
            try:
                for i in range(0, 2 * n, 2):
                    y = self._body_rk4(y, sigma[i:i + 3], kappa[i:i + 3], dt / n)
            except (ValueError, OverflowError) as exc:  # math.sin of inf, float overflow
                raise PlantDiverged(self.time + dt, "simplified state", f"overflow ({exc})") from None
            x = np.concatenate([phi[-1], v_phi[-1], y], axis=-1)
        self.time += dt
        if not np.isfinite(x).all():
            raise PlantDiverged(self.time, "simplified state", "non-finite value after the step")
        self.x = x

    def close(self) -> None:
        pass
