"""Ground friction of the MuJoCo plant: the viscous law (paper, Liljebäck), as generalised forces.

``mujoco.friction = "viscous"``: on every link, at its centre of mass,
f_i = -R_i diag(c_t, c_n) R_iᵀ v_i = -c_n v_i + (c_n - c_t)(t_i·v_i) t_i, evaluated every
physics step from the link sensors and applied as the generalised forces Σ_i J_iᵀ f_i through
``qfrc_applied`` (:func:`viscous_qfrc`, one backward pass over each chain). ``"coulomb"``
needs nothing here: the capsule-floor contacts of the scene carry it. docs/mujoco_plant.md.
"""

from __future__ import annotations

import mujoco
import numpy as np

from snake_mj.core.compiled import njit
from snake_mj.plants.mujoco.mjcf import L_AXIS, L_BODY0, L_N, L_NV, L_R, L_VEL, Layout

SLIDE, HINGE = 0, 1


@njit
def viscous_qfrc(ct_link, cn_link, lay, dof_body, dof_kind, sensordata, xipos, xanchor, xaxis,
                 force, qfrc):
    """The viscous law on every link (``force`` (R N, 3) [N], world frame) and its generalised
    forces ``qfrc`` (nv,) = Σ_i J_iᵀ f_i, J_i the Jacobian of link i's centre of mass.

    ``ct_link``, ``cn_link`` (R N,): each link's c_t, c_n [kg/s] (robot-major, tail first; all
    the nominal ones on a uniform ground, a ground patch's under a link on it).

    ``lay``: :meth:`.mjcf.Layout.packed`. Each robot is a serial chain of bodies (dofs
    ``r nv_r ...``):
    walking from the head, F = Σ f_i and T = Σ x_i × f_i over the links beyond a joint give a
    slide's force a·F and a hinge's a·(T - p × F) (axis a, anchor p: ``xaxis``, ``xanchor``,
    one dof per joint, joint id = dof id). ``dof_body`` (nv_r,): the link (0-based) each dof of a
    robot moves; ``dof_kind``: SLIDE or HINGE. Link velocity and axis from the sensors at
    sensors of ``sensordata`` (after the velocity stage).
    """
    n_robots, n_links, body0 = lay[L_R], lay[L_N], lay[L_BODY0]
    nv_r, vel_adr, axis_adr = lay[L_NV], lay[L_VEL], lay[L_AXIS]
    for r in range(n_robots):
        fx = fy = fz = 0.0
        tx = ty = tz = 0.0
        j = nv_r - 1
        for i in range(n_links - 1, -1, -1):
            link = r * n_links + i
            c_n = cn_link[link]
            dc = c_n - ct_link[link]
            v = vel_adr + 3 * link
            a = axis_adr + 3 * link
            tv = (sensordata[a] * sensordata[v] + sensordata[a + 1] * sensordata[v + 1]
                  + sensordata[a + 2] * sensordata[v + 2]) * dc
            f0 = sensordata[v] * -c_n + tv * sensordata[a]
            f1 = sensordata[v + 1] * -c_n + tv * sensordata[a + 1]
            f2 = sensordata[v + 2] * -c_n + tv * sensordata[a + 2]
            force[link, 0], force[link, 1], force[link, 2] = f0, f1, f2
            b = body0 + link
            x0, x1, x2 = xipos[b, 0], xipos[b, 1], xipos[b, 2]
            fx += f0
            fy += f1
            fz += f2
            tx += x1 * f2 - x2 * f1
            ty += x2 * f0 - x0 * f2
            tz += x0 * f1 - x1 * f0
            while j >= 0 and dof_body[j] == i:
                dof = r * nv_r + j
                ax, ay, az = xaxis[dof, 0], xaxis[dof, 1], xaxis[dof, 2]
                if dof_kind[j] == SLIDE:
                    qfrc[dof] = ax * fx + ay * fy + az * fz
                else:
                    px, py, pz = xanchor[dof, 0], xanchor[dof, 1], xanchor[dof, 2]
                    qfrc[dof] = (ax * (tx - (py * fz - pz * fy)) + ay * (ty - (pz * fx - px * fz))
                                 + az * (tz - (px * fy - py * fx)))
                j -= 1


class ViscousFriction:
    """The viscous ground friction of every link of every robot (see the module docstring).

    Attributes after :meth:`apply` (or a plant step):
      force: (R, N, 3) the link forces [N] (world frame).
      qfrc: (nv,) their generalised forces.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout,
                 c_t: float, c_n: float):
        if layout.root != "planar":
            raise ValueError("viscous friction needs the planar-root scene (no gravity, no contacts)")
        self.c_t, self.c_n = float(c_t), float(c_n)
        R, N, nv_r = layout.n_robots, layout.n_links, layout.nv_r
        self.ct_link = np.full(R * N, self.c_t)
        """(R N,) c_t of each link this period [kg/s] (the plant fills it: ground patches)."""
        self.cn_link = np.full(R * N, self.c_n)
        kinds = {int(mujoco.mjtJoint.mjJNT_SLIDE): SLIDE, int(mujoco.mjtJoint.mjJNT_HINGE): HINGE}
        if (model.njnt != model.nv or (model.jnt_dofadr != np.arange(model.nv)).any()
                or any(int(t) not in kinds for t in model.jnt_type)):
            raise ValueError("viscous friction needs one slide or hinge dof per joint")
        body = model.jnt_bodyid.reshape(R, nv_r) - layout.body0 - N * np.arange(R)[:, None]
        if (body != body[0]).any() or (np.diff(body[0]) < 0).any():
            raise ValueError("viscous friction: every robot must be the same serial chain")
        self.dof_body = body[0].astype(np.int64)
        self.dof_kind = np.array([kinds[int(t)] for t in model.jnt_type[:nv_r]], dtype=np.int64)
        self.layout, self.data = layout, data
        self.force = np.zeros((R, N, 3))
        self.qfrc = np.zeros(model.nv)
        self._flat_force = self.force.reshape(R * N, 3)

    def args(self) -> tuple:
        """The arguments of :func:`viscous_qfrc` for this scene, up to (not including)
        ``force`` and ``qfrc``."""
        d = self.data
        return (self.ct_link, self.cn_link, self.layout.packed(), self.dof_body, self.dof_kind,
                d.sensordata, d.xipos, d.xanchor, d.xaxis)

    def apply(self) -> None:
        """Evaluate the law on the current sensors (after the velocity stage) into
        :attr:`force`, :attr:`qfrc` and ``qfrc_applied`` (which it overwrites)."""
        viscous_qfrc(*self.args(), self._flat_force, self.qfrc)
        self.data.qfrc_applied[:] = self.qfrc


def link_force(c_t: float, c_n: float, angle, velocity) -> np.ndarray:
    """The friction law for links at absolute ``angle`` [rad] with centre ``velocity`` (..., 2)
    [m/s]: f = -R diag(c_t, c_n) Rᵀ v, (..., 2) [N]. Reference form for tests and documents."""
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(velocity)
    vt = c * v[..., 0] + s * v[..., 1]
    vn = -s * v[..., 0] + c * v[..., 1]
    return np.stack([-c_t * vt * c + c_n * vn * s, -c_t * vt * s - c_n * vn * c], axis=-1)
