"""Linear filters with exact zero-order-hold discretisation.

The controller is evaluated every control period ``dt`` and its inputs held in between, on
both plants. Its internal linear states therefore advance exactly over ``dt`` (matrix
exponential of the continuous system), so the result does not depend on an integrator choice.
Each filter holds one state per robot (leading axis ``R``).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = expm(big * dt)
    return e[:n, :n], e[:n, n:]


class SecondOrderReference:
    """Second-order low-pass reference model, the paper's (19):

        Ω̇ = [[0, 1], [-ω_n², -2ψω_n]] Ω + [0, ω_n²]ᵀ r

    ``Ω = (y, ẏ)`` is a smooth version of the input ``r`` and its derivative; ÿ follows from
    the same equation. Used for φ_o (Remark 2) and optionally for θ_ref.
    """

    def __init__(self, omega_n: float, damping: float, dt: float, n_robots: int):
        self.omega_n, self.damping = omega_n, damping
        a = np.array([[0.0, 1.0], [-omega_n**2, -2.0 * damping * omega_n]])
        b = np.array([[0.0], [omega_n**2]])
        ad, bd = _zoh(a, b, dt)
        self._ad = ad.tolist()          # plain floats: cheaper than numpy scalars per step
        self._bd = bd[:, 0].tolist()
        self.y = np.zeros(n_robots)
        self.y_dot = np.zeros(n_robots)

    def reset(self, y0: np.ndarray, y_dot0: np.ndarray | None = None) -> None:
        self.y = np.array(y0, dtype=float)
        self.y_dot = np.zeros_like(self.y) if y_dot0 is None else np.array(y_dot0, dtype=float)

    def accel(self, r: np.ndarray) -> np.ndarray:
        """ÿ for input r at the current state."""
        w = self.omega_n
        return -w * w * self.y - 2.0 * self.damping * w * self.y_dot + w * w * r

    def jerk(self, y_ddot: np.ndarray) -> np.ndarray:
        """y⃛ with the input held, given ÿ = :meth:`accel` (r)."""
        w = self.omega_n
        return -w * w * self.y_dot - 2.0 * self.damping * w * y_ddot

    def advance(self, r: np.ndarray) -> None:
        """Advance the state by dt with r held."""
        (a00, a01), (a10, a11) = self._ad
        b0, b1 = self._bd
        y = a00 * self.y + a01 * self.y_dot + b0 * r
        self.y_dot = a10 * self.y + a11 * self.y_dot + b1 * r
        self.y = y


class DirtyDerivative:
    """Derivative estimate ẋ ≈ (x - x_f)/τ with the first-order lag ẋ_f = (x - x_f)/τ.

    The paper's (35) needs δ̇2 and does not say how to obtain it; this is the choice documented
    in README.md (``filter.delta2_tau``).
    """

    def __init__(self, tau: float, dt: float, n_robots: int):
        self.tau = tau
        self._decay = float(np.exp(-dt / tau))
        # Gain of the sampled derivative: the held (staircase) input makes x_f lag a ramp by
        # τ + dt/2 rather than τ, so 1/τ would overestimate every slope by ≈ 1 + dt/(2τ)
        # (5 % at the defaults; it slowed z2 in (36) by that fraction). (1 - e^{-dt/τ})/dt is
        # exact for a sampled ramp and tends to 1/τ as dt/τ → 0.
        self._gain = float(-np.expm1(-dt / tau) / dt)
        self.x_f = np.zeros(n_robots)

    def reset(self, x0: np.ndarray) -> None:
        self.x_f = np.array(x0, dtype=float)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return (x - self.x_f) * self._gain

    def advance(self, x: np.ndarray) -> None:
        self.x_f = x + (self.x_f - x) * self._decay
