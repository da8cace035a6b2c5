"""Formation control: velocity synchronisation (51) in NOTES.md's corrected form.

    v_t,ref^j = v_d - g( Σ_i γ_ji ((p_x^j - p_x^i) - d_ji) ),   d_ji = D_xj - D_xi
    g(x) = (2a/π) atan(x)

γ_ji are dimensionless weights; the argument of g is the synchronisation error ``sync_err``
[m], and g reads it against a 1 m scale (atan of the number of metres). Arrays over robots (R,).
"""

from __future__ import annotations

import numpy as np


class FormationLaw:
    """(51) for a fixed linkage γ (R, R) and desired offsets D_x (R,) [m]."""

    def __init__(self, gamma, offsets_x, v_d: float, a: float):
        self.gamma = np.asarray(gamma, dtype=float)
        self.offsets = np.asarray(offsets_x, dtype=float)
        self.v_d, self.a = float(v_d), float(a)
        # Γ of (55): the graph Laplacian. Σ_i γ_ji (x_j - x_i) = (Γ x)_j
        self.laplacian = np.diag(self.gamma.sum(1)) - self.gamma

    def sync_error(self, px: np.ndarray) -> np.ndarray:
        """Argument of g in (51) for every robot, (R,) [m]: Σ_i γ_ji ((p_x^j - p_x^i) - d_ji)."""
        return self.laplacian @ (px - self.offsets)

    def g(self, x):
        return (2.0 * self.a / np.pi) * np.arctan(x)

    def g_prime(self, x):
        return (2.0 * self.a / np.pi) / (1.0 + x * x)

    def reference(self, px: np.ndarray, px_dot: np.ndarray):
        """(v_t,ref, v̇_t,ref, sync_err), each (R,). v̇_t,ref differentiates (51) through
        ṗ_x (from the reduced state)."""
        s = self.sync_error(px)
        s_dot = self.laplacian @ px_dot
        return self.v_d - self.g(s), -self.g_prime(s) * s_dot, s
