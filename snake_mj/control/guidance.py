"""Heading control: LOS guidance (14) and the static compensator (17).

Each law is one compiled kernel for one robot (``*_at``): its inputs first, the parameter set
``p`` last (any NamedTuple with the fields it reads, e.g.
:data:`~snake_mj.control.paper.PaperParams`); the paper controller's per-period kernel calls
it robot by robot, and :func:`~snake_mj.control.laws.per_robot` applies it to arrays over
robots. The cross-track error is ``e = p̄_y - y_path`` [m]; headings in radians.
"""

from __future__ import annotations

import math

from snake_mj.core.compiled import njit


@njit
def los_angle_at(e, p):
    """θ_ref = -atan(e/Δ) of (14) [rad]: e [m] the cross-track error, Δ = ``p.look_ahead`` [m]."""
    return -math.atan(e / p.look_ahead)


@njit
def los_heading_at(e, e_dot, e_ddot, p):
    """θ_ref (14) and its first two time derivatives (θ_ref, θ̇_ref, θ̈_ref) [rad, rad/s, rad/s²]
    from e, ė, ë [m, m/s, m/s²], Δ = ``p.look_ahead`` [m]. With q = Δ² + e²:

        θ_ref = -atan(e/Δ),  θ̇_ref = -Δ ė / q,  θ̈_ref = -Δ ë / q + 2 Δ e ė² / q²
    """
    d = p.look_ahead
    q = d * d + e * e
    theta_ref_dot = -d * e_dot / q
    theta_ref_ddot = -d * e_ddot / q + 2.0 * d * e * e_dot * e_dot / (q * q)
    return los_angle_at(e, p), theta_ref_dot, theta_ref_ddot


@njit
def static_compensator_at(theta_err, theta_ref_dot, theta_ref_ddot, vt, S_sum, p):
    """(φ_o, guarded): the joint offset of (17) [m] for one robot.

        φ_o = ( -(λ2/(N-1)) v_t ēᵀS + λ1 θ̇_ref + θ̈_ref - k_θ θ̃ ) / (λ2 v_t)

    θ̃ = ``theta_err`` = θ - θ_ref [rad], θ̇_ref [rad/s], θ̈_ref [rad/s²], v_t [m/s], ēᵀS =
    ``S_sum`` [m] (the gait (15)); ``p``: λ1 = ``lambda1`` [1/s], λ2 = ``lambda2`` [1/(m s)],
    N = ``n_links``, k_θ = ``k_theta`` [1/s²], ``vt_min`` [m/s]. On the constraint manifold it
    turns (15) into (18): θ̃̈ + λ1 θ̃̇ + k_θ θ̃ = 0.

    Singular case: (17) divides by v_t. Below ``vt_min`` (including v_t <= 0, where the gait
    would steer the wrong way) v_t is replaced by ``vt_min`` everywhere in (17), so φ_o stays
    finite and keeps the sign of a forward-moving snake; ``guarded`` says so.
    """
    lambda1, lambda2, n_links, k_theta, vt_min = (p.lambda1, p.lambda2, p.n_links, p.k_theta,
                                                  p.vt_min)
    guarded = vt < vt_min
    v = vt_min if guarded else vt
    phi_o = (-(lambda2 / (n_links - 1)) * v * S_sum + lambda1 * theta_ref_dot + theta_ref_ddot
             - k_theta * theta_err) / (lambda2 * v)
    return phi_o, guarded
