"""Speed control: the backstepping dynamic compensator on the gait frequency, (21)-(35).

λ is driven by λ̈ = u_λ (35) (the text's "u_λ = λ̇" contradicts (32)-(35); NOTES.md).
Each law is one compiled kernel for one robot (``*_at``): its per-robot inputs first, then the
arrays shared by every robot, the parameter set ``p`` last; the paper controller's per-period
kernel calls it robot by robot, :func:`~snake_mj.control.laws.per_robot` over arrays.
"""

from __future__ import annotations

from snake_mj.core.compiled import njit


@njit
def speed_terms_at(pt, pt_ref, vt, vn, vt_ref, vt_ref_dot, phi_ref, C, phi_o_dot, A_Dbar, p):
    """(p̃_t, ṽ_t, z1, δ1, δ2, guarded) of (24), (28)-(30) for one robot:

        p̃_t = p_t - p_t,ref [m],  ṽ_t = v_t - v_t,ref [m/s],  z1 = ṽ_t + k_z0 p̃_t (24) [m/s]
        η  = -(c_p/(N m)) Φ_refᵀ A D̄            (row vector, (N-1,))
        δ1 = η C                                  [m/s² per rad/s]
        δ2 = ( -p̃_t + (c_t/m) v_t,ref - (c_t/m) k_z0 p̃_t - (2c_p/(N m)) v_n ēᵀΦ_ref
               - (η ē) φ̇_o + v̇_t,ref - k_z0 ṽ_t - k_z1 z1 ) / δ1      (30) [rad/s]

    ``phi_ref`` = Φ_ref, ``C`` (15): the robot's (N-1,) rows [m]; v_n [m/s], v̇_t,ref [m/s²],
    φ̇_o [m/s]; ``A_Dbar`` (N-1, N-1); ``p``: m [kg], N = ``n_links``, c_t, c_p [kg/s],
    ``k_z0``, ``k_z1`` [1/s], ``delta1_min``. (The paper's "k_z0 ṗ̃_t" in (29) is k_z0 ṽ_t.)
    Singular case: δ1 → 0. |δ1| is kept at least ``delta1_min`` with its sign (zero counts as
    positive); ``guarded`` reports it.
    """
    m, n_links, c_t, c_p, k_z0, k_z1, delta1_min = (p.m, p.n_links, p.c_t, p.c_p, p.k_z0,
                                                    p.k_z1, p.delta1_min)
    k = phi_ref.shape[0]
    nm = n_links * m
    scale = -(c_p / nm)
    delta1 = eta_sum = phi_sum = 0.0
    for j in range(k):
        acc = 0.0
        for i in range(k):
            acc += phi_ref[i] * A_Dbar[i, j]
        eta = scale * acc                       # η_j = -(c_p/(N m)) (Φ_refᵀ A D̄)_j
        delta1 += eta * C[j]
        eta_sum += eta
        phi_sum += phi_ref[j]
    guarded = abs(delta1) < delta1_min
    if guarded:
        delta1 = -delta1_min if delta1 < 0 else delta1_min
    pt_err = pt - pt_ref
    vt_err = vt - vt_ref
    z1 = vt_err + k_z0 * pt_err
    ct_m = c_t / m
    num = (-pt_err + ct_m * vt_ref - ct_m * k_z0 * pt_err - 2 * c_p / nm * vn * phi_sum
           - eta_sum * phi_o_dot + vt_ref_dot - k_z0 * vt_err - k_z1 * z1)
    return pt_err, vt_err, z1, delta1, num / delta1, guarded


@njit
def compensator_input_at(z1, delta1, lam_dot, delta2, delta2_dot, p):
    """(u_λ, z2) of (35) for one robot [rad/s², rad/s]:

        u_λ = -z1 δ1 + δ̇2 - k_z2 z2,   z2 = λ̇ - δ2

    z1 [m/s] (24), δ1, δ2 [rad/s] (30), λ̇ [rad/s], δ̇2 [rad/s²] (a dirty derivative,
    filters.py); ``p.k_z2`` [1/s]."""
    k_z2 = p.k_z2
    z2 = lam_dot - delta2
    return -z1 * delta1 + delta2_dot - k_z2 * z2, z2
