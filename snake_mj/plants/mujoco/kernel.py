"""The compiled control period of the MuJoCo plant: all its physics steps in one call.

:func:`run_period` is the loop :meth:`.plant.MujocoPlant.step` drives: per physics step the
first stage (:func:`stage1`), the viscous friction (friction.py, per-link coefficients), the
joint law, the PFL or the servo set point (actuation.py), the torque check, the actuator faults
(:func:`actuator_faults`, only while set: docs/plant_faults.md), ``mj_step2``, the warning
checks; after the last
one the period's checks, the next step's first stage and the estimator (estimator.py). The
MuJoCo calls go through capi.py by address. The step sequence: docs/mujoco_plant.md.
"""

from __future__ import annotations

import numpy as np

from snake_mj.core.compiled import indices, njit
from snake_mj.plants.mujoco import capi
from snake_mj.plants.mujoco.actuation import (law_accel_at, law_coefficients, pfl_torque,
                                              reference_at, servo_ctrl_at, setpoint_step)
from snake_mj.plants.mujoco.estimator import estimate
from snake_mj.plants.mujoco.friction import viscous_qfrc
from snake_mj.plants.mujoco.mjcf import L_N, L_NQ, L_NV, L_R, L_ROOT_NQ, L_ROOT_NV

# what run_period returns (with a step index)
OK, TORQUE, WARNING, CHECK = 0, 1, 2, 3
# actuation modes
COMPUTED_TORQUE, SERVO_JOINT_LAW, SERVO_REFERENCE = 0, 1, 2
# positions in `flags` (int64) and `consts` (float64)
F_MODE, F_VISCOUS, F_LITERAL, F_TRACE, F_BADQACC, F_BADCTRL, F_FAULTS = range(7)
N_FLAGS = 7
C_LIMIT, C_S_LAW, C_S_PHI = range(3)
# the address table (capi.table) run_period takes: one row per slot, in this order, each read
# through the view named beside it ("addr": an address, the row's first entry). The one
# declaration: the plant fills the slots by name (slot_table), the kernel reads tab[T.name].
SLOTS = (
    ("fn", "i64_1d"), ("m", "addr"), ("d", "addr"),          # capi.FN, mjModel, mjData
    ("flags", "i64_1d"), ("consts", "f64_1d"), ("lay", "i64_1d"),
    # mjData's own arrays
    ("qpos", "f64_1d"), ("qvel", "f64_1d"), ("applied", "f64_1d"), ("mass", "f64_1d"),
    ("passive", "f64_1d"), ("bias", "f64_1d"), ("constraint", "f64_1d"), ("qacc", "f64_1d"),
    ("sensor", "f64_1d"), ("ctrl", "f64_1d"), ("act", "f64_1d"), ("xipos", "f64_2d"),
    ("xanchor", "f64_2d"), ("xaxis", "f64_2d"), ("cvel", "f64_2d"), ("wnum", "i32_2d"),
    # the plant's buffers
    ("ext", "f64_2d"), ("dof_body", "i64_1d"), ("dof_kind", "i64_1d"), ("force", "f64_2d"),
    ("fq", "f64_1d"), ("idx", "i64_3d"), ("b", "f64_1d"), ("x", "f64_1d"), ("mx", "f64_1d"),
    ("lu", "f64_2d"), ("ff", "f64_1d"), ("spq", "f64_1d"), ("spqd", "f64_1d"),
    ("coef", "f64_2d"), ("tau", "f64_1d"), ("cprev", "f64_1d"), ("torque", "f64_1d"),
    ("count0", "i64_1d"), ("warn_ids", "i64_1d"), ("warn0", "i64_1d"), ("weights", "f64_2d"),
    ("est_state", "f64_1d"), ("angles", "f64_2d"),
    # the actuator faults, (R (N-1),) gain [-], limit [N m], limp 0 / 1 (read only while
    # flags[F_FAULTS]); the viscous coefficients of each link this period, (R N,) [kg/s] (the
    # nominal ones unless a ground patch is under the link)
    ("gain", "f64_1d"), ("tlim", "f64_1d"), ("limp", "f64_1d"), ("ct_link", "f64_1d"),
    ("cn_link", "f64_1d"))
T = indices("Slots", [name for name, _ in SLOTS])
"""The row of each slot by name: ``tab[T.qpos]``."""
N_SLOTS = len(SLOTS)
_DTYPES = {"f64": np.float64, "i64": np.int64, "i32": np.int32}


def slot_table(values: dict) -> tuple[np.ndarray, list]:
    """(the address table, the arrays behind it) of ``values``: slot name -> array or address,
    every slot of :data:`SLOTS` exactly once, each array of its slot's dtype and dimension
    (else ValueError naming the slot). Keep the arrays alive as long as the table."""
    names = [name for name, _ in SLOTS]
    if set(values) != set(names):
        raise ValueError(f"address table: missing {sorted(set(names) - set(values))}, "
                         f"unknown {sorted(set(values) - set(names))}")
    for name, view in SLOTS:
        v = values[name]
        if view == "addr":
            ok = isinstance(v, (int, np.integer))
        else:
            kind, ndim = view.split("_")
            ok = (isinstance(v, np.ndarray) and v.dtype == _DTYPES[kind]
                  and v.ndim == int(ndim[0]))
        if not ok:
            raise ValueError(f"address table: slot {name!r} takes {view}, got "
                             f"{getattr(v, 'dtype', type(v).__name__)} "
                             f"{getattr(v, 'shape', '')}")
    arrays = [values[name] for name in names]
    return capi.table(arrays), arrays


