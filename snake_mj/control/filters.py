"""Linear filters with exact zero-order-hold discretisation.

The controller is evaluated every control period ``dt`` and its inputs held in between, on
both plants. Its internal linear states therefore advance exactly over ``dt`` (matrix
exponential of the continuous system), so the result does not depend on an integrator choice.

The second-order reference model, the paper's (19) (for φ_o, Remark 2, and optionally θ_ref):

    Ω̇ = [[0, 1], [-ω_n², -2ψω_n]] Ω + [0, ω_n²]ᵀ r,   Ω = (y, ẏ)

a smooth version of the input r and its derivative (ω_n [rad/s], ψ the damping [-]). The
dirty derivative of δ2 in (35): ẋ ≈ (x - x_f)/τ with the lag ẋ_f = (x - x_f)/τ (the paper
does not say how to obtain δ̇2; docs/scenarios.md, ``filter.delta2_tau``).

Each is a compiled kernel for one robot (``*_at``: the state, the input, the coefficients)
that the paper controller's per-period kernel calls; the coefficients come from
:func:`reference_coefficients` and :func:`dirty_coefficients` once per run.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from snake_mj.core.compiled import njit


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = expm(big * dt)
    return e[:n, :n], e[:n, n:]


def reference_coefficients(omega_n: float, damping: float, dt: float) -> tuple[float, ...]:
    """(a00, a01, a10, a11, b0, b1): the zero-order-hold discretisation of (19) over ``dt``."""
    a = np.array([[0.0, 1.0], [-omega_n**2, -2.0 * damping * omega_n]])
    b = np.array([[0.0], [omega_n**2]])
    ad, bd = _zoh(a, b, dt)
    return (float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1]),
            float(bd[0, 0]), float(bd[1, 0]))


def dirty_coefficients(tau: float, dt: float) -> tuple[float, float]:
    """(gain, decay) of the dirty derivative (:func:`dirty_derivative_at`) for time constant ``tau`` and period ``dt``.

    Gain of the sampled derivative: the held (staircase) input makes x_f lag a ramp by
    τ + dt/2 rather than τ, so 1/τ would overestimate every slope by ≈ 1 + dt/(2τ) (5 % at the
    defaults; it slowed z2 in (36) by that fraction). (1 - e^{-dt/τ})/dt is exact for a
    sampled ramp and tends to 1/τ as dt/τ → 0."""
    return float(-np.expm1(-dt / tau) / dt), float(np.exp(-dt / tau))


# -- the kernels (one robot) -------------------------------------------------------------------

@njit
def reference_accel_at(y, y_dot, r, omega_n, damping):
    """ÿ of (19) for input r at the state (y, ẏ): -ω_n² y - 2ψω_n ẏ + ω_n² r."""
    w = omega_n
    return -w * w * y - 2.0 * damping * w * y_dot + w * w * r


@njit
def reference_jerk_at(y_dot, y_ddot, omega_n, damping):
    """y⃛ of (19) with the input held, given ÿ = :func:`reference_accel_at`: -ω_n² ẏ - 2ψω_n ÿ."""
    w = omega_n
    return -w * w * y_dot - 2.0 * damping * w * y_ddot


@njit
def reference_advance_at(y, y_dot, r, a00, a01, a10, a11, b0, b1):
    """(y, ẏ) of (19) one period later with r held: the exact zero-order-hold step
    (a00 y + a01 ẏ + b0 r, a10 y + a11 ẏ + b1 r) (:func:`reference_coefficients`)."""
    return a00 * y + a01 * y_dot + b0 * r, a10 * y + a11 * y_dot + b1 * r


@njit
def dirty_derivative_at(x, x_f, gain):
    """δ̇2 for (35): ẋ ≈ (x - x_f) · gain (gain ≈ 1/τ [1/s], :func:`dirty_coefficients`)."""
    return (x - x_f) * gain


@njit
def dirty_advance_at(x, x_f, decay):
    """x_f one period later with x held: x_f → x + (x_f - x) e^{-dt/τ}."""
    return x + (x_f - x) * decay
