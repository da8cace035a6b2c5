"""Joint actuation of the MuJoCo plant: computed torque (collocated PFL) or PD position servos.

Both turn the controller's :class:`~snake_mj.core.interface.JointCommand` into hinge torques
every physics step, at τ = time into the control period, through the joint map
q = JointMap(φ): :class:`ComputedTorque` writes ``qfrc_applied``, :class:`Servo` drives the
servo scenes' actuators on a set point (:class:`JointLawSetPoint` or the reference), and
:class:`JointLaw` evaluates the command's law per step. Equations and design notes:
docs/mujoco_plant.md.
"""

from __future__ import annotations

import mujoco
import numpy as np

from snake_mj.core.interface import JointCommand
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco.mjcf import Layout

try:  # the gufunc behind np.linalg.solve, without its Python-level checks (4x faster here)
    from numpy.linalg import _umath_linalg as _ul

    def _solve(a, b, out):
        return _ul.solve(a, b, signature="dd->d", out=out)
    _solve(np.eye(2)[None], np.ones((1, 2, 1)), np.zeros((1, 2, 1)))
except Exception:  # pragma: no cover - other numpy layouts
    def _solve(a, b, out):
        out[...] = np.linalg.solve(a, b)
        return out


class JointLaw:
    """The joint law (12) of a command, in joint angles, at τ into the control period.

    :meth:`set` takes the period's command; :meth:`accel` gives
    q̈_des = JointMap.to_q(command.accel(τ, JointMap.to_phi(q), JointMap.to_phi(q̇))),
    :meth:`reference` gives (q_ref, q̇_ref) = JointMap.to_q(command.reference(τ)[:2]).
    """

    def __init__(self, joint_map: JointMap, n_robots: int, n_joints: int):
        self.joint_map = joint_map
        self._s = joint_map.sign / joint_map.length
        shape = (n_robots, n_joints)
        self._P = np.zeros((4, n_robots * n_joints))     # law: cubic in τ
        self._Q = np.zeros((4, n_robots * n_joints))     # q_ref: cubic in τ
        self._Qd = np.zeros((3, n_robots * n_joints))    # q̇_ref: quadratic in τ
        self._out = np.zeros(shape)
        self._ref = np.zeros(shape)
        self._ref_dot = np.zeros(shape)
        self._tmp = np.zeros(shape)
        self._flat = self._out.reshape(-1)
        self._pw = np.ones(4)                            # (1, τ, τ², τ³)
        self.k_p = self.k_d = 0.0
        self._command: JointCommand | None = None
        self._literal = False

    def set(self, command: JointCommand) -> None:
        self._command = command
        self._literal = type(command) is not JointCommand
        s = self._s
        c0, c1, c2, c3 = (s * np.asarray(a, dtype=float).reshape(-1) for a in
                          (command.phi_ref, command.phi_dot_ref, command.phi_ddot_ref,
                           command.phi_dddot_ref))
        kp, kd = float(command.k_p), float(command.k_d)
        self.k_p, self.k_d = kp, kd
        # q_ref(τ) = c0 + c1 τ + c2 τ²/2 + c3 τ³/6; law = q̈_ref + k_d q̇_ref + k_p q_ref - ...
        P, Q, Qd = self._P, self._Q, self._Qd
        P[0] = c2 + kd * c1 + kp * c0
        P[1] = c3 + kd * c2 + kp * c1
        P[2] = 0.5 * (kd * c3 + kp * c2)
        P[3] = kp * c3 / 6.0
        Q[0], Q[1], Q[2], Q[3] = c0, c1, 0.5 * c2, c3 / 6.0
        Qd[0], Qd[1], Qd[2] = c1, c2, 0.5 * c3

    def use_output(self, out: np.ndarray) -> None:
        """Write :meth:`accel` into ``out`` (R, N-1) (e.g. the PFL's joint-acceleration slot)."""
        self._out = out
        self._flat = out.reshape(-1) if out.flags.c_contiguous else None

    def accel(self, tau: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """q̈_des (R, N-1) [rad/s²] (a buffer, overwritten by the next call)."""
        out, tmp = self._out, self._tmp
        if self._literal:
            jm = self.joint_map
            out[:] = jm.to_q(self._command.accel(tau, jm.to_phi(q), jm.to_phi(qd)))
            return out
        pw = self._pw
        pw[1], pw[2], pw[3] = tau, tau * tau, tau * tau * tau
        if self._flat is not None:
            np.dot(pw, self._P, out=self._flat)
        else:
            np.dot(pw, self._P, out=tmp.reshape(-1))
            out[:] = tmp
        np.multiply(qd, self.k_d, out=tmp)
        out -= tmp
        np.multiply(q, self.k_p, out=tmp)
        out -= tmp
        return out

    def reference(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """(q_ref, q̇_ref), each (R, N-1) (buffers)."""
        if self._literal:
            ref, ref_dot, _ = self._command.reference(tau)
            self._ref[:] = self.joint_map.to_q(ref)
            self._ref_dot[:] = self.joint_map.to_q(ref_dot)
        else:
            pw = self._pw
            pw[1], pw[2], pw[3] = tau, tau * tau, tau * tau * tau
            np.dot(pw, self._Q, out=self._ref.reshape(-1))
            np.dot(pw[:3], self._Qd, out=self._ref_dot.reshape(-1))
        return self._ref, self._ref_dot


class ComputedTorque:
    """Collocated PFL for R robots (block-diagonal mass matrix, one block per robot).

    Per physics step it gathers the root rows of each robot's mass-matrix block straight from
    MuJoCo's sparse ``M`` (index map built once), solves the R small root systems in one
    batched call and gets τ from ``mj_mulM``: six vectorised calls for all robots.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout):
        self.model, self.data, self.layout = model, data, layout
        R, nv_r, nu = layout.n_robots, layout.nv_r, layout.root_nv
        self._nu = nu
        # where M[i, j] lives in the sparse d.M, for the root rows of every robot block
        saved = data.M.copy()
        data.M[:] = np.arange(1, model.nM + 1)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        data.M[:] = saved
        rows = np.arange(R)[:, None, None] * nv_r + np.arange(nu)[None, :, None]
        cols = np.arange(R)[:, None, None] * nv_r + np.arange(nv_r)[None, None, :]
        idx = full[rows, cols].astype(np.intp) - 1          # (R, nu, nv_r)
        if (idx < 0).any():  # a serial chain has no structural zeros in its block
            raise ValueError("unexpected sparsity in the mass matrix of a robot")
        self._idx = idx
        self._M = data.M
        self._G = np.zeros((R, nu, nv_r))                   # [M_uu  M_ua] per robot
        self._rhs = np.zeros((R, nu, 1))
        self.x = np.zeros((R, nv_r))
        """(q̈_u, q̈_a) per robot; ``qacc_a`` may be written into ``x[:, nu:]`` in place."""
        self._xu = self.x[:, :nu, None]
        self._xa = self.x[:, nu:]
        self._x_flat = self.x.reshape(-1)
        self._xa3 = self._xa[:, :, None]
        self._G_uu, self._G_ua = self._G[:, :, :nu], self._G[:, :, nu:]
        self._b_src = None
        self._Mx = np.zeros(model.nv)
        self._Mx_a = self._Mx.reshape(R, nv_r)[:, nu:]
        self.tau = np.zeros((R, layout.n_joints))

    @property
    def qacc_a(self) -> np.ndarray:
        """(R, N-1) view of the joint-acceleration slot of :attr:`x`."""
        return self._xa

    def torque(self, qacc_a: np.ndarray, qfrc_other: np.ndarray) -> np.ndarray:
        """Hinge torques (R, N-1) [N m] that give joint accelerations ``qacc_a`` (R, N-1)
        [rad/s²] under the generalised forces ``qfrc_other`` (nv,) (every force but τ).

        Needs the mass matrix of the current state (after the position stage). Returns a
        buffer. ``qacc_a`` may be :attr:`qacc_a` itself (no copy then).
        """
        if qacc_a is not self._xa:
            self._xa[:] = qacc_a
        if qfrc_other is not self._b_src:               # views of b, cached per source array
            b = qfrc_other.reshape(self.x.shape)
            self._b_src, self._b_u, self._b_a = qfrc_other, b[:, :self._nu, None], b[:, self._nu:]
        G, rhs = self._G, self._rhs
        np.take(self._M, self._idx, out=G, mode="clip")
        np.matmul(self._G_ua, self._xa3, out=rhs)
        np.subtract(self._b_u, rhs, out=rhs)
        _solve(self._G_uu, rhs, out=self._xu)           # q̈_u
        mujoco.mj_mulM(self.model, self.data, self._Mx, self._x_flat)
        np.subtract(self._Mx_a, self._b_a, out=self.tau)
        return self.tau


def servo_torque(q, qd, q_ref, qd_ref, kp: float, kv: float, limit: float) -> np.ndarray:
    """The servo law τ = clip(kp (q_ref - q) + kv (q̇_ref - q̇), ±limit) [N m] (reference form:
    MuJoCo evaluates it in the servo scenes; tests compare the two)."""
    tau = kp * (np.asarray(q_ref) - q) + kv * (np.asarray(qd_ref) - qd)
    return np.clip(tau, -limit, limit)


class Servo:
    """The joint servos of a servo scene (see the module docstring).

    The gains and limits are the model's own (``actuator_gainprm``, ``actuator_biasprm``,
    ``actuator_forcerange``, one actuator per joint, as mjcf.add_servos builds them).
    :meth:`command` writes the servo set points for a reference into ``ctrl``; after
    ``mj_step2`` :attr:`torque` holds the torques MuJoCo applied in that step (clamped).

    Attributes:
      kp, kv: (R, N-1) gains [N m/rad], [N m s/rad]; limit: (R, N-1) torque limit [N m].
      ctrl: (R, N-1) view of ``data.ctrl``.
      torque: (R, N-1) view of ``data.actuator_force`` [N m].
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout):
        R, K = layout.n_robots, layout.n_joints
        if layout.n_servos != R * K:
            raise ValueError("servo actuation needs the servo scene (one actuator per joint): "
                             f"the model has {model.nu} actuators, {R * K} joints")
        if (model.actuator_gaintype != mujoco.mjtGain.mjGAIN_FIXED).any() or \
                (model.actuator_biastype != mujoco.mjtBias.mjBIAS_AFFINE).any():
            raise ValueError("servo actuators must be fixed-gain, affine-bias (mjcf.add_servos)")
        self.kp = model.actuator_gainprm[:, 0].reshape(R, K).copy()
        self.kv = -model.actuator_biasprm[:, 2].reshape(R, K).copy()
        if not np.allclose(model.actuator_biasprm[:, 1].reshape(R, K), -self.kp):
            raise ValueError("servo actuators: the position bias must be -kp (mjcf.add_servos)")
        self.limit = model.actuator_forcerange[:, 1].reshape(R, K).copy()
        self._ff = self.kv / self.kp
        self.ctrl = data.ctrl.reshape(R, K)
        self.torque = data.actuator_force.reshape(R, K)

    def command(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> None:
        """ctrl = q_ref + (kv / kp) q̇_ref: the actuator force is then
        clip(kp (q_ref - q) + kv (q̇_ref - q̇), ±limit)."""
        np.multiply(qd_ref, self._ff, out=self.ctrl)
        self.ctrl += q_ref


class JointLawSetPoint:
    """The servo set point of ``mujoco.servo_setpoint = "joint_law"``: the joint trajectory
    the joint law (12) commands, (q_s, q̇_s) with q̈_s = JointMap.to_q(ū(τ, φ_s, φ̇_s)).

    Started from the joints' own state (:meth:`start`, at reset), advanced by one physics step
    per :meth:`advance` (semi-implicit Euler, like MuJoCo's). Its error to the reference then
    obeys (13) exactly as the joints themselves do under computed torque, and the servo tracks
    it. The set point is the plant's, not the controller's: the servo turns the command into
    position and velocity set points, as an acceleration-level joint command is run on
    position-controlled joints.
    """

    def __init__(self, n_robots: int, n_joints: int):
        self.q = np.zeros((n_robots, n_joints))
        self.qd = np.zeros((n_robots, n_joints))
        self._dv = np.zeros((n_robots, n_joints))

    def start(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.q[:] = q
        self.qd[:] = qd

    def advance(self, law: JointLaw, tau: float, h: float) -> None:
        """One step h of q̈_s = law(τ, q_s, q̇_s) (the law at τ into the control period)."""
        np.multiply(law.accel(tau, self.q, self.qd), h, out=self._dv)
        self.qd += self._dv
        np.multiply(self.qd, h, out=self._dv)
        self.q += self._dv