@njit
def stage1(fn, m, d):
    """What ``mj_step1`` computes, minus its state checks and energy (the plant checks qpos /
    qvel itself each control period): position stage (kinematics, mass matrix, collisions),
    position sensors, velocity stage (bias and passive forces), velocity sensors."""
    capi.call2(fn[capi.FWD_POSITION], m, d)
    capi.call2(fn[capi.SENSOR_POS], m, d)
    capi.call2(fn[capi.FWD_VELOCITY], m, d)
    capi.call2(fn[capi.SENSOR_VEL], m, d)


@njit
def _torque_ok(tau, limit):
    for i in range(tau.shape[0]):
        if not abs(tau[i]) <= limit:          # NaN fails too
            return False
    return True


@njit
def actuator_faults(tau, gain, tlim, limp):
    """The actuator faults on the commanded hinge torques ``tau`` (in place): τ ← 0 where
    ``limp`` (a limp or locked joint), else clip(gain τ, ±limit)."""
    for i in range(tau.shape[0]):
        if limp[i] != 0.0:
            tau[i] = 0.0
        else:
            t = gain[i] * tau[i]
            lim = tlim[i]
            tau[i] = lim if t > lim else (-lim if t < -lim else t)


@njit
def run_period(tab, k0, k1, n, h, t_end, k_p, k_d, c0, c1, c2, c3, est_out, trace):
    """Physics steps ``k0 .. k1 - 1`` of a control period of ``n`` steps of ``h`` [s].

    Returns (status, step): (OK, k1) when they ran (and, if k1 == n, the period's checks
    passed, the next first stage and the estimate at ``t_end`` into ``est_out`` are done);
    (TORQUE, k) a hinge torque beyond ``consts[C_LIMIT]`` or non-finite at step k (computed
    torque: before it is applied; servos: MuJoCo's actuator force of the step);
    (WARNING, k) MuJoCo's bad-qacc / bad-ctrl counter moved in step k; (CHECK, n) a warning
    counter beyond its count at reset or a non-finite / huge qpos, qvel after the period (the
    caller raises the matching PlantDiverged).

    ``tab``: the address table (:data:`SLOTS`, rows ``T.*``: capi.FN, the mjModel / mjData addresses,
    mjData's own arrays, the plant's buffers). ``c0 .. c3``: the command's φ_ref, φ̇_ref, φ̈_ref,
    φ⃛_ref (R, N-1); a literal command's law at step k0 is given in the ``ext`` slot instead
    ((2, R (N-1)): q̈_des, or (q_ref, q̇_ref) for the reference set point; then k1 = k0 + 1).
    ``est_out``: the estimator's output; ``trace``: (n, 2 R (N-1) + nv) q̈_des, τ, qacc per
    step when ``flags[F_TRACE]``.
    """
    f1, f2, i1 = capi.f64_1d, capi.f64_2d, capi.i64_1d
    fn, m, d = i1(tab[T.fn]), tab[T.m, 0], tab[T.d, 0]
    flags, consts, lay = i1(tab[T.flags]), f1(tab[T.consts]), i1(tab[T.lay])
    qpos, qvel, applied, M = f1(tab[T.qpos]), f1(tab[T.qvel]), f1(tab[T.applied]), f1(tab[T.mass])
    passive, bias, constraint = f1(tab[T.passive]), f1(tab[T.bias]), f1(tab[T.constraint])
    qacc, sensordata = f1(tab[T.qacc]), f1(tab[T.sensor])
    ctrl, act = f1(tab[T.ctrl]), f1(tab[T.act])
    xipos, xanchor = f2(tab[T.xipos]), f2(tab[T.xanchor])
    xaxis, cvel = f2(tab[T.xaxis]), f2(tab[T.cvel])
    wnum = capi.i32_2d(tab[T.wnum])[:, 1]          # the counters of (lastinfo, number)
    ext = f2(tab[T.ext])
    dof_body, dof_kind = i1(tab[T.dof_body]), i1(tab[T.dof_kind])
    force, fq = f2(tab[T.force]), f1(tab[T.fq])
    idx, b, x = capi.i64_3d(tab[T.idx]), f1(tab[T.b]), f1(tab[T.x])
    mx, lu = f1(tab[T.mx]), f2(tab[T.lu])
    ff, sp_q, sp_qd = f1(tab[T.ff]), f1(tab[T.spq]), f1(tab[T.spqd])
    coef, tau, cprev = f2(tab[T.coef]), f1(tab[T.tau]), f1(tab[T.cprev])
    torque_out, count0 = f1(tab[T.torque]), i1(tab[T.count0])
    warn_ids, warn0 = i1(tab[T.warn_ids]), i1(tab[T.warn0])
    weights, est_state, angles = f2(tab[T.weights]), f1(tab[T.est_state]), f2(tab[T.angles])
    gain, tlim, limp = f1(tab[T.gain]), f1(tab[T.tlim]), f1(tab[T.limp])
    ct_link, cn_link = f1(tab[T.ct_link]), f1(tab[T.cn_link])
    faults = flags[F_FAULTS] != 0
    s_phi = consts[C_S_PHI]
    R, K = lay[L_R], lay[L_N] - 1
    nq_r, nv_r, rq, rv = lay[L_NQ], lay[L_NV], lay[L_ROOT_NQ], lay[L_ROOT_NV]
    nv = R * nv_r
    mode, viscous, literal = flags[F_MODE], flags[F_VISCOUS] != 0, flags[F_LITERAL] != 0
    tracing = flags[F_TRACE] != 0
    limit = consts[C_LIMIT]
    badqacc, badctrl = flags[F_BADQACC], flags[F_BADCTRL]
    if k0 == 0:
        count0[0], count0[1] = wnum[badqacc], wnum[badctrl]
        if not literal:
            law_coefficients(consts[C_S_LAW], c0, c1, c2, c3, k_p, k_d, coef)
    for k in range(k0, k1):
        t1 = k * h
        t2 = t1 * t1
        t3 = t2 * t1
        if k:
            stage1(fn, m, d)                  # (the first one ran at the end of the last period)
        if viscous:
            viscous_qfrc(ct_link, cn_link, lay, dof_body, dof_kind, sensordata, xipos,
                         xanchor, xaxis, force, fq)
        for i in range(nv):
            applied[i] = fq[i] if viscous else 0.0
        if mode == COMPUTED_TORQUE:
            for i in range(nv):               # every generalised force but τ (qfrc_smooth's sum)
                b[i] = (passive[i] - bias[i]) + (fq[i] if viscous else cprev[i])
            for r in range(R):
                for j in range(K):
                    i = r * K + j
                    if literal:
                        x[r * nv_r + rv + j] = ext[0, i]
                    else:
                        x[r * nv_r + rv + j] = law_accel_at(coef, i, t1, t2, t3, k_p, k_d,
                                                            qpos[r * nq_r + rq + j],
                                                            qvel[r * nv_r + rv + j])
            pfl_torque(fn, m, d, M, idx, b, x, mx, lu, tau)
            if not _torque_ok(tau, limit):
                return TORQUE, k
            if faults:                        # after the guard: it checks the commanded torque
                actuator_faults(tau, gain, tlim, limp)
            for r in range(R):
                for j in range(K):
                    applied[r * nv_r + rv + j] += tau[r * K + j]
        else:
            for i in range(R * K):
                if mode == SERVO_JOINT_LAW:
                    qs, vs = sp_q[i], sp_qd[i]
                    ctrl[i] = servo_ctrl_at(qs, vs, ff[i])
                    acc = (ext[0, i] if literal else
                           law_accel_at(coef, i, t1, t2, t3, k_p, k_d, qs, vs))
                    sp_q[i], sp_qd[i] = setpoint_step(qs, vs, acc, h)
                else:
                    if literal:
                        qr, vr = ext[0, i], ext[1, i]
                    else:
                        qr, vr = reference_at(coef, i, t1, t2, t3)
                    ctrl[i] = servo_ctrl_at(qr, vr, ff[i])
        capi.call2(fn[capi.STEP2], m, d)
        if mode != COMPUTED_TORQUE:
            for i in range(R * K):
                tau[i] = act[i]               # MuJoCo's (clamped) servo torque of this step
            if not _torque_ok(tau, limit):
                return TORQUE, k
        if tracing:
            for r in range(R):
                for j in range(K):
                    trace[k, r * K + j] = x[r * nv_r + rv + j] if mode == COMPUTED_TORQUE else 0.0
            for i in range(R * K):
                trace[k, R * K + i] = tau[i]
            for i in range(nv):
                trace[k, 2 * R * K + i] = qacc[i]
        if not viscous:
            for i in range(nv):
                cprev[i] = constraint[i]
        if wnum[badqacc] != count0[0] or wnum[badctrl] != count0[1]:
            return WARNING, k                 # at its step
    if k1 < n:
        return OK, k1
    for i in range(R * K):
        torque_out[i] = tau[i]
    for i in range(warn_ids.shape[0]):
        if wnum[warn_ids[i]] > warn0[i]:
            return CHECK, n
    sq = sv = 0.0
    for i in range(qpos.shape[0]):
        sq += qpos[i] * qpos[i]
    for i in range(nv):
        sv += qvel[i] * qvel[i]
    if not (sq < 1e20 and sv < 1e20):         # NaN, inf or beyond MuJoCo's 1e10 bound
        return CHECK, n
    stage1(fn, m, d)
    estimate(lay, s_phi, weights, sensordata, xipos, cvel, qpos, qvel, t_end, est_state, angles,
             est_out)
    return OK, n
