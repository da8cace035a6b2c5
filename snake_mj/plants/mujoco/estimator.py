"""The reduced-state estimator: the simplified model's coordinates from MuJoCo's full state.

Evaluated once per control step on the current ``mjData`` (position and velocity stages and
sensors up to date), for every robot, links numbered tail (1) to head (N), by the compiled
:func:`estimate` (which the plant loop runs at the end of every control period): p and the
centre-of-mass velocity mass-weighted over the links, θ the mean chained link angle unwrapped
against the previous estimate, v_θ the mean link angular rate, (v_t, v_n) in the heading
frame, φ = JointMap.to_phi(q), p_t the trapezoidal integral of v_t. Definitions, and the gait
sway these carry on a rotational snake: docs/mujoco_plant.md.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.core.interface import ReducedState
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco.mjcf import (L_AXIS, L_BODY0, L_N, L_NQ, L_NV, L_R, L_ROOT_NQ,
                                         L_ROOT_NV, L_VEL, Layout)

TWO_PI = 2.0 * math.pi


def wrap(a):
    """Angle(s) wrapped to [-π, π)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@njit
def pairwise_sum(x, n):
    """Σ x[:n] added in numpy's order (its pairwise summation), so that the sums equal
    numpy's ``sum`` bit for bit."""
    if n < 8:
        s = 0.0
        for i in range(n):
            s += x[i]
        return s
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
        i = 8
        while i < n - n % 8:
            r0 += x[i]
            r1 += x[i + 1]
            r2 += x[i + 2]
            r3 += x[i + 3]
            r4 += x[i + 4]
            r5 += x[i + 5]
            r6 += x[i + 6]
            r7 += x[i + 7]
            i += 8
        s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            s += x[i]
            i += 1
        return s
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(x, n2) + pairwise_sum(x[n2:], n - n2)


# estimator state (3 R + 2,): theta (R), p_t (R), v_t (R) of the last estimate, its time, and
# whether there is one; outputs (2 R (N-1) + 7 R,): φ, v_φ, θ, v_θ, p_x, p_y, v_t, v_n, p_t
S_T, S_HAS = 0, 1


@njit
def link_poses_into(xipos, angles, theta, out):
    """Link centre poses (R, N, 3) into ``out``: x, y of ``xipos`` (R, N, 3) [m] and the chained
    link ``angles`` (R, N) [rad] shifted by the multiple of 2π that puts their mean on the branch
    of the heading ``theta`` (R,)."""
    n_robots, n_links = angles.shape
    for r in range(n_robots):
        mean = 0.0
        for i in range(n_links):
            mean += angles[r, i]
        k = np.round((theta[r] - mean / n_links) * (0.5 / math.pi))
        for i in range(n_links):
            out[r, i, 0] = xipos[r, i, 0]
            out[r, i, 1] = xipos[r, i, 1]
            out[r, i, 2] = angles[r, i] + (2.0 * math.pi) * k


