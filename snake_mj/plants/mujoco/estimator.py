"""The reduced-state estimator: the simplified model's coordinates from MuJoCo's full state.

Evaluated once per control step on the current ``mjData`` (position and velocity stages and
sensors up to date: the plant runs them after every period), for every robot (leading axis R),
with links numbered tail (1) to head (N). Link centre velocities and link axes come from the
scene's per-link ``framelinvel`` / ``framexaxis`` sensors, positions from ``xipos``, angular
rates from ``cvel``:

- p = (p_x, p_y): mass-weighted mean of the link centres of mass [m].
- θ: mean of the absolute link angles θ_i [rad]. θ_i is the angle of link i's axis (tail →
  head) projected on the floor, counter-clockwise from +x. The links are chained (θ_{i+1} =
  θ_i + wrap(θ_{i+1} - θ_i)) so the mean never straddles the ±π cut, and the mean is unwrapped
  against the previous estimate (θ_k = θ_{k-1} + wrap(θ_raw - θ_{k-1})): θ is continuous over
  any number of turns (the first estimate is unwrapped against the scenario's theta0).
- v_θ: mean link angular velocity about +z [rad/s].
- v_t, v_n: the centre-of-mass velocity (mass-weighted mean of the link centre velocities)
  in the heading frame: v_t along (cos θ, sin θ) (towards the head), v_n along (-sin θ, cos θ)
  [m/s].
- φ, v_φ = JointMap.to_phi(q, q̇), q_i = θ_{i+1} - θ_i the hinge angles [m, m/s].
- p_t: running integral of v_t (trapezoidal over the control period), 0 at reset [m].

On a rotational snake these are not the simplified model's smooth states: with the paper's
gait the mean link angle, v_θ and v_n sway at the gait frequency, where the simplified model
(ēᵀφ ≡ 0 for (N-1)δ = 360°) has none. The estimator reports them as they are; README
"Transfer" gives the sway amplitudes and what they do to the controller.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from snake_mj.core.interface import ReducedState
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco.mjcf import Layout


def wrap(a):
    """Angle(s) wrapped to [-π, π)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class Estimator:
    """Reduced state of every robot from ``mjData`` (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                 joint_map: JointMap):
        self.layout, self.joint_map = layout, joint_map
        R, N = layout.n_robots, layout.n_links
        b = layout.bodies
        self._xipos = data.xipos[b].reshape(R, N, 3)
        self._vel = layout.link_velocity(data)
        self._axis = layout.link_axis(data)
        self._cvel = data.cvel[b].reshape(R, N, 6)
        mass = model.body_mass[b].reshape(R, N)
        self._w = (mass / mass.sum(-1, keepdims=True))[:, None, :]   # (R, 1, N)
        self._inv_n = 1.0 / N
        self._angles = np.zeros((R, N))
        self._q = data.qpos.reshape(R, layout.nq_r)[:, layout.root_nq:]
        self._qd = data.qvel.reshape(R, layout.nv_r)[:, layout.root_nv:]
        self.theta = np.zeros(R)
        self.pt = np.zeros(R)
        self._vt = np.zeros(R)
        self._t = 0.0

    # -- pieces ---------------------------------------------------------------------------------

    def link_angles(self) -> np.ndarray:
        """(R, N) absolute link angles, chained from link 1 (link 1 in [-π, π])."""
        ax = self._axis
        a = np.arctan2(ax[:, :, 1], ax[:, :, 0])
        d = a[:, 1:] - a[:, :-1]
        d += np.pi
        d %= 2.0 * np.pi
        d -= np.pi                                   # wrapped differences
        np.cumsum(d, axis=1, out=d)
        d += a[:, :1]
        a[:, 1:] = d
        return a

    def link_velocities(self) -> np.ndarray:
        """(R, N, 3) linear velocities of the link centres of mass [m/s] (world frame)."""
        return self._vel.copy()

    def heading(self, reference: np.ndarray) -> np.ndarray:
        """θ (R,) unwrapped against ``reference`` (R,); keeps the link angles for
        :meth:`link_poses`."""
        self._angles = self.link_angles()
        raw = self._angles.sum(-1) * self._inv_n
        return reference + wrap(raw - reference)

    # -- the estimate ---------------------------------------------------------------------------

    def reset(self, theta0: np.ndarray, time: float = 0.0) -> ReducedState:
        """Start a run: heading unwrapped against ``theta0``, p_t = 0."""
        self.theta = np.asarray(theta0, dtype=float).copy()
        self.pt = np.zeros_like(self.theta)
        self._t = time
        self._vt = None
        return self.update(time)

    def update(self, time: float) -> ReducedState:
        """The reduced state at ``time`` [s] (advances the p_t integral from the last call)."""
        theta = self.heading(self.theta)
        w = self._w
        p = np.matmul(w, self._xipos)[:, 0, :]       # (R, 3) mass-weighted centre
        v = np.matmul(w, self._vel)[:, 0, :]
        px, py, vx, vy = p[:, 0], p[:, 1], v[:, 0], v[:, 1]
        c, s = np.cos(theta), np.sin(theta)
        vt = c * vx + s * vy
        vn = c * vy - s * vx
        v_theta = self._cvel[:, :, 2].sum(-1) * self._inv_n
        if self._vt is not None:
            self.pt = self.pt + 0.5 * (time - self._t) * (self._vt + vt)
        self._vt, self._t, self.theta = vt, time, theta
        s_ = self.joint_map.length / self.joint_map.sign
        return ReducedState(phi=s_ * self._q, v_phi=s_ * self._qd, theta=theta.copy(),
                            v_theta=v_theta, px=px, py=py, vt=vt, vn=vn, pt=self.pt.copy())

    def link_poses(self) -> np.ndarray:
        """(R, N, 3) link centre poses (x, y, absolute angle) at the last :meth:`update`,
        angles continuous around θ (the chained angles shifted by the multiple of 2π that puts
        their mean on θ's branch)."""
        out = np.empty(self._xipos.shape)
        out[:, :, :2] = self._xipos[:, :, :2]
        ang = self._angles
        k = np.round((self.theta - ang.sum(-1) * self._inv_n) * (0.5 / math.pi))
        np.add(ang, (2.0 * math.pi) * k[:, None], out=out[:, :, 2])
        return out
