"""The plant-side faults of the MuJoCo plant: actuators, joint locks, ground patches, pushes.

:class:`MujocoFaults` holds what :class:`.plant.MujocoPlant`'s fault methods set (the contract
of issue 14) and writes it where the physics reads it: the compiled loop's per-joint gain /
limit / limp arrays and its per-link viscous coefficients (kernel.SLOTS ``gain`` ..
``cn_link``), the servos' gains and force ranges, the joint-lock equalities of a lockable
scene (``d.eq_active``, ``d.eq_data``), ``model.pair_friction`` of the link-floor pairs and
``data.xfrc_applied``. Healthy, every one of them is what the plant had without this module,
so default runs are bit-identical. Physics and measured rigidity: docs/plant_faults.md.
"""

from __future__ import annotations

import mujoco
import numpy as np

from snake_mj.core.config import ConfigError
from snake_mj.core.ground import patch_index
from snake_mj.plants import fault_checks as checks
from snake_mj.plants.mujoco import kernel


class MujocoFaults:
    """Fault state of one :class:`.plant.MujocoPlant` (R robots, N links, K = N-1 joints)."""

    def __init__(self, plant):
        self.model, self.data, self.layout = plant.model, plant.data, plant.layout
        self.friction, self.servo, self._flags = plant.friction, plant.servo, plant._flags
        lay, m = self.layout, self.model
        R, N, K = lay.n_robots, lay.n_links, lay.n_joints
        self.shape = (R, K)
        self.gain, self.limit = np.ones(R * K), np.full(R * K, np.inf)
        self.limp = np.zeros(R * K)                  # 0 / 1: no actuator torque (limp or locked)
        self._limp_asked = np.zeros((R, K), dtype=bool)
        self.locked = np.zeros((R, K), dtype=bool)
        ids = [rb.id for rb in plant.scenario.formation.robots]
        self.lock_eq = None
        if m.neq:
            self.lock_eq = np.array([[m.equality(f"r{i}_lock{j + 1}").id for j in range(K)]
                                     for i in ids], dtype=np.int64)
            self.lock_jnt = np.array([[m.joint(f"r{i}_joint{j + 1}").id for j in range(K)]
                                      for i in ids], dtype=np.int64)
        self.patches: tuple = ()
        self.patch_of = np.full((R, N), -1, dtype=np.int64)
        self._bodies = lay.body0 + np.arange(R * N)
        if self.friction is None:
            self._pairs = np.array([m.pair(f"r{i}_link{n + 1}").id for i in ids for n in range(N)],
                                   dtype=np.int64)
            self.mu_nominal = m.pair_friction[self._pairs[0], :2].copy()
        self.force = np.zeros((R, 2))
        self.push_link = np.zeros(R, dtype=np.int64)
        if self.servo is not None:
            self._range0 = m.actuator_forcerange.copy()
        self.dirty = False                           # a fault method ran since the last clear()

    # -- actuators and locks --------------------------------------------------------------------

    def set_actuator_faults(self, gain, limit, limp) -> None:
        self.dirty = True
        gain, limit, limp = checks.actuator_faults(gain, limit, limp, self.shape)
        self.gain[:], self.limit[:] = gain.reshape(-1), limit.reshape(-1)
        self._limp_asked = limp
        self._apply_actuators()

    def lock_joints(self, locked) -> None:
        self.dirty = True
        locked = checks.joint_array("lock_joints(locked)", locked, self.shape, dtype=bool)
        if locked.any() and self.lock_eq is None:
            raise ConfigError("lock_joints: this MuJoCo scene has no joint locks; build the plant "
                              "with MujocoPlant(scenario, lockable=True)")
        d, m = self.data, self.model
        if self.lock_eq is not None:
            new, free = locked & ~self.locked, self.locked & ~locked
            for r, j in zip(*np.nonzero(new)):
                jnt = self.lock_jnt[r, j]
                q = d.qpos[m.jnt_qposadr[jnt]] - m.qpos0[m.jnt_qposadr[jnt]]
                m.eq_data[self.lock_eq[r, j], 0] = q      # held at its angle now
                d.eq_active[self.lock_eq[r, j]] = 1
            for r, j in zip(*np.nonzero(free)):
                d.eq_active[self.lock_eq[r, j]] = 0
        self.locked = locked
        self._apply_actuators()

    def _apply_actuators(self) -> None:
        """A locked joint's actuator is off as a limp one's (the lock takes any torque it would
        give: with an ideal lock the same motion, and none of the soft lock's give)."""
        off = self._limp_asked | self.locked
        self.limp[:] = off.reshape(-1)
        active = bool(off.any() or (self.gain != 1.0).any() or np.isfinite(self.limit).any())
        self._flags[kernel.F_FAULTS] = active
        if self.servo is None:
            return
        m, sv = self.model, self.servo
        kp, kv = sv.kp.reshape(-1), sv.kv.reshape(-1)   # the nominal gains (set_servo_gains')
        if active:
            g = np.where(off.reshape(-1), 0.0, self.gain)
            m.actuator_gainprm[:, 0] = kp * g
            m.actuator_biasprm[:, 1], m.actuator_biasprm[:, 2] = -(kp * g), -(kv * g)
            lim = np.minimum(self._range0[:, 1], self.limit)
            m.actuator_forcerange[:] = np.stack([-lim, lim], axis=1)
        else:                                         # exactly the numbers set_servo_gains writes
            m.actuator_gainprm[:, 0] = kp
            m.actuator_biasprm[:, 1], m.actuator_biasprm[:, 2] = -kp, -kv
            m.actuator_forcerange[:] = self._range0

    # -- ground -----------------------------------------------------------------------------------

    def set_ground_patches(self, patches) -> None:
        self.dirty = True
        keys = ("c_t", "c_n") if self.friction is not None else ("mu_t", "mu_n")
        self.patches = checks.ground_patches(patches, keys, "MuJoCo " + ("viscous" if
                                             self.friction is not None else "coulomb"))
        self.before_period()

    def before_period(self) -> None:
        """Which patch each link's centre of mass is in (positions of the current state, the
        period's start) and that patch's coefficients for every link (nominal off patches)."""
        if not self.patches:
            self.patch_of[:] = -1
        else:
            x = self.data.xipos[self._bodies]
            self.patch_of[:] = patch_index(self.patches, x[:, 0], x[:, 1]).reshape(self.patch_of.shape)
        self.refresh_ground()

    def refresh_ground(self) -> None:
        """Write each link's coefficients for :attr:`patch_of` (after a patch or nominal change)."""
        idx = self.patch_of.reshape(-1)
        if self.friction is not None:
            fr = self.friction
            fr.ct_link[:], fr.cn_link[:] = fr.c_t, fr.c_n
            for i in np.nonzero(idx >= 0)[0]:
                p = self.patches[idx[i]].friction
                fr.ct_link[i], fr.cn_link[i] = p["c_t"], p["c_n"]
        else:
            pf = self.model.pair_friction
            pf[self._pairs, 0], pf[self._pairs, 1] = self.mu_nominal
            for i in np.nonzero(idx >= 0)[0]:
                p = self.patches[idx[i]].friction
                pf[self._pairs[i], 0], pf[self._pairs[i], 1] = p["mu_t"], p["mu_n"]

    # -- pushes -----------------------------------------------------------------------------------

    def set_push(self, force, link) -> None:
        self.dirty = True
        lay = self.layout
        force, link = checks.push(force, link, lay.n_robots, lay.n_links)
        xf = self.data.xfrc_applied
        xf[self._bodies] = 0.0
        for r in range(lay.n_robots):
            xf[lay.body0 + r * lay.n_links + link[r], :2] = force[r]   # at the link's centre of mass
        self.force, self.push_link = force, link

    # -- all --------------------------------------------------------------------------------------

    def servo_gains_changed(self) -> None:
        """The plant's ``set_servo_gains`` wrote new nominal gains: scale them again."""
        if self.servo is not None and self._flags[kernel.F_FAULTS]:
            self._apply_actuators()

    def nominal_changed(self, new: dict[str, float]) -> None:
        """The plant's ``set_friction`` changed the nominal ground: rewrite the links off patches."""
        if self.friction is None:
            self.mu_nominal[:] = new["mu_t"], new["mu_n"]
        self.refresh_ground()

    def clear(self) -> None:
        """The healthy plant (after ``mj_resetData``: locks off, no xfrc_applied); nothing to do
        when no fault method ran since the last clear (the model holds no fault then)."""
        if not self.dirty:
            return
        R, K = self.shape
        self.lock_joints(np.zeros((R, K), dtype=bool))
        self.set_actuator_faults(gain=np.ones((R, K)), limit=np.full((R, K), np.inf),
                                 limp=np.zeros((R, K), dtype=bool))
        self.patches = ()
        self.before_period()
        self.data.xfrc_applied[self._bodies] = 0.0
        self.force[:], self.push_link[:] = 0.0, 0
        self.dirty = False
