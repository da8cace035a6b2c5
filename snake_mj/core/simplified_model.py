"""The paper's simplified snake model (eqs 1-9) as NOTES.md writes them.

This module owns the model's constant matrices, the right-hand side of the dynamics and the
p̄ / v̄_n coordinate transformation. It knows nothing of controllers or of MuJoCo; the
controllers use :class:`SimplifiedModel` for its coefficients (model-based control), the
simplified plant integrates its equations.

The equations (2)-(9) are written once, as compiled kernels (:mod:`snake_mj.core.compiled`)
at the end of this module: :func:`body_rates` per robot over scalars, :func:`heading_accel`,
:func:`tangential_accel`, :func:`normal_accel` over scalars or arrays, :func:`coupling_row`
for φᵀ A D̄ v_φ. The :class:`SimplifiedModel` methods call them on arrays; the simplified
plant's per-period kernel calls them on scalars, so the tests of the methods test the plant's
equations.

Conventions: links are numbered tail (1) to head (N), joint i lies between links i and i+1,
``phi`` is a transversal displacement in metres. Arrays carry a leading robot axis ``R``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.core.config import RobotConfig


def addition_matrix(n_links: int) -> np.ndarray:
    """A ∈ R^{(N-1)xN}: A[i,i] = A[i,i+1] = 1."""
    a = np.zeros((n_links - 1, n_links))
    idx = np.arange(n_links - 1)
    a[idx, idx] = 1.0
    a[idx, idx + 1] = 1.0
    return a


def difference_matrix(n_links: int) -> np.ndarray:
    """D ∈ R^{(N-1)xN}: D[i,i] = 1, D[i,i+1] = -1."""
    d = np.zeros((n_links - 1, n_links))
    idx = np.arange(n_links - 1)
    d[idx, idx] = 1.0
    d[idx, idx + 1] = -1.0
    return d


def gait_phases(n_joints: int, delta: float) -> np.ndarray:
    """(N-1,) phases (i-1)·δ of the gait (10) [rad]."""
    return np.arange(n_joints) * delta


def wave_features(phases: np.ndarray) -> np.ndarray:
    """F, (2, N-1): F @ φ = (f_sin, f_cos) [m], the sine and cosine amplitudes of the joint wave
    φ with phases ``phases`` (the gait's (i-1)δ): w = (2/(N-1)) Σ_i φ_i (e^{-iϕ_i} - mean_j
    e^{-iϕ_j}), f_sin = Re w, f_cos = -Im w. φ_o always drops out; for the gait (10) over
    whole waves ((N-1)δ a multiple of 2π), f = (α sin λ, α cos λ); otherwise they are the
    same linear readout of φ. The heading sway of the simplified plant (``robot.sway_sin``,
    ``robot.sway_cos``) and its fit (snake_mj.analysis.sway) both read φ through F."""
    phases = np.asarray(phases, dtype=float)
    e = np.exp(-1j * phases)
    e = (e - e.mean()) * (2.0 / len(phases))
    return np.stack([e.real, -e.imag])


def sway_weights(phases: np.ndarray, sway_sin: float, sway_cos: float) -> np.ndarray:
    """k, (N-1,) [rad/m]: the heading sway k·φ of ``robot.sway_sin``, ``robot.sway_cos``
    (:func:`wave_features`)."""
    f = wave_features(phases)
    return np.ascontiguousarray(sway_sin * f[0] + sway_cos * f[1])


@dataclass(frozen=True)
class SimplifiedModel:
    """Coefficients of the simplified model for one robot type.

    Attributes (derived from :class:`RobotConfig`):
      n: number of links N.
      m: link mass [kg]; c_t, c_n: friction [kg/s]; lambda1 [1/s], lambda2 [1/(m s)].
      c_p: (c_n - c_t) / (2 l) [kg/(m s)].
      eps: ε = -2 (N-1) c_p / (N m λ2) [m], the p̄ / v̄_n offset.
      X: ε (c_n/m - λ1) [m/s], Y: c_n/m [1/s], the coefficients of (9).
      A_Dbar: (N-1, N-1) product A D̄ with D̄ = Dᵀ (D Dᵀ)⁻¹.
    """

    n: int
    l: float
    m: float
    c_t: float
    c_n: float
    lambda1: float
    lambda2: float

    @classmethod
    def from_config(cls, robot: RobotConfig) -> "SimplifiedModel":
        return cls(robot.n_links, robot.link_length, robot.link_mass, robot.c_t, robot.c_n,
                   robot.lambda1, robot.lambda2)

    @cached_property
    def c_p(self) -> float:
        return (self.c_n - self.c_t) / (2.0 * self.l)

    @cached_property
    def eps(self) -> float:
        return -2.0 * (self.n - 1) * self.c_p / (self.n * self.m * self.lambda2)

    @cached_property
    def X(self) -> float:
        return self.eps * (self.c_n / self.m - self.lambda1)

    @cached_property
    def Y(self) -> float:
        return self.c_n / self.m

    @cached_property
    def A_Dbar(self) -> np.ndarray:
        d = difference_matrix(self.n)
        dbar = d.T @ np.linalg.inv(d @ d.T)
        return addition_matrix(self.n) @ dbar

    @cached_property
    def coefficients(self) -> np.ndarray:
        """The rate coefficients of (7)-(9) that the kernels read, (6,):
        λ1, λ2/(N-1), c_t/m, c_n/m, 2 c_p/(N m), c_p/(N m)."""
        nm = self.n * self.m
        return np.array([self.lambda1, self.lambda2 / (self.n - 1), self.c_t / self.m,
                         self.c_n / self.m, 2 * self.c_p / nm, self.c_p / nm])

    # ---- dynamics (the compiled kernels below; one implementation) ------------------------

    def heading_accel(self, v_theta, vt, phi_sum):
        """v̇_θ of (7) [rad/s^2]; ``phi_sum`` is ēᵀφ [m]."""
        return heading_accel(v_theta, vt, phi_sum, self.coefficients)

    def coupling(self, phi, v_phi):
        """φᵀ A D̄ v_φ of (8), (R,) [m^2/s]. phi, v_phi: (..., N-1)."""
        phi, v_phi = np.asarray(phi, dtype=float), np.asarray(v_phi, dtype=float)
        k = self.n - 1
        if phi.shape != v_phi.shape or phi.shape[-1:] != (k,):
            raise ValueError(f"coupling: phi {phi.shape} and v_phi {v_phi.shape}, expected (..., {k})")
        return coupling_rows(phi.reshape(-1, k), v_phi.reshape(-1, k), self.A_Dbar).reshape(phi.shape[:-1])

    def tangential_accel(self, vt, vn, phi_sum, coupling):
        """v̇_t of (8) [m/s^2] from ēᵀφ and φᵀ A D̄ v_φ (see :meth:`coupling`)."""
        return tangential_accel(vt, vn, phi_sum, coupling, self.coefficients)

    def normal_accel(self, vt, vn, phi_sum):
        """v̇_n before the transformation [m/s^2]: -(c_n/m) v_n + (2 c_p/(N m)) v_t ēᵀφ."""
        return normal_accel(vt, vn, phi_sum, self.coefficients)

    def derivatives(self, x: np.ndarray, u_bar: np.ndarray) -> np.ndarray:
        """Time derivative of the packed plant state (see :func:`pack`) under ū.

        x: (R, 2(N-1) + 7) packed state; u_bar: (R, N-1) joint accelerations [m/s^2].
        """
        x, u_bar = np.asarray(x, dtype=float), np.asarray(u_bar, dtype=float)
        k = self.n - 1
        if x.ndim != 2 or x.shape[1] != 2 * k + 7 or u_bar.shape != (x.shape[0], k):
            raise ValueError(f"derivatives: x {x.shape}, u_bar {u_bar.shape}, expected "
                             f"(R, {2 * k + 7}) and (R, {k})")
        return derivatives(x, u_bar, self.coefficients, self.A_Dbar)

    # ---- the p̄ / v̄_n transformation -------------------------------------------------------

    def transformed(self, theta, px, py, vn, v_theta):
        """(p̄_x, p̄_y, v̄_n): p̄_x = p_x + ε(cos θ - 1), p̄_y = p_y + ε sin θ, v̄_n = v_n + ε v_θ."""
        eps = self.eps
        return px + eps * (np.cos(theta) - 1.0), py + eps * np.sin(theta), vn + eps * v_theta

    def pbar_y_rate(self, theta, vt, vbar_n):
        """d p̄_y/dt = v_t sin θ + v̄_n cos θ [m/s] (38)."""
        return vt * np.sin(theta) + vbar_n * np.cos(theta)

    def vbar_n_rate(self, v_theta, vbar_n):
        """d v̄_n/dt = X v_θ - Y v̄_n [m/s^2], (9) in transformed coordinates: no φ coupling."""
        return self.X * v_theta - self.Y * vbar_n


def pack(phi, v_phi, theta, v_theta, px, py, vt, vn, pt) -> np.ndarray:
    """Pack plant states into (R, 2(N-1) + 7): [φ, v_φ, θ, v_θ, p_x, p_y, v_t, v_n, p_t]."""
    return np.concatenate([np.atleast_2d(phi), np.atleast_2d(v_phi),
                           np.stack([theta, v_theta, px, py, vt, vn, pt], axis=-1)], axis=-1)


# ---- the model's equations, compiled (snake_mj.core.compiled) --------------------------------
# Written once over scalars or arrays: the methods above call them on arrays, the simplified
# plant's per-period kernel (snake_mj.plants.simplified) on scalars. ``coef`` is
# SimplifiedModel.coefficients.


@njit
def heading_accel(vth, vt, sg, coef):
    """v̇_θ of (7): (λ2/(N-1)) v_t ēᵀφ - λ1 v_θ; ``sg`` = ēᵀφ."""
    l1, l2 = coef[0], coef[1]
    return l2 * vt * sg - l1 * vth


@njit
def tangential_accel(vt, vn, sg, coupling, coef):
    """v̇_t of (8): (2 c_p/(N m)) v_n ēᵀφ - (c_t/m) v_t - (c_p/(N m)) φᵀ A D̄ v_φ
    (``coupling`` = φᵀ A D̄ v_φ [m^2/s], :func:`coupling_row`)."""
    ctm, b, cc = coef[2], coef[4], coef[5]
    return b * vn * sg - ctm * vt - cc * coupling


@njit
def normal_accel(vt, vn, sg, coef):
    """v̇_n of (9) before the transformation: (2 c_p/(N m)) v_t ēᵀφ - (c_n/m) v_n."""
    cnm, b = coef[3], coef[4]
    return b * vt * sg - cnm * vn


@njit
def body_rates(th, vth, vt, vn, sg, coupling, coef):
    """Rates of (θ, v_θ, p_x, p_y, v_t, v_n, p_t), eqs (2), (7), (4), (5), (8), (9), (3), of
    one robot (scalars) given ēᵀφ (``sg``) and φᵀ A D̄ v_φ (``coupling``)."""
    if math.isinf(th):  # as numba's cos(inf); Python's math.cos would raise
        c = s = math.nan
    else:
        c, s = math.cos(th), math.sin(th)
    return (vth, heading_accel(vth, vt, sg, coef), vt * c - vn * s, vt * s + vn * c,
            tangential_accel(vt, vn, sg, coupling, coef), normal_accel(vt, vn, sg, coef), vt)


@njit
def coupling_row(phi, v_phi, a_dbar):
    """φᵀ A D̄ v_φ of one robot; phi, v_phi: (N-1,), a_dbar: (N-1, N-1)."""
    k = phi.shape[0]
    acc = 0.0
    for j in range(k):
        w = 0.0
        for i in range(k):
            w += phi[i] * a_dbar[i, j]
        acc += w * v_phi[j]
    return acc


@njit
def coupling_rows(phi, v_phi, a_dbar):
    """φᵀ A D̄ v_φ per row of phi, v_phi (R, N-1): (R,)."""
    out = np.empty(phi.shape[0])
    for r in range(phi.shape[0]):
        out[r] = coupling_row(phi[r], v_phi[r], a_dbar)
    return out


@njit
def derivatives(x, u_bar, coef, a_dbar):
    """Rate of the packed state x (R, 2(N-1) + 7) under ū (R, N-1): (1), (6) and
    :func:`body_rates`. The simplified plant integrates it (Euler; RK4 for a command evaluated
    literally) with ū from the command's joint law (12)."""
    r_, w = x.shape
    k = (w - 7) // 2
    out = np.empty((r_, w))
    for r in range(r_):
        sg = 0.0
        for i in range(k):
            out[r, i] = x[r, k + i]                                  # (1)
            out[r, k + i] = u_bar[r, i]                              # (6)
            sg += x[r, i]
        coupling = coupling_row(x[r, :k], x[r, k:2 * k], a_dbar)
        th, vth, vt, vn = x[r, 2 * k], x[r, 2 * k + 1], x[r, 2 * k + 4], x[r, 2 * k + 5]
        rates = body_rates(th, vth, vt, vn, sg, coupling, coef)
        for i in range(7):
            out[r, 2 * k + i] = rates[i]
    return out
