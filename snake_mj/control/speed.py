"""Speed control: the backstepping dynamic compensator on the gait frequency, (21)-(35).

λ is driven by λ̈ = u_λ (35) (the text's "u_λ = λ̇" contradicts (32)-(35); NOTES.md).
Each law is a compiled kernel for one robot (``*_at``) that the paper controller's per-period
kernel calls; the array functions (leading robot axis ``R``) apply it to every robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snake_mj.core.compiled import njit


@dataclass(frozen=True)
class SpeedTerms:
    """Intermediate quantities of (21)-(35), each (R,)."""

    pt_err: np.ndarray
    """p̃_t = p_t - p_t,ref [m]."""
    vt_err: np.ndarray
    """ṽ_t = v_t - v_t,ref [m/s]."""
    z1: np.ndarray
    """(24) z1 = ṽ_t + k_z0 p̃_t [m/s]."""
    delta1: np.ndarray
    """δ1 = η C [m/s² per rad/s], after the singularity guard."""
    delta2: np.ndarray
    """(30) the virtual control for λ̇ [rad/s]."""
    guarded: np.ndarray
    """bool: |δ1| was below the guard and was replaced."""


@njit
def speed_terms_at(phi_ref, C, A_Dbar, pt, pt_ref, vt, vn, vt_ref, vt_ref_dot, phi_o_dot,
                   m, n_links, c_t, c_p, k_z0, k_z1, delta1_min):
    """(p̃_t, ṽ_t, z1, δ1, δ2, guarded) of (24), (28)-(30) for one robot (:func:`speed_terms`);
    ``phi_ref``, ``C``: that robot's (N-1,) rows."""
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
def compensator_input_at(z1, delta1, lam_dot, delta2, delta2_dot, k_z2):
    """(u_λ, z2) of (35) for one robot (:func:`compensator_input`)."""
    z2 = lam_dot - delta2
    return -z1 * delta1 + delta2_dot - k_z2 * z2, z2


@njit
def _speed_terms(pt, pt_ref, vt, vn, vt_ref, vt_ref_dot, phi_ref, C, phi_o_dot, A_Dbar,
                 m, n_links, c_t, c_p, k_z0, k_z1, delta1_min):
    n = pt.shape[0]
    out = np.empty((5, n))
    guarded = np.empty(n, dtype=np.bool_)
    for r in range(n):
        out[0, r], out[1, r], out[2, r], out[3, r], out[4, r], guarded[r] = speed_terms_at(
            phi_ref[r], C[r], A_Dbar, pt[r], pt_ref[r], vt[r], vn[r], vt_ref[r], vt_ref_dot[r],
            phi_o_dot[r], m, n_links, c_t, c_p, k_z0, k_z1, delta1_min)
    return out, guarded


def _robots(n: int, *xs) -> list[np.ndarray]:
    return [np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,))) for x in xs]


def speed_terms(*, pt, pt_ref, vt, vn, vt_ref, vt_ref_dot, phi_ref, C, phi_o_dot,
                A_Dbar, m: float, n_links: int, c_t: float, c_p: float,
                k_z0: float, k_z1: float, delta1_min: float) -> SpeedTerms:
    """δ1 and δ2 of (28)-(30) (:func:`speed_terms_at` for every robot).

        η  = -(c_p/(N m)) Φ_refᵀ A D̄            (row vector, (R, N-1))
        δ1 = η C
        δ2 = ( -p̃_t + (c_t/m) v_t,ref - (c_t/m) k_z0 p̃_t - (2c_p/(N m)) v_n ēᵀΦ_ref
               - (η ē) φ̇_o + v̇_t,ref - k_z0 ṽ_t - k_z1 z1 ) / δ1

    (the paper's "k_z0 ṗ̃_t" in (29) is k_z0 ṽ_t.) Singular case: δ1 → 0. |δ1| is kept at
    least ``delta1_min`` with its sign (zero counts as positive); ``guarded`` reports it.
    """
    phi_ref = np.ascontiguousarray(phi_ref, dtype=float)
    rows = _robots(phi_ref.shape[0], pt, pt_ref, vt, vn, vt_ref, vt_ref_dot)
    out, guarded = _speed_terms(*rows, phi_ref, np.ascontiguousarray(C, dtype=float),
                                *_robots(phi_ref.shape[0], phi_o_dot),
                                np.ascontiguousarray(A_Dbar, dtype=float), float(m),
                                float(n_links), float(c_t), float(c_p), float(k_z0), float(k_z1),
                                float(delta1_min))
    return SpeedTerms(out[0], out[1], out[2], out[3], out[4], guarded)


@njit
def _compensator_input(z1, delta1, lam_dot, delta2, delta2_dot, k_z2):
    n = z1.shape[0]
    u, z2 = np.empty(n), np.empty(n)
    for r in range(n):
        u[r], z2[r] = compensator_input_at(z1[r], delta1[r], lam_dot[r], delta2[r],
                                           delta2_dot[r], k_z2)
    return u, z2


def compensator_input(z1, delta1, lam_dot, delta2, delta2_dot, k_z2: float):
    """u_λ of (35): -z1 δ1 + δ̇2 - k_z2 z2 with z2 = λ̇ - δ2. Returns (u_λ, z2) [rad/s²],
    each (R,) (:func:`compensator_input_at`)."""
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float).reshape(-1)
                                   for x in (z1, delta1, lam_dot, delta2, delta2_dot)))
    return _compensator_input(*(np.ascontiguousarray(a) for a in arrays), float(k_z2))
