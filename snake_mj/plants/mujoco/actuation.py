"""Joint actuation of the MuJoCo plant: computed torque (collocated PFL) or PD position servos.

Both turn the controller's :class:`~snake_mj.core.interface.JointCommand` into hinge torques
every physics step, at τ = time into the control period, through the joint map
q = JointMap(φ): the joint law (12) as a cubic in τ (:func:`law_coefficients`,
:func:`law_accel_at`), the PFL (:func:`pfl_torque`, into ``qfrc_applied``), the servos'
set point (:func:`servo_ctrl_at`, :func:`setpoint_step`). These kernels are what the compiled
plant loop (kernel.py) runs; the classes hold their buffers. Equations: docs/mujoco_plant.md.

The joint law here is a specialised form of the one definition of (12),
:func:`snake_mj.core.interface.joint_control`: the same law of a plain JointCommand, its Taylor
reference multiplied out into a cubic in τ and scaled to joint angles (tests/test_joint_law.py
checks it against ``joint_control`` on the same inputs). A command of another type is
evaluated literally (:func:`snake_mj.core.interface.evaluated_literally`, :class:`JointLaw`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.core.interface import JointCommand, evaluated_literally
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco import capi
from snake_mj.plants.mujoco.mjcf import Layout

# rows of the coefficient array (11, R (N-1)): law P0..P3, q_ref Q0..Q3, q̇_ref D0..D2
P0, Q0, D0 = 0, 4, 8
N_COEF = 11
_F64 = np.dtype(np.float64)


@njit
def law_coefficients(s, c0, c1, c2, c3, k_p, k_d, coef):
    """The joint law (12) (:func:`snake_mj.core.interface.joint_control` on the command's
    reference at τ, multiplied out) of a command as cubics in τ, in joint angles (q = s φ): with
    q_ref(τ) = a0 + a1 τ + a2 τ²/2 + a3 τ³/6 (a = s × the command's φ_ref and derivatives
    ``c0 .. c3``, (R, N-1)), law(τ, q, q̇) = P(τ) - k_d q̇ - k_p q and q̇_ref(τ) = D(τ); into
    ``coef`` (rows P0.., Q0.., D0..; one column per joint, robot-major)."""
    f0, f1, f2, f3 = c0.reshape(-1), c1.reshape(-1), c2.reshape(-1), c3.reshape(-1)
    for i in range(coef.shape[1]):
        a0, a1, a2, a3 = s * f0[i], s * f1[i], s * f2[i], s * f3[i]
        coef[P0, i] = a2 + k_d * a1 + k_p * a0
        coef[P0 + 1, i] = a3 + k_d * a2 + k_p * a1
        coef[P0 + 2, i] = 0.5 * (k_d * a3 + k_p * a2)
        coef[P0 + 3, i] = k_p * a3 / 6.0
        coef[Q0, i], coef[Q0 + 1, i], coef[Q0 + 2, i], coef[Q0 + 3, i] = a0, a1, 0.5 * a2, a3 / 6.0
        coef[D0, i], coef[D0 + 1, i], coef[D0 + 2, i] = a1, a2, 0.5 * a3


@njit
def law_accel_at(coef, i, tau, tau2, tau3, k_p, k_d, q, qd):
    """q̈_des of joint ``i`` (flat index) at τ (τ2 = τ², τ3 = τ³) for its angle q and rate q̇:
    s ū of (12) at (q / s, q̇ / s), from the cubics of :func:`law_coefficients`."""
    p = coef[P0, i] + coef[P0 + 1, i] * tau + coef[P0 + 2, i] * tau2 + coef[P0 + 3, i] * tau3
    return p - qd * k_d - q * k_p


@njit
def reference_at(coef, i, tau, tau2, tau3):
    """(q_ref, q̇_ref) of joint ``i`` at τ."""
    q = coef[Q0, i] + coef[Q0 + 1, i] * tau + coef[Q0 + 2, i] * tau2 + coef[Q0 + 3, i] * tau3
    return q, coef[D0, i] + coef[D0 + 1, i] * tau + coef[D0 + 2, i] * tau2


@njit
def law_accel(coef, tau, k_p, k_d, q, qd, out):
    """:func:`law_accel_at` for every joint (flat arrays)."""
    tau2 = tau * tau
    tau3 = tau2 * tau
    for i in range(out.shape[0]):
        out[i] = law_accel_at(coef, i, tau, tau2, tau3, k_p, k_d, q[i], qd[i])


@njit
def reference(coef, tau, q_ref, qd_ref):
    """:func:`reference_at` for every joint (flat arrays)."""
    tau2 = tau * tau
    tau3 = tau2 * tau
    for i in range(q_ref.shape[0]):
        q_ref[i], qd_ref[i] = reference_at(coef, i, tau, tau2, tau3)


class JointLaw:
    """The joint law (12) of a command, in joint angles, at τ into the control period.

    :meth:`set` takes the period's command; :meth:`accel` gives
    q̈_des = JointMap.to_q(command.accel(τ, JointMap.to_phi(q), JointMap.to_phi(q̇))),
    :meth:`reference` gives (q_ref, q̇_ref) = JointMap.to_q(command.reference(τ)[:2]). A
    command of another type than JointCommand (which may override those methods) is
    evaluated literally (:func:`~snake_mj.core.interface.evaluated_literally`), a plain one
    through the cubics of :func:`law_coefficients`; ``literal`` says which.
    """

    def __init__(self, joint_map: JointMap, n_robots: int, n_joints: int):
        self.joint_map = joint_map
        self.s = float(joint_map.sign / joint_map.length)
        self.shape = (n_robots, n_joints)
        self.coef = np.zeros((N_COEF, n_robots * n_joints))
        self.k_p = self.k_d = 0.0
        self.command: JointCommand | None = None
        self.literal = False

    def inputs(self, command: JointCommand) -> tuple:
        """(c0, c1, c2, c3) of :func:`law_coefficients`: the command's φ_ref and derivatives as
        writeable C-contiguous float (R, N-1) arrays (the command's own where they are)."""
        out = (command.phi_ref, command.phi_dot_ref, command.phi_ddot_ref, command.phi_dddot_ref)
        for a in out:
            if not (type(a) is np.ndarray and a.dtype is _F64 and a.shape == self.shape
                    and a.flags.c_contiguous and a.flags.writeable):
                return tuple(np.array(a, dtype=np.float64).reshape(self.shape) for a in out)
        return out

    def set(self, command: JointCommand, *, coefficients: bool = True) -> None:
        """Take the period's command (``coefficients=False``: the caller computes them)."""
        self.command = command
        self.literal = evaluated_literally(command)
        self.k_p, self.k_d = float(command.k_p), float(command.k_d)
        if coefficients and not self.literal:
            law_coefficients(self.s, *self.inputs(command), self.k_p, self.k_d, self.coef)

    def accel(self, tau: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """q̈_des (R, N-1) [rad/s²]."""
        if self.literal:
            jm = self.joint_map
            return np.asarray(jm.to_q(self.command.accel(tau, jm.to_phi(q), jm.to_phi(qd))),
                              dtype=np.float64).reshape(self.shape)
        out = np.empty(self.shape)
        law_accel(self.coef, float(tau), self.k_p, self.k_d,
                  np.ascontiguousarray(q, dtype=np.float64).reshape(-1),
                  np.ascontiguousarray(qd, dtype=np.float64).reshape(-1), out.reshape(-1))
        return out

    def reference(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """(q_ref, q̇_ref), each (R, N-1)."""
        if self.literal:
            ref, ref_dot, _ = self.command.reference(tau)
            jm = self.joint_map
            return (np.asarray(jm.to_q(ref), dtype=np.float64).reshape(self.shape),
                    np.asarray(jm.to_q(ref_dot), dtype=np.float64).reshape(self.shape))
        q_ref, qd_ref = np.empty(self.shape), np.empty(self.shape)
        reference(self.coef, float(tau), q_ref.reshape(-1), qd_ref.reshape(-1))
        return q_ref, qd_ref


@njit
def pfl_torque(fn, m, d, M, idx, b, x, mx, lu, tau):
    """Collocated PFL for R robots (block-diagonal mass matrix, one block per robot).

    ``x`` (nv,) holds q̈_a,des in its hinge slots; per robot the root accelerations
    q̈_u = M_uu⁻¹ (b_u - M_ua q̈_a) (Gaussian elimination, partial pivoting) go into its root
    slots, then τ = (M x)_a - b_a (``mj_mulM``) into ``tau`` (R (N-1),). ``b`` (nv,): every
    generalised force but τ; ``idx`` (R, nu, nv_r): where M[i, j] of the root rows of each
    block lives in the sparse ``M``; ``lu`` (nu, nu + 1) scratch; ``fn``: :data:`capi.FN`.
    """
    n_robots, nu, nv_r = idx.shape
    k = nv_r - nu
    for r in range(n_robots):
        o = r * nv_r
        for i in range(nu):
            s = 0.0
            for j in range(k):
                s += M[idx[r, i, nu + j]] * x[o + nu + j]
            lu[i, nu] = b[o + i] - s
            for j in range(nu):
                lu[i, j] = M[idx[r, i, j]]
        for c in range(nu):                   # forward elimination, partial pivoting
            p = c
            for i in range(c + 1, nu):
                if abs(lu[i, c]) > abs(lu[p, c]):
                    p = i
            if p != c:
                for j in range(c, nu + 1):
                    lu[c, j], lu[p, j] = lu[p, j], lu[c, j]
            for i in range(c + 1, nu):
                f = lu[i, c] / lu[c, c]
                for j in range(c + 1, nu + 1):
                    lu[i, j] -= f * lu[c, j]
        for i in range(nu - 1, -1, -1):       # back substitution
            s = lu[i, nu]
            for j in range(i + 1, nu):
                s -= lu[i, j] * x[o + j]
            x[o + i] = s / lu[i, i]
    capi.call4(fn[capi.MUL_M], m, d, mx.ctypes.data, x.ctypes.data)
    for r in range(n_robots):
        for j in range(k):
            a = r * nv_r + nu + j
            tau[r * k + j] = mx[a] - b[a]


class ComputedTorque:
    """Buffers of :func:`pfl_torque` for a scene (the sparse-M index map built once)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout):
        self.model, self.data, self.layout = model, data, layout
        R, nv_r, nu = layout.n_robots, layout.nv_r, layout.root_nv
        # where M[i, j] lives in the sparse d.M, for the root rows of every robot block
        saved = data.M.copy()
        data.M[:] = np.arange(1, model.nM + 1)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        data.M[:] = saved
        rows = np.arange(R)[:, None, None] * nv_r + np.arange(nu)[None, :, None]
        cols = np.arange(R)[:, None, None] * nv_r + np.arange(nv_r)[None, None, :]
        idx = full[rows, cols].astype(np.int64) - 1          # (R, nu, nv_r)
        if (idx < 0).any():  # a serial chain has no structural zeros in its block
            raise ValueError("unexpected sparsity in the mass matrix of a robot")
        self.idx = idx
        self.x = np.zeros(model.nv)
        """(q̈_u, q̈_a) of every robot, in MuJoCo's dof order."""
        self.mx = np.zeros(model.nv)
        self.lu = np.zeros((nu, nu + 1))
        self.tau = np.zeros(R * layout.n_joints)
        self._xa = self.x.reshape(R, nv_r)[:, nu:]

    def torque(self, qacc_a: np.ndarray, qfrc_other: np.ndarray) -> np.ndarray:
        """Hinge torques (R, N-1) [N m] that give joint accelerations ``qacc_a`` (R, N-1)
        [rad/s²] under the generalised forces ``qfrc_other`` (nv,) (every force but τ), on the
        mass matrix of the current state (after the position stage)."""
        self._xa[:] = qacc_a
        pfl_torque(capi.FN, self.model._address, self.data._address, self.data.M, self.idx,
                   np.ascontiguousarray(qfrc_other, dtype=np.float64), self.x, self.mx,
                   self.lu, self.tau)
        return self.tau.reshape(self._xa.shape).copy()


def servo_torque(q, qd, q_ref, qd_ref, kp: float, kv: float, limit: float) -> np.ndarray:
    """The servo law τ = clip(kp (q_ref - q) + kv (q̇_ref - q̇), ±limit) [N m] (reference form:
    MuJoCo evaluates it in the servo scenes; tests compare the two)."""
    tau = kp * (np.asarray(q_ref) - q) + kv * (np.asarray(qd_ref) - qd)
    return np.clip(tau, -limit, limit)


@njit
def servo_ctrl_at(q_s, qd_s, ff):
    """The servo input for set point (q_s, q̇_s): ctrl = q_s + (kv / kp) q̇_s, ``ff`` = kv / kp."""
    return qd_s * ff + q_s


@njit
def servo_ctrl(q_s, qd_s, ff, ctrl):
    """:func:`servo_ctrl_at` for every servo (flat arrays)."""
    for i in range(ctrl.shape[0]):
        ctrl[i] = servo_ctrl_at(q_s[i], qd_s[i], ff[i])


@njit
def setpoint_step(q_s, qd_s, acc, h):
    """One physics step h of the set point under q̈_s = ``acc`` (semi-implicit Euler)."""
    qd_s = qd_s + acc * h
    return q_s + qd_s * h, qd_s


class Servo:
    """The joint servos of a servo scene (see the module docstring).

    The gains and limits are the model's own (``actuator_gainprm``, ``actuator_biasprm``,
    ``actuator_forcerange``, one actuator per joint, as mjcf.add_servos builds them).
    :meth:`command` writes the servo set points for a reference into ``ctrl``; after
    ``mj_step2`` :attr:`torque` holds the torques MuJoCo applied in that step (clamped).

    Attributes:
      kp, kv: (R, N-1) gains [N m/rad], [N m s/rad]; limit: (R, N-1) torque limit [N m].
      ff: (R N - R,) kv / kp.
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
        self.ff = (self.kv / self.kp).reshape(-1)
        self.ctrl = data.ctrl.reshape(R, K)
        self.torque = data.actuator_force.reshape(R, K)
        self._ctrl = data.ctrl

    def command(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> None:
        """ctrl = q_ref + (kv / kp) q̇_ref: the actuator force is then
        clip(kp (q_ref - q) + kv (q̇_ref - q̇), ±limit)."""
        servo_ctrl(np.ascontiguousarray(q_ref, dtype=np.float64).reshape(-1),
                   np.ascontiguousarray(qd_ref, dtype=np.float64).reshape(-1), self.ff, self._ctrl)


class JointLawSetPoint:
    """The servo set point of ``mujoco.servo_setpoint = "joint_law"``: the joint trajectory
    the joint law (12) commands, (q_s, q̇_s) with q̈_s = JointMap.to_q(ū(τ, φ_s, φ̇_s)).

    Started from the joints' own state (:meth:`start`, at reset), advanced by one physics step
    per physics step by the plant loop (:func:`setpoint_step`, semi-implicit Euler, like
    MuJoCo's). Its error to the reference then obeys (13) exactly as the joints themselves do
    under computed torque, and the servo tracks it. The set point is the plant's, not the
    controller's: the servo turns the command into position and velocity set points, as an
    acceleration-level joint command is run on position-controlled joints.
    """

    def __init__(self, n_robots: int, n_joints: int):
        self.q = np.zeros((n_robots, n_joints))
        self.qd = np.zeros((n_robots, n_joints))

    def start(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.q[:] = q
        self.qd[:] = qd
