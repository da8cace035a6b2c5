"""Joint actuation of the MuJoCo plant: computed torque (collocated PFL) or PD servos.

Both turn the controller's :class:`~snake_mj.state.JointCommand` into hinge torques every
physics step, at τ = time into the control period, through the joint map q = JointMap(φ).
The plant applies the torques as generalised forces on the hinge dofs through
``qfrc_applied``: the models carry no actuators, as the torque is the output of a control
law whatever mode produced it, and ``qfrc_applied`` takes it without ctrl ranges or gears.

``computed_torque`` (default): collocated partial feedback linearisation. Per robot, with the
generalised coordinates split into the unactuated root u (planar: x, y, yaw; free: 6 dofs)
and the actuated hinges a, MuJoCo's equations of motion read

    M_uu q̈_u + M_ua q̈_a = b_u
    M_au q̈_u + M_aa q̈_a = b_a + τ

with M the mass matrix (``mj_fullM``) and b every generalised force but τ. b is MuJoCo's own
``qfrc_smooth`` = qfrc_passive - qfrc_bias + Σ J_iᵀ xfrc_applied,i (Coriolis, centrifugal,
gravity, passive joint forces and the viscous friction of this step, exactly what MuJoCo
applies in this step), obtained by ``mj_fwdAcceleration`` with ``qfrc_applied = 0``. With
Coulomb contacts b also gets the constraint forces of the *previous* physics step
(``qfrc_constraint``): the contact forces of this step depend on τ and are only known after
MuJoCo's constraint solve, so there the linearisation is approximate, and the PD terms of
the joint law (12) absorb the error. Given the commanded joint accelerations
q̈_a,des = JointMap.to_q(ū(τ, φ, v_φ)):

    q̈_u = M_uu⁻¹ (b_u - M_ua q̈_a,des)
    τ   = M_au q̈_u + M_aa q̈_a,des - b_a          (= (M q̈)_a - b_a, by mj_mulM)

so that MuJoCo's own joint accelerations equal q̈_a,des (tests/test_mujoco_actuation.py).

``servo``: PD position servos τ = clip(k_p (q_ref - q) + k_d (q̇_ref - q̇), ±torque_limit)
on q_ref = JointMap.to_q(φ_ref(τ)) and its rate (``mujoco.servo_kp``, ``servo_kd``,
``torque_limit``): a joint position loop like a real snake robot's, with no model knowledge.
The PD torque is explicit in the state (evaluated at the start of each physics step), so
k_d h / I_eff must stay well below 2 (I_eff ≈ m l²/12 for an end joint of a floating chain,
about 1.6e-3 kg m² for the paper's links: k_d ≲ 3 N m s/rad at h = 1 ms); stiffer servos
would need MuJoCo position actuators with an implicit integrator. The servo lags the gait (no
feedforward), and the paper's controller, which assumes (13), does not transfer through it.

:class:`JointLaw` evaluates the joint law of the command at every physics step with a few
vectorised operations: the joint map is linear, so JointMap.to_q(command.accel(τ, φ, v_φ))
= P(τ) - k_d q̇ - k_p q with P a cubic in τ whose coefficients are computed once per control
period from the command's reference and its derivatives. It equals the literal expression to
rounding (tested); a command of another type than :class:`~snake_mj.state.JointCommand` is
evaluated literally.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ...state import JointCommand
from .joint_map import JointMap
from .mjcf import Layout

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


class Servo:
    """PD position servos with a torque limit."""

    def __init__(self, kp: float, kd: float, limit: float, n_robots: int, n_joints: int):
        self.kp, self.kd, self.limit = float(kp), float(kd), float(limit)
        self.tau = np.zeros((n_robots, n_joints))
        self._tmp = np.zeros((n_robots, n_joints))

    def torque(self, q, qd, q_ref, qd_ref) -> np.ndarray:
        """τ (R, N-1) [N m] (a buffer)."""
        tau, tmp = self.tau, self._tmp
        np.subtract(q_ref, q, out=tau)
        tau *= self.kp
        np.subtract(qd_ref, qd, out=tmp)
        tmp *= self.kd
        tau += tmp
        np.clip(tau, -self.limit, self.limit, out=tau)
        return tau
