"""Heading control: LOS guidance (14) and the static compensator (17).

Pure functions of arrays with a leading robot axis ``R``. The cross-track error is
``e = p̄_y - y_path`` [m]; headings in radians.
"""

from __future__ import annotations

import numpy as np


def los_heading(e, e_dot, e_ddot, look_ahead: float):
    """θ_ref = -atan(e/Δ) (14) and its first two time derivatives.

    With q = Δ² + e²:  θ̇_ref = -Δ ė / q,  θ̈_ref = -Δ ë / q + 2 Δ e ė² / q².
    Returns (θ_ref, θ̇_ref, θ̈_ref), each (R,) [rad, rad/s, rad/s²].
    """
    d = look_ahead
    q = d * d + e * e
    theta_ref = -np.arctan(e / d)
    theta_ref_dot = -d * e_dot / q
    theta_ref_ddot = -d * e_ddot / q + 2.0 * d * e * e_dot * e_dot / (q * q)
    return theta_ref, theta_ref_dot, theta_ref_ddot


def static_compensator(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum, *,
                       lambda1: float, lambda2: float, n_links: int, k_theta: float,
                       vt_min: float):
    """Joint offset φ_o of (17) [m], each (R,).

        φ_o = ( -(λ2/(N-1)) v_t ēᵀS + λ1 θ̇_ref + θ̈_ref - k_θ θ̃ ) / (λ2 v_t)

    On the constraint manifold it turns (15) into (18): θ̃̈ + λ1 θ̃̇ + k_θ θ̃ = 0.

    Singular case: (17) divides by v_t. Below ``vt_min`` (including v_t <= 0, where the
    gait would steer the wrong way) v_t is replaced by ``vt_min`` everywhere in (17), so φ_o
    stays finite and keeps the sign of a forward-moving snake. Returns (φ_o, guarded) where
    ``guarded`` is a boolean (R,) telling when the guard was active.
    """
    guarded = vt < vt_min
    v = np.where(guarded, vt_min, vt)
    phi_o = (-(lambda2 / (n_links - 1)) * v * S_sum + lambda1 * theta_ref_dot + theta_ref_ddot
             - k_theta * theta_err) / (lambda2 * v)
    return phi_o, guarded
