"""Formation control: velocity synchronisation (51) in NOTES.md's corrected form.

    v_t,ref^j = v_d - g( Σ_i γ_ji ((p_x^j - p_x^i) - d_ji) ),   d_ji = D_xj - D_xi
    g(x) = (2a/π) atan(x)

γ_ji are dimensionless weights; the argument of g is the synchronisation error ``sync_err``
[m], and g reads it against a 1 m scale (atan of the number of metres). Each law is a compiled
kernel for one robot (``*_at``) that the paper controller's per-period kernel calls;
:class:`FormationLaw` applies the same kernels to arrays over robots (R,).
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit


@njit
def g_at(x, a):
    """g(x) = (2a/π) atan(x)."""
    return (2.0 * a / math.pi) * math.atan(x)


@njit
def g_prime_at(x, a):
    """g'(x) = (2a/π) / (1 + x²)."""
    return (2.0 * a / math.pi) / (1.0 + x * x)


@njit
def sync_error_at(j, laplacian, offsets, px):
    """Σ_i γ_ji ((p_x^j - p_x^i) - d_ji) = (Γ (p_x - D_x))_j [m] for robot ``j``."""
    s = 0.0
    for i in range(px.shape[0]):
        s += laplacian[j, i] * (px[i] - offsets[i])
    return s


@njit
def formation_reference_at(j, laplacian, offsets, v_d, a, px, px_dot):
    """(v_t,ref, v̇_t,ref, sync_err) of (51) for robot ``j``; v̇_t,ref differentiates (51)
    through ṗ_x."""
    s = sync_error_at(j, laplacian, offsets, px)
    s_dot = 0.0
    for i in range(px.shape[0]):
        s_dot += laplacian[j, i] * px_dot[i]
    return v_d - g_at(s, a), -g_prime_at(s, a) * s_dot, s


@njit
def _reference(laplacian, offsets, v_d, a, px, px_dot):
    n = px.shape[0]
    out = np.empty((3, n))
    for j in range(n):
        out[0, j], out[1, j], out[2, j] = formation_reference_at(j, laplacian, offsets, v_d, a,
                                                                 px, px_dot)
    return out


@njit
def _sync_error(laplacian, offsets, px):
    out = np.empty(px.shape[0])
    for j in range(px.shape[0]):
        out[j] = sync_error_at(j, laplacian, offsets, px)
    return out


@njit
def _g(x, a, derivative):
    out = np.empty(x.shape[0])
    for k in range(x.shape[0]):
        out[k] = g_prime_at(x[k], a) if derivative else g_at(x[k], a)
    return out


def _flat(x, n: int | None = None) -> np.ndarray:
    """``x`` as a contiguous float vector, of length ``n`` when given (else ValueError)."""
    out = np.ascontiguousarray(x, dtype=float).reshape(-1)
    if n is not None and out.shape[0] != n:
        raise ValueError(f"expected {n} robots, got an array of shape {np.shape(x)}")
    return out


class FormationLaw:
    """(51) for a fixed linkage γ (R, R) and desired offsets D_x (R,) [m]."""

    def __init__(self, gamma, offsets_x, v_d: float, a: float):
        self.gamma = np.asarray(gamma, dtype=float)
        self.offsets = np.asarray(offsets_x, dtype=float)
        self.v_d, self.a = float(v_d), float(a)
        # Γ of (55): the graph Laplacian. Σ_i γ_ji (x_j - x_i) = (Γ x)_j
        self.laplacian = np.diag(self.gamma.sum(1)) - self.gamma
        if self.laplacian.shape != (len(self.offsets),) * 2:
            raise ValueError(f"gamma {self.gamma.shape} and offsets {self.offsets.shape}: "
                             "one row of gamma per robot")

    def sync_error(self, px: np.ndarray) -> np.ndarray:
        """Argument of g in (51) for every robot, (R,) [m]: Σ_i γ_ji ((p_x^j - p_x^i) - d_ji)."""
        return _sync_error(self.laplacian, self.offsets, _flat(px, len(self.offsets)))

    def g(self, x):
        x = np.asarray(x, dtype=float)
        return _g(_flat(x), self.a, False).reshape(x.shape)

    def g_prime(self, x):
        x = np.asarray(x, dtype=float)
        return _g(_flat(x), self.a, True).reshape(x.shape)

    def reference(self, px: np.ndarray, px_dot: np.ndarray):
        """(v_t,ref, v̇_t,ref, sync_err), each (R,). v̇_t,ref differentiates (51) through
        ṗ_x (from the reduced state)."""
        n = len(self.offsets)
        out = _reference(self.laplacian, self.offsets, self.v_d, self.a, _flat(px, n),
                         _flat(px_dot, n))
        return out[0], out[1], out[2]
