"""Linear filters with exact zero-order-hold discretisation.

The controller is evaluated every control period ``dt`` and its inputs held in between, on
both plants. Its internal linear states therefore advance exactly over ``dt`` (matrix
exponential of the continuous system), so the result does not depend on an integrator choice.

Each law is a compiled scalar kernel (``*_at``, one robot) that the paper controller's
per-period kernel calls; :class:`SecondOrderReference` and :class:`DirtyDerivative` hold one
state per robot (leading axis ``R``) and apply the same kernels to every robot.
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
    """(gain, decay) of :class:`DirtyDerivative` for time constant ``tau`` and period ``dt``.

    Gain of the sampled derivative: the held (staircase) input makes x_f lag a ramp by
    τ + dt/2 rather than τ, so 1/τ would overestimate every slope by ≈ 1 + dt/(2τ) (5 % at the
    defaults; it slowed z2 in (36) by that fraction). (1 - e^{-dt/τ})/dt is exact for a
    sampled ramp and tends to 1/τ as dt/τ → 0."""
    return float(-np.expm1(-dt / tau) / dt), float(np.exp(-dt / tau))


# -- the kernels (one robot) -------------------------------------------------------------------

@njit
def reference_accel_at(y, y_dot, r, omega_n, damping):
    """ÿ of (19) for input r at the state (y, ẏ)."""
    w = omega_n
    return -w * w * y - 2.0 * damping * w * y_dot + w * w * r


@njit
def reference_jerk_at(y_dot, y_ddot, omega_n, damping):
    """y⃛ of (19) with the input held, given ÿ = :func:`reference_accel_at`."""
    w = omega_n
    return -w * w * y_dot - 2.0 * damping * w * y_ddot


@njit
def reference_advance_at(y, y_dot, r, a00, a01, a10, a11, b0, b1):
    """(y, ẏ) of (19) one period later with r held (:func:`reference_coefficients`)."""
    return a00 * y + a01 * y_dot + b0 * r, a10 * y + a11 * y_dot + b1 * r


@njit
def dirty_derivative_at(x, x_f, gain):
    """ẋ ≈ (x - x_f) · gain (gain ≈ 1/τ, :func:`dirty_coefficients`)."""
    return (x - x_f) * gain


@njit
def dirty_advance_at(x, x_f, decay):
    """x_f one period later with x held: x_f → x + (x_f - x) e^{-dt/τ}."""
    return x + (x_f - x) * decay


# -- the same kernels over robots --------------------------------------------------------------

@njit
def _accel(y, y_dot, r, omega_n, damping):
    out = np.empty(y.shape[0])
    for k in range(y.shape[0]):
        out[k] = reference_accel_at(y[k], y_dot[k], r[k], omega_n, damping)
    return out


@njit
def _jerk(y_dot, y_ddot, omega_n, damping):
    out = np.empty(y_dot.shape[0])
    for k in range(y_dot.shape[0]):
        out[k] = reference_jerk_at(y_dot[k], y_ddot[k], omega_n, damping)
    return out


@njit
def _advance(y, y_dot, r, a00, a01, a10, a11, b0, b1):
    y1, yd1 = np.empty(y.shape[0]), np.empty(y.shape[0])
    for k in range(y.shape[0]):
        y1[k], yd1[k] = reference_advance_at(y[k], y_dot[k], r[k], a00, a01, a10, a11, b0, b1)
    return y1, yd1


@njit
def _dirty_rows(x, x_f, c, advance):
    """Per element: the filter's next state (``advance``, c = decay) or its output (c = gain)."""
    out = np.empty(x.shape[0])
    for k in range(x.shape[0]):
        if advance:
            out[k] = dirty_advance_at(x[k], x_f[k], c)
        else:
            out[k] = dirty_derivative_at(x[k], x_f[k], c)
    return out


def _vec(x, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))


class SecondOrderReference:
    """Second-order low-pass reference model, the paper's (19):

        Ω̇ = [[0, 1], [-ω_n², -2ψω_n]] Ω + [0, ω_n²]ᵀ r

    ``Ω = (y, ẏ)`` is a smooth version of the input ``r`` and its derivative; ÿ follows from
    the same equation. Used for φ_o (Remark 2) and optionally for θ_ref.
    """

    def __init__(self, omega_n: float, damping: float, dt: float, n_robots: int):
        self.omega_n, self.damping = float(omega_n), float(damping)
        self.coefficients = reference_coefficients(omega_n, damping, dt)
        self.y = np.zeros(n_robots)
        self.y_dot = np.zeros(n_robots)

    def reset(self, y0: np.ndarray, y_dot0: np.ndarray | None = None) -> None:
        self.y = np.array(y0, dtype=float)
        self.y_dot = np.zeros_like(self.y) if y_dot0 is None else np.array(y_dot0, dtype=float)

    def accel(self, r: np.ndarray) -> np.ndarray:
        """ÿ for input r at the current state."""
        return _accel(self.y, self.y_dot, _vec(r, self.y.size), self.omega_n, self.damping)

    def jerk(self, y_ddot: np.ndarray) -> np.ndarray:
        """y⃛ with the input held, given ÿ = :meth:`accel` (r)."""
        return _jerk(self.y_dot, _vec(y_ddot, self.y.size), self.omega_n, self.damping)

    def advance(self, r: np.ndarray) -> None:
        """Advance the state by dt with r held."""
        self.y, self.y_dot = _advance(self.y, self.y_dot, _vec(r, self.y.size), *self.coefficients)


class DirtyDerivative:
    """Derivative estimate ẋ ≈ (x - x_f)/τ with the first-order lag ẋ_f = (x - x_f)/τ.

    The paper's (35) needs δ̇2 and does not say how to obtain it; this is the choice documented
    in README.md (``filter.delta2_tau``); the gain is :func:`dirty_coefficients`'.
    """

    def __init__(self, tau: float, dt: float, n_robots: int):
        self.tau = float(tau)
        self._gain, self._decay = dirty_coefficients(tau, dt)
        self.x_f = np.zeros(n_robots)

    def reset(self, x0: np.ndarray) -> None:
        self.x_f = np.array(x0, dtype=float)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return _dirty_rows(_vec(x, self.x_f.size), self.x_f, self._gain, False)

    def advance(self, x: np.ndarray) -> None:
        self.x_f = _dirty_rows(_vec(x, self.x_f.size), self.x_f, self._decay, True)