@njit
def estimate(lay, s_phi, w, sensordata, xipos, cvel, qpos, qvel, time, state, angles, out):
    """The reduced state of every robot at ``time`` [s] into ``out`` (see above), the chained
    link angles into ``angles`` (R, N); advances ``state``. ``w`` (R, N): link mass fractions;
    ``s_phi``: φ per q (JointMap); ``lay``: :meth:`.mjcf.Layout.packed`."""
    R, N, body0 = lay[L_R], lay[L_N], lay[L_BODY0]
    K = N - 1
    vel, axis = lay[L_VEL], lay[L_AXIS]
    inv_n = 1.0 / N
    tmp = np.empty(N)
    o_th, o_vth, o_px = 2 * R * K, 2 * R * K + R, 2 * R * K + 2 * R
    o_py, o_vt, o_vn, o_pt = o_px + R, o_px + 2 * R, o_px + 3 * R, o_px + 4 * R
    has, t_prev = state[3 * R + S_HAS], state[3 * R + S_T]
    for r in range(R):
        a = axis + 3 * r * N
        a0 = math.atan2(sensordata[a + 1], sensordata[a])
        prev, cum = a0, 0.0
        angles[r, 0] = a0
        for i in range(1, N):
            ai = math.atan2(sensordata[a + 3 * i + 1], sensordata[a + 3 * i])
            dd = ai - prev + math.pi
            dd %= TWO_PI
            cum += dd - math.pi                   # chained: the wrapped differences
            angles[r, i] = cum + a0
            prev = ai
        raw = pairwise_sum(angles[r], N) * inv_n
        ref = state[r]
        theta = ref + ((raw - ref + math.pi) % TWO_PI - math.pi)
        px = py = vx = vy = 0.0
        for i in range(N):
            b = body0 + r * N + i
            v = vel + 3 * (r * N + i)
            px += w[r, i] * xipos[b, 0]
            py += w[r, i] * xipos[b, 1]
            vx += w[r, i] * sensordata[v]
            vy += w[r, i] * sensordata[v + 1]
        c, s = math.cos(theta), math.sin(theta)
        vt = c * vx + s * vy
        vn = c * vy - s * vx
        pt = state[R + r]
        if has != 0.0:
            pt = pt + 0.5 * (time - t_prev) * (state[2 * R + r] + vt)
        state[r], state[R + r], state[2 * R + r] = theta, pt, vt
        out[o_th + r], out[o_px + r], out[o_py + r] = theta, px, py
        out[o_vt + r], out[o_vn + r], out[o_pt + r] = vt, vn, pt
        for i in range(N):
            tmp[i] = cvel[body0 + r * N + i, 2]
        out[o_vth + r] = pairwise_sum(tmp, N) * inv_n
        q0, v0 = r * lay[L_NQ] + lay[L_ROOT_NQ], r * lay[L_NV] + lay[L_ROOT_NV]
        for j in range(K):
            out[r * K + j] = s_phi * qpos[q0 + j]
            out[R * K + r * K + j] = s_phi * qvel[v0 + j]
    state[3 * R + S_T], state[3 * R + S_HAS] = time, 1.0


class Estimator:
    """Reduced state of every robot from ``mjData`` (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                 joint_map: JointMap):
        self.layout, self.joint_map, self.data = layout, joint_map, data
        R, N = layout.n_robots, layout.n_links
        b = layout.bodies
        self._xipos = data.xipos[b].reshape(R, N, 3)
        mass = model.body_mass[b].reshape(R, N)
        self.weights = mass / mass.sum(-1, keepdims=True)
        self.state = np.zeros(3 * R + 2)
        self.angles = np.zeros((R, N))
        self._lay = layout.packed()
        self.s_phi = float(joint_map.length / joint_map.sign)
        """φ per q (the joint map's inverse)."""
        self._size = 2 * R * (N - 1) + 7 * R
        self._cut = (2 * R * (N - 1), (2, R, N - 1), (7, R))

    @property
    def theta(self) -> np.ndarray:
        """(R,) the last heading (what the next estimate is unwrapped against) [rad]."""
        return self.state[:self.layout.n_robots]

    @theta.setter
    def theta(self, value) -> None:
        self.state[:self.layout.n_robots] = value

    @property
    def pt(self) -> np.ndarray:
        R = self.layout.n_robots
        return self.state[R:2 * R]

    def args(self) -> tuple:
        """The arguments of :func:`estimate` up to ``time`` (exclusive)."""
        d = self.data
        return (self._lay, self.s_phi, self.weights, d.sensordata, d.xipos, d.cvel, d.qpos,
                d.qvel)

    def new_output(self) -> np.ndarray:
        """A fresh output buffer of :func:`estimate` (the state's arrays are views of it)."""
        return np.empty(self._size)

    def state_of(self, out: np.ndarray) -> ReducedState:
        """The :class:`ReducedState` held in an output buffer of :func:`estimate` (views)."""
        cut, joints, rest = self._cut
        a, b = out[:cut].reshape(joints), out[cut:].reshape(rest)
        return ReducedState(a[0], a[1], b[0], b[1], b[2], b[3], b[4], b[5], b[6])

    def reset(self, theta0: np.ndarray, time: float = 0.0) -> ReducedState:
        """Start a run: heading unwrapped against ``theta0``, p_t = 0."""
        self.state[:] = 0.0
        self.theta = theta0
        return self.update(time)

    def update(self, time: float) -> ReducedState:
        """The reduced state at ``time`` [s] (advances the p_t integral from the last call)."""
        out = self.new_output()
        estimate(*self.args(), float(time), self.state, self.angles, out)
        return self.state_of(out)

    def link_poses(self) -> np.ndarray:
        """(R, N, 3) link centre poses (x, y, absolute angle) at the last :meth:`update`,
        angles continuous around θ (the chained angles shifted by the multiple of 2π that puts
        their mean on θ's branch)."""
        out = np.empty(self._xipos.shape)
        link_poses_into(self._xipos, self.angles, self.theta, out)
        return out
