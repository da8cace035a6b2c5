"""Body-shape control: the gait's virtual holonomic constraint (10) and its derivatives.

The joint law (12) that tracks it is part of the command (snake_mj.core.interface).

Each law is a compiled scalar kernel (``*_at``, one joint of one robot) that the paper
controller's per-period kernel calls; the array functions (leading robot axis ``R``) apply the
same kernels to every element. Joints are indexed i = 1..N-1 as ``[..., i-1]``. Units: φ and α
in metres (simplified coordinates), λ in radians.
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.core.simplified_model import gait_phases


def scenario_phases(scenario) -> np.ndarray:
    """The scenario's (N-1,) gait phases (``robot.n_links``, ``gait.phase_shift``), contiguous."""
    return np.ascontiguousarray(
        gait_phases(scenario.robot.n_links - 1, scenario.gait.phase_shift), dtype=float)


@njit
def gait_vectors_at(lam, alpha, phase):
    """(S_i, C_i) of (15), (21): α sin(λ + (i-1)δ), α cos(λ + (i-1)δ) [m], ``phase`` = (i-1)δ."""
    arg = lam + phase
    return alpha * math.sin(arg), alpha * math.cos(arg)


@njit
def gait_reference_at(s, c, lam_dot, lam_ddot, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot):
    """φ_ref,i (10) and its first three time derivatives for λ⃛ = 0 (λ̈ held), from
    s = α sin(λ + (i-1)δ) and c = α cos(λ + (i-1)δ):

    φ_ref,i   = α sin(·) + φ_o
    φ̇_ref,i  = λ̇ α cos(·) + φ̇_o
    φ̈_ref,i  = λ̈ α cos(·) - λ̇² α sin(·) + φ̈_o
    φ⃛_ref,i  = -3 λ̇ λ̈ α sin(·) - λ̇³ α cos(·) + φ⃛_o
    """
    ld, ldd = lam_dot, lam_ddot
    return (s + phi_o,
            ld * c + phi_o_dot,
            ldd * c - ld * ld * s + phi_o_ddot,
            -3.0 * ld * ldd * s - ld * ld * ld * c + phi_o_dddot)


@njit
def _gait_vectors(lam, alpha, phases):
    n, k = lam.shape[0], phases.shape[0]
    S, C = np.empty((n, k)), np.empty((n, k))
    for r in range(n):
        for i in range(k):
            S[r, i], C[r, i] = gait_vectors_at(lam[r], alpha[r], phases[i])
    return S, C


@njit
def _gait_reference(S, C, lam_dot, lam_ddot, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot):
    n, k = S.shape
    out = np.empty((4, n, k))
    for r in range(n):
        for i in range(k):
            out[0, r, i], out[1, r, i], out[2, r, i], out[3, r, i] = gait_reference_at(
                S[r, i], C[r, i], lam_dot[r], lam_ddot[r], phi_o[r], phi_o_dot[r],
                phi_o_ddot[r], phi_o_dddot[r])
    return out[0], out[1], out[2], out[3]


@njit
def gait_ramp_reference(lam, alpha, phases, lam_dot, lam_dot_end, phi_o, phi_o_end, dt):
    """The gait (10) over one period of ``dt`` [s] in which λ̇ and φ_o ramp linearly from
    (``lam_dot``, ``phi_o``) to (``lam_dot_end``, ``phi_o_end``) (R,): λ̈ = Δλ̇ / dt and
    φ̇_o = Δφ_o / dt held, φ̈_o = φ⃛_o = 0. Returns (refs, λ̈): refs (4, R, N-1) φ_ref and its
    three derivatives at the period's start (:func:`gait_vectors_at`,
    :func:`gait_reference_at` at λ = ``lam``), λ̈ (R,) [rad/s²]. One call per period of
    :class:`snake_mj.envs.physics.SnakePhysics`; the same numbers as :func:`gait_vectors`
    then :func:`gait_reference`."""
    n, k = lam.shape[0], phases.shape[0]
    out = np.empty((4, n, k))
    lam_ddot = np.empty(n)
    for r in range(n):
        ldd = (lam_dot_end[r] - lam_dot[r]) / dt
        pod = (phi_o_end[r] - phi_o[r]) / dt
        lam_ddot[r] = ldd
        for i in range(k):
            s, c = gait_vectors_at(lam[r], alpha[r], phases[i])
            out[0, r, i], out[1, r, i], out[2, r, i], out[3, r, i] = gait_reference_at(
                s, c, lam_dot[r], ldd, phi_o[r], pod, 0.0, 0.0)
    return out, lam_ddot


def _row(n: int, x) -> np.ndarray:
    """``x`` as a contiguous float (n,) array (broadcast; a wrong length raises); one that is
    already such an array is passed as it is (the per-period path: no copy)."""
    if (type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,)
            and x.flags.c_contiguous):
        return x
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))


def _rows(n: int, *xs) -> list[np.ndarray]:
    """Each of ``xs`` as :func:`_row` makes it."""
    return [_row(n, x) for x in xs]


def gait_vectors(lam, alpha, phases):
    """S and C of (15), (21) (:func:`gait_vectors_at`), each (R, N-1) [m]; ``lam`` (R,),
    ``alpha`` [m] a number (every robot) or (R,) (one per robot)."""
    lam, phases = np.asarray(lam, dtype=float), np.asarray(phases, dtype=float)
    return _gait_vectors(*_rows(lam.size, lam, alpha), *_rows(phases.size, phases))


def gait_reference(S, C, lam_dot, lam_ddot, phi_o, phi_o_dot, phi_o_ddot, phi_o_dddot):
    """φ_ref (10) and its first three time derivatives (:func:`gait_reference_at`), each
    (R, N-1); S, C (R, N-1), the others (R,)."""
    if not (type(S) is np.ndarray and type(C) is np.ndarray and S.shape == C.shape
            and S.dtype == C.dtype == np.float64 and S.flags.c_contiguous and C.flags.c_contiguous):
        S, C = (np.ascontiguousarray(a) for a in np.broadcast_arrays(np.asarray(S, dtype=float),
                                                                     np.asarray(C, dtype=float)))
    return _gait_reference(S, C, *_rows(S.shape[0], lam_dot, lam_ddot, phi_o, phi_o_dot,
                                        phi_o_ddot, phi_o_dddot))
