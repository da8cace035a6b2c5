"""The controller-plant interface: the reduced state a controller sees, the joint command it
returns, and the joint law (12) every plant evaluates on that command.

The one definition of (12) is :func:`joint_control` (a command's :meth:`JointCommand.accel`
calls it on the command's reference at τ). The plants run it in specialised forms that are
equal to it for a plain :class:`JointCommand` (tests/test_joint_law.py checks each on the same
inputs): the simplified plant's closed form of (13) (:func:`snake_mj.plants.simplified.plant.advance`)
and the MuJoCo plant's cubic in τ (:func:`snake_mj.plants.mujoco.actuation.law_coefficients`,
``law_accel_at``). A command of any other type (:func:`evaluated_literally`) is evaluated
literally on both plants: its own ``accel`` at their own rate.

Both plants (the simplified model and MuJoCo, through its estimator) produce a
:class:`ReducedState` every control step, and every controller consumes one; a plant's
``reset(initial)`` starts from an :class:`InitialState` (the same coordinates, p_t = 0). Arrays carry a
leading robot axis ``R`` so one object describes the whole formation. Units are the simplified
model's: ``phi`` is a transversal link displacement in metres, not an angle (NOTES.md).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from snake_mj.core.params import ConfigError


@dataclass(frozen=True)
class ReducedState:
    """Reduced state of ``R`` snakes with ``N`` links each.

    Attributes:
      phi: (R, N-1) joint coordinates [m].
      v_phi: (R, N-1) joint velocities [m/s].
      theta: (R,) heading [rad], continuous (not wrapped to ±π).
      v_theta: (R,) heading rate [rad/s].
      px, py: (R,) centre-of-mass position [m].
      vt, vn: (R,) centre-of-mass velocity along / across the heading [m/s].
      pt: (R,) tangential position, the integral of vt [m].
    """

    phi: np.ndarray
    v_phi: np.ndarray
    theta: np.ndarray
    v_theta: np.ndarray
    px: np.ndarray
    py: np.ndarray
    vt: np.ndarray
    vn: np.ndarray
    pt: np.ndarray

    @property
    def n_robots(self) -> int:
        return self.theta.shape[0]

    def is_finite(self) -> str | None:
        """Name of the first field holding NaN or inf, or None when every value is finite."""
        for f in fields(self):
            if not np.all(np.isfinite(getattr(self, f.name))):
                return f.name
        return None


_INITIAL_FIELDS = ("theta", "px", "py", "vt", "vn", "v_theta", "phi", "v_phi")


@dataclass(frozen=True)
class InitialState:
    """A full initial state of ``R`` snakes, in :class:`ReducedState`'s coordinates and units.

    ``plant.reset(initial)`` starts there (p_t = 0): the simplified plant packs it, the MuJoCo
    plant places each chain so that its estimator reads it back (heading = mean link angle,
    p and (v_t, v_n) = the mass-weighted centre of mass and its velocity). Arrays broadcast
    to their shapes; None is zero.

    Attributes:
      theta: (R,) heading [rad]; px, py: (R,) centre-of-mass position [m].
      vt, vn: (R,) centre-of-mass velocity along / across the heading [m/s] (None: 0).
      v_theta: (R,) heading rate [rad/s] (None: 0).
      phi, v_phi: (R, N-1) joint coordinates [m] and rates [m/s] (None: straight, at rest).
    """

    theta: np.ndarray
    px: np.ndarray
    py: np.ndarray
    vt: np.ndarray | None = None
    vn: np.ndarray | None = None
    v_theta: np.ndarray | None = None
    phi: np.ndarray | None = None
    v_phi: np.ndarray | None = None

    @classmethod
    def of(cls, state: ReducedState) -> "InitialState":
        """The state ``state`` is in (copies; p_t is not kept)."""
        return cls(*(np.array(getattr(state, f), dtype=float) for f in _INITIAL_FIELDS))

    def resolved(self, n_robots: int, n_joints: int) -> "InitialState":
        """Every field as a fresh float array of its shape ((R,) or (R, N-1)), None as zeros.
        ConfigError naming the field unless it broadcasts to that shape and is finite."""
        out = {}
        for f in _INITIAL_FIELDS:
            shape = (n_robots, n_joints) if f in ("phi", "v_phi") else (n_robots,)
            value = getattr(self, f)
            try:
                a = np.zeros(shape) if value is None else \
                    np.array(np.broadcast_to(np.asarray(value, dtype=float), shape))
            except (TypeError, ValueError):
                raise ConfigError(f"initial.{f}: shape {np.shape(value)} does not broadcast to "
                                  f"{shape} (R robots, N-1 joints)") from None
            if not np.all(np.isfinite(a)):
                raise ConfigError(f"initial.{f} = {value!r}: must be finite")
            out[f] = a
        return InitialState(**out)


@dataclass(frozen=True)
class JointCommand:
    """What a controller asks of a plant's joints over one control period, for ``R`` robots.

    The command is a joint reference with its first three derivatives at the start of the
    period and the gains of the joint law (12). Plants evaluate (12) at their own rate (every
    RK4 stage, every MuJoCo physics step) on the reference's third-order Taylor extension over
    the period (τ = time into the period), as a joint servo loop runs faster than the planner
    on a real robot. Holding ū, or the feedforward φ̈_ref, over the period instead makes an
    error that grows with the period (docs/scenarios.md, "The sampled loop", gives the joint
    errors with and without the jerk term).

    Attributes:
      phi_ref: (R, N-1) joint reference φ_ref [m].
      phi_dot_ref: (R, N-1) its time derivative [m/s].
      phi_ddot_ref: (R, N-1) its second time derivative [m/s^2].
      phi_dddot_ref: (R, N-1) its third time derivative [m/s^3].
      k_p: joint position gain of (12) [1/s^2]; k_d: joint velocity gain [1/s].
    """

    phi_ref: np.ndarray
    phi_dot_ref: np.ndarray
    phi_ddot_ref: np.ndarray
    phi_dddot_ref: np.ndarray
    k_p: float
    k_d: float

    def reference(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(φ_ref, φ̇_ref, φ̈_ref) at ``tau`` [s] into the period."""
        if tau == 0.0:
            return self.phi_ref, self.phi_dot_ref, self.phi_ddot_ref
        a, j = self.phi_ddot_ref, self.phi_dddot_ref
        h2, h3 = 0.5 * tau * tau, tau * tau * tau / 6.0
        return (self.phi_ref + tau * self.phi_dot_ref + h2 * a + h3 * j,
                self.phi_dot_ref + tau * a + h2 * j,
                a + tau * j)

    def accel(self, tau: float, phi: np.ndarray, v_phi: np.ndarray) -> np.ndarray:
        """ū of (12) (:func:`joint_control`) at ``tau`` [s] into the period for joint state
        (phi, v_phi), (R, N-1) [m/s^2]. A subclass may override it (or :meth:`reference`):
        the plants then evaluate the subclass's own law (:func:`evaluated_literally`)."""
        ref, ref_dot, ref_ddot = self.reference(tau)
        return joint_control(phi, v_phi, ref, ref_dot, ref_ddot, self.k_p, self.k_d)


def evaluated_literally(command: JointCommand) -> bool:
    """Whether the plants evaluate ``command``'s own :meth:`~JointCommand.accel` at their own
    rate (every RK4 stage, every MuJoCo physics step) rather than their specialised forms of
    (12): for every command whose type is not exactly :class:`JointCommand` (a subclass may
    override any method or field)."""
    return type(command) is not JointCommand


def joint_control(phi, v_phi, phi_ref, phi_dot_ref, phi_ddot_ref, k_p: float, k_d: float):
    """ū of (12): φ̈_ref - K_d (v_φ - φ̇_ref) - K_p (φ - φ_ref), (R, N-1) [m/s^2].

    The one definition of the joint law; the plants' specialised forms are tested against it
    (tests/test_joint_law.py). Inserted into (6) it gives the joint error dynamics (13):
    φ̃̈ + K_d φ̃̇ + K_p φ̃ = 0.
    """
    return phi_ddot_ref - k_d * (v_phi - phi_dot_ref) - k_p * (phi - phi_ref)
