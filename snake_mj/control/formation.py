"""Formation control: velocity synchronisation (51) in NOTES.md's corrected form.

    v_t,ref^j = v_d - g( Σ_i γ_ji ((p_x^j - p_x^i) - d_ji) ),   d_ji = D_xj - D_xi
    g(x) = (2a/π) atan(x)

γ_ji are dimensionless weights; the argument of g is the synchronisation error ``sync_err``
[m], and g reads it against a 1 m scale (atan of the number of metres). Each law is one
compiled kernel for robot ``j`` (``*_at``; the robot, then the arrays over all robots, the
parameter set ``p`` last) that the paper controller's per-period kernel calls;
:class:`FormationLaw` holds the linkage and applies them over robots.
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit, params

FormationParams = params("FormationParams", ("v_d", "a"))
"""The parameters (51) reads: v_d [m/s], a [m/s] (any parameter set with them will do)."""


@njit
def g_at(x, a):
    """g(x) = (2a/π) atan(x) [m/s] of (51), x [m] read in metres, a [m/s] its bound."""
    return (2.0 * a / math.pi) * math.atan(x)


@njit
def g_prime_at(x, a):
    """g'(x) = (2a/π) / (1 + x²) [m/s per m]."""
    return (2.0 * a / math.pi) / (1.0 + x * x)


@njit
def sync_error_at(j, px, laplacian, offsets):
    """Σ_i γ_ji ((p_x^j - p_x^i) - d_ji) = (Γ (p_x - D_x))_j [m] for robot ``j``: p_x, D_x
    (R,) [m] every robot's position and desired offset, Γ (R, R) the graph Laplacian of γ."""
    s = 0.0
    for i in range(px.shape[0]):
        s += laplacian[j, i] * (px[i] - offsets[i])
    return s


@njit
def formation_reference_at(j, px, px_dot, laplacian, offsets, p):
    """(v_t,ref, v̇_t,ref, sync_err) of (51) for robot ``j`` [m/s, m/s², m]:

        v_t,ref = v_d - g(s),  v̇_t,ref = -g'(s) ṡ,  s = (Γ (p_x - D_x))_j,  ṡ = (Γ ṗ_x)_j

    (v̇_t,ref differentiates (51) through ṗ_x (R,) [m/s]); ``p.v_d``, ``p.a`` [m/s]."""
    v_d, a = p.v_d, p.a
    s = sync_error_at(j, px, laplacian, offsets)
    s_dot = 0.0
    for i in range(px.shape[0]):
        s_dot += laplacian[j, i] * px_dot[i]
    return v_d - g_at(s, a), -g_prime_at(s, a) * s_dot, s


@njit
def soft_start_at(t, v0, vt_law, vt_law_dot, p):
    """(v_t,ref, v̇_t,ref) [m/s, m/s²] of the soft start (``[startup]``, beyond the paper) at
    time ``t`` [s] since reset, from v_0 [m/s] to (51)'s (v_(51), v̇_(51)):

        v_t,ref  = v_0 + s(u) (v_(51) - v_0),   u = t/T,   for 0 <= t < T
        v̇_t,ref = s(u) v̇_(51) + s'(u) (v_(51) - v_0) / T
        s(u) = (1 - cos πu)/2, s'(u) = (π/2) sin πu  (``p.ramp_cosine`` = 1), or s = u, s' = 1

    and (51) itself, unchanged, for t >= T (T = ``p.ramp_time`` [s]; T = 0: always)."""
    T = p.ramp_time
    if t >= T:
        return vt_law, vt_law_dot
    u = t / T
    if p.ramp_cosine != 0.0:
        s, ds = 0.5 - 0.5 * math.cos(math.pi * u), 0.5 * math.pi * math.sin(math.pi * u)
    else:
        s, ds = u, 1.0
    gap = vt_law - v0
    return v0 + s * gap, s * vt_law_dot + ds * gap / T


@njit
def _sync_error(px, laplacian, offsets):
    out = np.empty(px.shape[0])
    for j in range(px.shape[0]):
        out[j] = sync_error_at(j, px, laplacian, offsets)
    return out


def _flat(x, n: int) -> np.ndarray:
    """``x`` as a contiguous float vector of length ``n`` (else ValueError)."""
    out = np.ascontiguousarray(x, dtype=float).reshape(-1)
    if out.shape[0] != n:
        raise ValueError(f"expected {n} robots, got an array of shape {np.shape(x)}")
    return out


class FormationLaw:
    """(51) for a fixed linkage γ (R, R) and desired offsets D_x (R,) [m]."""

    def __init__(self, gamma, offsets_x, v_d: float, a: float):
        self.gamma = np.asarray(gamma, dtype=float)
        self.offsets = np.ascontiguousarray(offsets_x, dtype=float)
        self.v_d, self.a = float(v_d), float(a)
        self.params = FormationParams(v_d=self.v_d, a=self.a)
        # Γ of (55): the graph Laplacian. Σ_i γ_ji (x_j - x_i) = (Γ x)_j
        self.laplacian = np.ascontiguousarray(np.diag(self.gamma.sum(1)) - self.gamma)
        if self.laplacian.shape != (len(self.offsets),) * 2:
            raise ValueError(f"gamma {self.gamma.shape} and offsets {self.offsets.shape}: "
                             "one row of gamma per robot")

    @classmethod
    def from_scenario(cls, scenario) -> FormationLaw:
        """``[formation]``'s law: its γ, the robots' ``offset_x``, v_d and a."""
        f = scenario.formation
        return cls(f.gamma_matrix(), [rb.offset_x for rb in f.robots], f.v_d, f.a)

    def sync_error(self, px: np.ndarray) -> np.ndarray:
        """Argument of g in (51) for every robot, (R,) [m]: Σ_i γ_ji ((p_x^j - p_x^i) - d_ji)."""
        return _sync_error(_flat(px, len(self.offsets)), self.laplacian, self.offsets)

    def reference(self, px: np.ndarray, px_dot: np.ndarray):
        """(v_t,ref, v̇_t,ref, sync_err), each (R,): :func:`formation_reference_at` per robot."""
        from snake_mj.control.laws import per_robot
        n = len(self.offsets)
        return per_robot(formation_reference_at, np.arange(n), p=self.params,
                         shared=(_flat(px, n), _flat(px_dot, n), self.laplacian, self.offsets))
