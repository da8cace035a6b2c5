"""Body-shape control: the gait's virtual holonomic constraint (10) and its derivatives.

The joint law (12) that tracks it is part of the command (snake_mj.core.interface).

Pure functions of arrays with a leading robot axis ``R``; joints are indexed i = 1..N-1 as
``[..., i-1]``. Units: φ and α in metres (simplified coordinates), λ in radians.
"""

from __future__ import annotations

import numpy as np


def gait_phases(n_joints: int, delta: float) -> np.ndarray:
    """(N-1,) phases (i-1)·δ of (10) [rad]."""
    return np.arange(n_joints) * delta


def gait_vectors(lam: np.ndarray, alpha: float, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S and C of (15), (21): α sin(λ + (i-1)δ), α cos(λ + (i-1)δ); each (R, N-1) [m]."""
    arg = lam[:, None] + phases[None, :]
    return alpha * np.sin(arg), alpha * np.cos(arg)


def gait_reference(S, C, lam_dot, lam_ddot, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot):
    """φ_ref (10) and its first three time derivatives, each (R, N-1), for λ⃛ = 0 (λ̈ held).

    φ_ref,i   = α sin(λ + (i-1)δ) + φ_o
    φ̇_ref,i  = λ̇ α cos(·) + φ̇_o
    φ̈_ref,i  = λ̈ α cos(·) - λ̇² α sin(·) + φ̈_o
    φ⃛_ref,i  = -3 λ̇ λ̈ α sin(·) - λ̇³ α cos(·) + φ⃛_o
    """
    ld, ldd = lam_dot[:, None], lam_ddot[:, None]
    phi_ref = S + phi_o[:, None]
    phi_dot_ref = ld * C + phi_o_dot[:, None]
    phi_ddot_ref = ldd * C - ld * ld * S + phi_o_ddot[:, None]
    phi_dddot_ref = -3.0 * ld * ldd * S - ld * ld * ld * C + phi_o_dddot[:, None]
    return phi_ref, phi_dot_ref, phi_ddot_ref, phi_dddot_ref
