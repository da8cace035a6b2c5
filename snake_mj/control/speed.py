"""Speed control: the backstepping dynamic compensator on the gait frequency, (21)-(35).

λ is driven by λ̈ = u_λ (35) (the text's "u_λ = λ̇" contradicts (32)-(35); NOTES.md).
Pure functions of arrays with a leading robot axis ``R``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


def speed_terms(*, pt, pt_ref, vt, vn, vt_ref, vt_ref_dot, phi_ref, C, phi_o_dot,
                A_Dbar, m: float, n_links: int, c_t: float, c_p: float,
                k_z0: float, k_z1: float, delta1_min: float) -> SpeedTerms:
    """δ1 and δ2 of (28)-(30).

        η  = -(c_p/(N m)) Φ_refᵀ A D̄            (row vector, (R, N-1))
        δ1 = η C
        δ2 = ( -p̃_t + (c_t/m) v_t,ref - (c_t/m) k_z0 p̃_t - (2c_p/(N m)) v_n ēᵀΦ_ref
               - (η ē) φ̇_o + v̇_t,ref - k_z0 ṽ_t - k_z1 z1 ) / δ1

    (the paper's "k_z0 ṗ̃_t" in (29) is k_z0 ṽ_t.) Singular case: δ1 → 0. |δ1| is kept at
    least ``delta1_min`` with its sign (zero counts as positive); ``guarded`` reports it.
    """
    nm = n_links * m
    eta = -(c_p / nm) * (phi_ref @ A_Dbar)
    delta1 = np.einsum("ri,ri->r", eta, C)
    guarded = np.abs(delta1) < delta1_min
    delta1 = np.where(guarded, np.where(delta1 < 0, -delta1_min, delta1_min), delta1)
    pt_err = pt - pt_ref
    vt_err = vt - vt_ref
    z1 = vt_err + k_z0 * pt_err
    ct_m = c_t / m
    num = (-pt_err + ct_m * vt_ref - ct_m * k_z0 * pt_err - 2 * c_p / nm * vn * phi_ref.sum(-1)
           - eta.sum(-1) * phi_o_dot + vt_ref_dot - k_z0 * vt_err - k_z1 * z1)
    return SpeedTerms(pt_err, vt_err, z1, delta1, num / delta1, guarded)


def compensator_input(z1, delta1, lam_dot, delta2, delta2_dot, k_z2: float):
    """u_λ of (35): -z1 δ1 + δ̇2 - k_z2 z2 with z2 = λ̇ - δ2. Returns (u_λ, z2) [rad/s²]."""
    z2 = lam_dot - delta2
    return -z1 * delta1 + delta2_dot - k_z2 * z2, z2
