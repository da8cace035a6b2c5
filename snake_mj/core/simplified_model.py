"""The paper's simplified snake model (eqs 1-9) as NOTES.md writes them.

This module owns the model's constant matrices, the right-hand side of the dynamics and the
p̄ / v̄_n coordinate transformation. It knows nothing of controllers or of MuJoCo; the
controllers use :class:`SimplifiedModel` for its coefficients (model-based control), the
simplified plant integrates :meth:`SimplifiedModel.derivatives`.

Conventions: links are numbered tail (1) to head (N), joint i lies between links i and i+1,
``phi`` is a transversal displacement in metres. Arrays carry a leading robot axis ``R``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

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

    # ---- dynamics -------------------------------------------------------------------------

    def heading_accel(self, v_theta, vt, phi_sum):
        """v̇_θ of (7) [rad/s^2]; ``phi_sum`` is ēᵀφ [m]."""
        return -self.lambda1 * v_theta + self.lambda2 / (self.n - 1) * vt * phi_sum

    def coupling(self, phi, v_phi):
        """φᵀ A D̄ v_φ of (8), (R,) [m^2/s]. phi, v_phi: (R, N-1)."""
        return ((phi @ self.A_Dbar) * v_phi).sum(-1)

    def tangential_accel(self, vt, vn, phi_sum, coupling):
        """v̇_t of (8) [m/s^2] from ēᵀφ and φᵀ A D̄ v_φ (see :meth:`coupling`)."""
        nm = self.n * self.m
        return -self.c_t / self.m * vt + 2 * self.c_p / nm * vn * phi_sum - self.c_p / nm * coupling

    def normal_accel(self, vt, vn, phi_sum):
        """v̇_n before the transformation [m/s^2]: -(c_n/m) v_n + (2 c_p/(N m)) v_t ēᵀφ."""
        return -self.c_n / self.m * vn + 2 * self.c_p / (self.n * self.m) * vt * phi_sum

    def derivatives(self, x: np.ndarray, u_bar: np.ndarray) -> np.ndarray:
        """Time derivative of the packed plant state (see :func:`pack`) under ū.

        x: (R, 2(N-1) + 7) packed state; u_bar: (R, N-1) joint accelerations [m/s^2].
        """
        k = self.n - 1
        phi, v_phi = x[:, :k], x[:, k:2 * k]
        theta, v_theta, vt, vn = x[:, 2 * k], x[:, 2 * k + 1], x[:, 2 * k + 4], x[:, 2 * k + 5]
        phi_sum = phi.sum(-1)
        c, s = np.cos(theta), np.sin(theta)
        return np.concatenate([
            v_phi,                                                   # (1)
            u_bar,                                                   # (6)
            np.stack([
                v_theta,                                             # (2)
                self.heading_accel(v_theta, vt, phi_sum),            # (7)
                vt * c - vn * s,                                     # (4)
                vt * s + vn * c,                                     # (5)
                self.tangential_accel(vt, vn, phi_sum, self.coupling(phi, v_phi)),   # (8)
                self.normal_accel(vt, vn, phi_sum),                  # (9), untransformed v_n
                vt,                                                  # (3)
            ], axis=-1)], axis=-1)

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
