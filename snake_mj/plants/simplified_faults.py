"""The plant-side faults of the simplified plant: joint gain loss, joint locks, ground patches
(per-robot friction) and pushes on the centre of mass (docs/plant_faults.md).

:func:`advance_faults` is :func:`snake_mj.plants.simplified.advance` with per-joint and
per-robot terms; the plant calls it instead of ``advance`` only while a fault is set, so a
healthy run runs the very code it ran before. Per joint (``mode``):

- ``NOMINAL``: the closed form of (13), as ``advance``;
- ``GAIN``: φ̈ = g ū (a gain g > 0 on the joint law): with e = φ - φ_ref,
  ë = (g - 1) φ̈_ref(τ) - g k_d ė - g k_p e, φ̈_ref linear in τ, solved exactly: the particular
  solution e_p = α + β τ (β = (g - 1) j / (g k_p), α = ((g - 1) a - g k_d β) / (g k_p), a, j the
  command's φ̈_ref, φ⃛_ref) plus exp(A_g τ) (e(0) - e_p(0)), A_g = [[0, 1], [-g k_p, -g k_d]];
- ``COAST``: g = 0, φ̈ = 0;
- ``LOCKED``: φ = the lock angle, φ̇ = 0.

Per robot: its row of the model's rate coefficients (a ground patch under its centre of mass
gives other c_t, c_n) and a force F (world x-y) [N] on its centre of mass, added to (8), (9)
as F·(cos θ, sin θ) / (N m) and F·(-sin θ, cos θ) / (N m).
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.core.simplified_model import body_rates, coupling_row

NOMINAL, GAIN, COAST, LOCKED = 0, 1, 2, 3
OK, DOMAIN, NON_FINITE, SHAPE = 0, 1, 2, 3   # as snake_mj.plants.simplified


@njit
def pushed_rates(th, vth, vt, vn, sg, kp, coef, fx, fy, inm):
    """:func:`body_rates` with the force (fx, fy) [N] on the centre of mass (``inm`` = 1/(N m))."""
    r = body_rates(th, vth, vt, vn, sg, kp, coef)
    if fx == 0.0 and fy == 0.0:
        return r
    c, s = math.cos(th), math.sin(th)
    return (r[0], r[1], r[2], r[3], r[4] + inm * (fx * c + fy * s),
            r[5] + inm * (fy * c - fx * s), r[6])


@njit
def _rk4(y, s0, sh, s1, k0, kh, k1, dt, coef, fx, fy, inm):
    """One RK4 step of the body states (as simplified._rk4_body, with the push)."""
    th, vth, px, py, vt, vn, pt = y
    h = 0.5 * dt
    if math.isinf(th):
        return False, y
    a = pushed_rates(th, vth, vt, vn, s0, k0, coef, fx, fy, inm)
    tb = th + h * a[0]
    if math.isinf(tb):
        return False, y
    b = pushed_rates(tb, vth + h * a[1], vt + h * a[4], vn + h * a[5], sh, kh, coef, fx, fy, inm)
    tc = th + h * b[0]
    if math.isinf(tc):
        return False, y
    c = pushed_rates(tc, vth + h * b[1], vt + h * b[4], vn + h * b[5], sh, kh, coef, fx, fy, inm)
    td = th + dt * c[0]
    if math.isinf(td):
        return False, y
    d = pushed_rates(td, vth + dt * c[1], vt + dt * c[4], vn + dt * c[5], s1, k1, coef, fx, fy, inm)
    w = dt / 6.0
    return True, (th + w * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
                  vth + w * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
                  px + w * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
                  py + w * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
                  vt + w * (a[4] + 2.0 * (b[4] + c[4]) + d[4]),
                  vn + w * (a[5] + 2.0 * (b[5] + c[5]) + d[5]),
                  pt + w * (a[6] + 2.0 * (b[6] + c[6]) + d[6]))


@njit
def advance_faults(x, phi_ref, phi_dot_ref, phi_ddot_ref, phi_dddot_ref, table, k_p, k_d,
                   mode, gain, gtab, lock_phi, coef, a_dbar, push, inm, dt):
    """One control period of the packed state x (R, 2(N-1) + 7) with faults: (status, new x).

    ``table``: simplified._period_table(k_p, k_d, dt, substeps); ``mode``, ``gain`` (R, N-1)
    per joint (module docstring), ``gtab`` (R, N-1, 2 substeps, 4) the exp(A_g τ) entries of
    GAIN joints at the stage times, ``lock_phi`` (R, N-1) LOCKED joints' φ [m]; ``coef``
    (R, 6) each robot's rate coefficients (SimplifiedModel.coefficients); ``push`` (R, 2) [N];
    ``inm`` (R,) each robot's 1/(N m) [1/kg].
    """
    n_r, w = x.shape
    k = (w - 7) // 2
    out = np.empty((n_r, w))
    if not (phi_ref.shape == phi_dot_ref.shape == phi_ddot_ref.shape == phi_dddot_ref.shape
            == (n_r, k)):
        return SHAPE, out
    n_stage = table.shape[0]
    sg = np.empty(n_stage + 1)
    kp = np.empty(n_stage + 1)
    phi = np.empty(k)
    v_phi = np.empty(k)
    h = dt / (n_stage // 2)
    for r in range(n_r):
        s = 0.0
        for i in range(k):
            s += x[r, i]
        sg[0] = s
        kp[0] = coupling_row(x[r, :k], x[r, k:2 * k], a_dbar)
        for st in range(n_stage):
            t1, t2, t3 = table[st, 0], table[st, 1], table[st, 2]
            s = 0.0
            for i in range(k):
                mo = mode[r, i]
                p, pd, a, j = phi_ref[r, i], phi_dot_ref[r, i], phi_ddot_ref[r, i], phi_dddot_ref[r, i]
                if mo == NOMINAL:
                    e00, e01, e10, e11 = table[st, 3], table[st, 4], table[st, 5], table[st, 6]
                    e0, ed0 = x[r, i] - p, x[r, k + i] - pd
                    phi[i] = p + t1 * pd + t2 * a + t3 * j + e00 * e0 + e01 * ed0
                    v_phi[i] = pd + t1 * a + t2 * j + e10 * e0 + e11 * ed0
                elif mo == GAIN:
                    g = gain[r, i]
                    gkp = g * k_p
                    beta = (g - 1.0) * j / gkp
                    alpha = ((g - 1.0) * a - g * k_d * beta) / gkp
                    e00, e01, e10, e11 = gtab[r, i, st, 0], gtab[r, i, st, 1], gtab[r, i, st, 2], gtab[r, i, st, 3]
                    e0, ed0 = x[r, i] - p - alpha, x[r, k + i] - pd - beta
                    phi[i] = (p + t1 * pd + t2 * a + t3 * j + alpha + beta * t1
                              + e00 * e0 + e01 * ed0)
                    v_phi[i] = pd + t1 * a + t2 * j + beta + e10 * e0 + e11 * ed0
                elif mo == COAST:
                    phi[i] = x[r, i] + t1 * x[r, k + i]
                    v_phi[i] = x[r, k + i]
                else:
                    phi[i] = lock_phi[r, i]
                    v_phi[i] = 0.0
                s += phi[i]
            sg[st + 1] = s
            kp[st + 1] = coupling_row(phi, v_phi, a_dbar)
        for i in range(k):
            out[r, i] = phi[i]
            out[r, k + i] = v_phi[i]
        b = 2 * k
        y = (x[r, b], x[r, b + 1], x[r, b + 2], x[r, b + 3], x[r, b + 4], x[r, b + 5], x[r, b + 6])
        fx, fy = push[r, 0], push[r, 1]
        for st in range(0, n_stage, 2):
            ok, y = _rk4(y, sg[st], sg[st + 1], sg[st + 2], kp[st], kp[st + 1], kp[st + 2], h,
                         coef[r], fx, fy, inm[r])
            if not ok:
                return DOMAIN, out
        for i in range(7):
            out[r, b + i] = y[i]
    for r in range(n_r):
        for i in range(w):
            if not math.isfinite(out[r, i]):
                return NON_FINITE, out
    return OK, out


class SimplifiedFaults:
    """Fault state of one simplified plant (R robots, K = N-1 joints) and the arguments of
    :func:`advance_faults`; ``active`` says whether the plant must call it."""

    def __init__(self, n_robots: int, n_joints: int):
        R, K = n_robots, n_joints
        self.shape = (R, K)
        self.gain = np.ones((R, K))
        self.locked = np.zeros((R, K), dtype=bool)
        self.lock_phi = np.zeros((R, K))
        self.mode = np.zeros((R, K), dtype=np.int64)
        self.patches: tuple = ()
        self.patch_of = np.full((R, 1), -1, dtype=np.int64)
        self.push = np.zeros((R, 2))
        self.active = False
        self._gtab_key, self._gtab = None, None

    def update(self) -> None:
        """:attr:`mode` and :attr:`active` from the faults set."""
        self.mode[:] = np.where(self.gain == 1.0, NOMINAL, np.where(self.gain == 0.0, COAST, GAIN))
        self.mode[self.locked] = LOCKED
        self.active = bool(self.mode.any() or self.patches or self.push.any())

    def gain_tables(self, table_of, k_p: float, k_d: float, dt: float, substeps: int) -> np.ndarray:
        """(R, K, 2 substeps, 4) exp(A_g τ) entries of the GAIN joints (``table_of`` is
        simplified._period_table, cached per gain); zeros elsewhere."""
        key = (k_p, k_d, dt, substeps, self.mode.tobytes(), self.gain.tobytes())
        if key == self._gtab_key:
            return self._gtab
        out = np.zeros(self.shape + (2 * substeps, 4))
        gain_joints = self.mode == GAIN
        if gain_joints.any() and not k_p > 0:
            raise ValueError(f"a joint gain fault needs the command's k_p > 0, got {k_p!r}")
        for g in np.unique(self.gain[gain_joints]):
            out[gain_joints & (self.gain == g)] = table_of(g * k_p, g * k_d, dt, substeps)[:, 3:]
        self._gtab_key, self._gtab = key, out
        return out

    def clear(self) -> None:
        R, K = self.shape
        self.gain[:], self.locked[:], self.lock_phi[:], self.push[:] = 1.0, False, 0.0, 0.0
        self.patches = ()
        self.patch_of[:] = -1
        self.update()
