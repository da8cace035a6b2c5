"""Heading control: LOS guidance (14) and the static compensator (17).

Each law is a compiled scalar kernel (``*_at``, one robot) that the paper controller's
per-period kernel calls; the array functions (leading robot axis ``R``) apply the same
kernels to every robot. The cross-track error is ``e = p̄_y - y_path`` [m]; headings in
radians.
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit


@njit
def los_angle_at(e, look_ahead):
    """θ_ref = -atan(e/Δ) of (14) [rad]."""
    return -math.atan(e / look_ahead)


@njit
def los_heading_at(e, e_dot, e_ddot, look_ahead):
    """θ_ref (14) and its first two time derivatives, with q = Δ² + e²:
    θ̇_ref = -Δ ė / q,  θ̈_ref = -Δ ë / q + 2 Δ e ė² / q²."""
    d = look_ahead
    q = d * d + e * e
    theta_ref_dot = -d * e_dot / q
    theta_ref_ddot = -d * e_ddot / q + 2.0 * d * e * e_dot * e_dot / (q * q)
    return los_angle_at(e, d), theta_ref_dot, theta_ref_ddot


@njit
def static_compensator_at(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum,
                          lambda1, lambda2, n_links, k_theta, vt_min):
    """(φ_o, guarded) of (17) for one robot; see :func:`static_compensator`."""
    guarded = vt < vt_min
    v = vt_min if guarded else vt
    phi_o = (-(lambda2 / (n_links - 1)) * v * S_sum + lambda1 * theta_ref_dot + theta_ref_ddot
             - k_theta * theta_err) / (lambda2 * v)
    return phi_o, guarded


@njit
def _los_heading(e, e_dot, e_ddot, look_ahead):
    n = e.shape[0]
    th, thd, thdd = np.empty(n), np.empty(n), np.empty(n)
    for r in range(n):
        th[r], thd[r], thdd[r] = los_heading_at(e[r], e_dot[r], e_ddot[r], look_ahead)
    return th, thd, thdd


@njit
def _static_compensator(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum,
                        lambda1, lambda2, n_links, k_theta, vt_min):
    n = vt.shape[0]
    phi_o, guarded = np.empty(n), np.empty(n, dtype=np.bool_)
    for r in range(n):
        phi_o[r], guarded[r] = static_compensator_at(
            theta_err[r], theta_ref_dot[r], theta_ref_ddot[r], vt[r], S_sum[r],
            lambda1, lambda2, n_links, k_theta, vt_min)
    return phi_o, guarded


def _robots(*xs) -> list[np.ndarray]:
    """The arrays ``xs`` broadcast to one (R,) shape, contiguous floats (a mismatch raises)."""
    return [np.ascontiguousarray(a) for a in np.broadcast_arrays(
        *(np.asarray(x, dtype=float).reshape(-1) for x in xs))]


def los_heading(e, e_dot, e_ddot, look_ahead: float):
    """θ_ref = -atan(e/Δ) (14) and its first two time derivatives (:func:`los_heading_at`).

    With q = Δ² + e²:  θ̇_ref = -Δ ė / q,  θ̈_ref = -Δ ë / q + 2 Δ e ė² / q².
    Returns (θ_ref, θ̇_ref, θ̈_ref), each (R,) [rad, rad/s, rad/s²].
    """
    return _los_heading(*_robots(e, e_dot, e_ddot), float(look_ahead))


def static_compensator(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum, *,
                       lambda1: float, lambda2: float, n_links: int, k_theta: float,
                       vt_min: float):
    """Joint offset φ_o of (17) [m], each (R,) (:func:`static_compensator_at`).

        φ_o = ( -(λ2/(N-1)) v_t ēᵀS + λ1 θ̇_ref + θ̈_ref - k_θ θ̃ ) / (λ2 v_t)

    On the constraint manifold it turns (15) into (18): θ̃̈ + λ1 θ̃̇ + k_θ θ̃ = 0.

    Singular case: (17) divides by v_t. Below ``vt_min`` (including v_t <= 0, where the
    gait would steer the wrong way) v_t is replaced by ``vt_min`` everywhere in (17), so φ_o
    stays finite and keeps the sign of a forward-moving snake. Returns (φ_o, guarded) where
    ``guarded`` is a boolean (R,) telling when the guard was active.
    """
    return _static_compensator(*_robots(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum),
                               float(lambda1), float(lambda2), float(n_links), float(k_theta),
                               float(vt_min))
