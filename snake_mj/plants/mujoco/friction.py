"""Ground friction of the MuJoCo plant.

``mujoco.friction = "viscous"`` is the paper's friction law (Liljebäck's model): on every link,
at its centre of mass,

    f_i = -R_i diag(c_t, c_n) R_iᵀ v_i

with R_i the link's planar rotation (first column along the link, towards the head), v_i the
planar velocity of the link's centre of mass, c_t / c_n the coefficients along / across the
link (``robot.c_t``, ``robot.c_n``). MuJoCo has no such law (its fluid model is quadratic /
not anisotropic-linear), so :class:`ViscousFriction` evaluates it every physics step, after
``mj_step1`` (positions and velocities of the step) and before ``mj_step2``, and the plant
applies it as forces at the link centres through ``xfrc_applied`` (explicit in velocity, like any
force MuJoCo's semi-implicit Euler sees at the start of a step).

The link velocities and axes come from per-link ``framelinvel`` / ``framexaxis`` sensors
of the scene (objtype body: the link's centre of mass and inertial frame), which MuJoCo
evaluates inside ``mj_step1``; the forces go into ``xfrc_applied`` (a force at the body's
centre of mass), which MuJoCo maps to generalised forces (Σ_i J_iᵀ f_i) in C. Written as
f_i = -c_n v_i - (c_t - c_n)(t_i·v_i) t_i (t_i the unit link axis) the law is a handful of
vectorised operations per physics step for all links of all robots.

``"coulomb"`` needs nothing here: the capsule-floor ``<pair>`` contacts of the scene carry it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from snake_mj.plants.mujoco.mjcf import Layout


class ViscousFriction:
    """The viscous ground friction of every link of every robot.

    Holds numpy views of ``mjData`` (sensors, ``xfrc_applied``) taken once, and a buffer:
    :meth:`apply` allocates almost nothing.

    Attributes after :meth:`apply`:
      velocity: (R, N, 3) view of the link centre velocities [m/s] (sensors).
      axis: (R, N, 3) view of the link axes (sensors).
      force: (R, N, 3) view of the friction forces in ``xfrc_applied`` [N] (world frame).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                 c_t: float, c_n: float):
        if layout.root != "planar":
            raise ValueError("viscous friction needs the planar-root scene (no gravity, no contacts)")
        self.c_t, self.c_n = float(c_t), float(c_n)
        R, N = layout.n_robots, layout.n_links
        self.velocity = layout.link_velocity(data)
        self.axis = layout.link_axis(data)
        # planar scene: v_z = t_z = 0, so the 3-vector form is the planar law
        self.force = data.xfrc_applied[layout.bodies].reshape(R, N, 6)[:, :, :3]
        self._v4 = self.velocity.reshape(R * N, 3, 1)
        self._t4 = self.axis.reshape(R * N, 1, 3)
        self._tv = np.zeros((R, N, 1))
        self._tmp = np.zeros((R, N, 3))

    def apply(self) -> None:
        """Evaluate the law on the current sensors (after the velocity stage) into
        ``xfrc_applied``: f = -c_n v + (c_n - c_t)(t·v) t."""
        tv, tmp = self._tv, self._tmp
        np.matmul(self._t4, self._v4, out=tv.reshape(-1, 1, 1))   # t·v per link
        tv *= self.c_n - self.c_t
        np.multiply(tv, self.axis, out=tmp)
        np.multiply(self.velocity, -self.c_n, out=self.force)
        self.force += tmp


def link_force(c_t: float, c_n: float, angle, velocity) -> np.ndarray:
    """The friction law for links at absolute ``angle`` [rad] with centre ``velocity`` (..., 2)
    [m/s]: f = -R diag(c_t, c_n) Rᵀ v, (..., 2) [N]. Reference form for tests and documents."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(velocity)
    vt = c * v[..., 0] + s * v[..., 1]
    vn = -s * v[..., 0] + c * v[..., 1]
    return np.stack([-c_t * vt * c + c_n * vn * s, -c_t * vt * s - c_n * vn * c], axis=-1)
