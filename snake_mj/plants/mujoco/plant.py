"""The MuJoCo full-dynamics plant: N-link rotational snakes driven by the paper's controller.

:class:`MujocoPlant` implements :class:`~snake_mj.plants.base.Plant`: per control period one
call of the compiled loop (kernel.py) runs the ``dt / timestep`` physics steps (friction,
actuation, checks, mj_step2) and the estimator; this class sets it up and raises what it
reports. The physics step, divergence checks and design notes: docs/mujoco_plant.md.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from snake_mj.core.compiled import warm
from snake_mj.core.config import ConfigError, Scenario
from snake_mj.core.interface import InitialState, JointCommand, ReducedState
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.base import PlantDiverged, merged_friction, per_robot
from snake_mj.plants.mujoco import capi, kernel
from snake_mj.plants.mujoco.actuation import ComputedTorque, JointLaw, JointLawSetPoint, Servo
from snake_mj.plants.mujoco.estimator import Estimator
from snake_mj.plants.mujoco.fault_state import MujocoFaults
from snake_mj.plants.mujoco.friction import ViscousFriction
from snake_mj.plants.mujoco.mjcf import Layout, SnakeGeometry, scene_spec, tail_pose

_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)
_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
             mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL,
             mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)
_MODES = {("computed_torque", "joint_law"): kernel.COMPUTED_TORQUE,
          ("computed_torque", "reference"): kernel.COMPUTED_TORQUE,
          ("servo", "joint_law"): kernel.SERVO_JOINT_LAW,
          ("servo", "reference"): kernel.SERVO_REFERENCE}


class MujocoPlant:
    """``R`` snakes in one MuJoCo scene; see the module docstring.

    On the same MjModel (no recompile, each kept over :meth:`reset`): the start
    (``reset(initial)``), the ground friction (:meth:`set_friction`), the link masses
    (:meth:`set_link_mass`), the servo gains (:meth:`set_servo_gains`). The scene's structure
    needs a new plant (one compile): ``robot.n_links``, ``link_length``, ``mujoco.link_radius``,
    the robots, ``mujoco.friction`` (planar root and forces, or free root and contacts),
    ``mujoco.actuation`` (actuators or none) and ``servo_setpoint`` (the kernel's mode),
    ``mujoco.timestep``.

    Attributes:
      model, data: the MuJoCo model and data (read them, do not step them from outside).
      layout: where each robot's bodies and coordinates are (:class:`.mjcf.Layout`).
      joint_map: the φ <-> q map.
      torque: (R, N-1) hinge torques of the last physics step [N m].
    """

    name = "mujoco"

    def __init__(self, scenario: Scenario, *, lockable: bool | None = None):
        self.scenario = scenario
        mj = scenario.mujoco
        self.friction_model, self.actuation = mj.friction, mj.actuation
        self.joint_map = JointMap.from_scenario(scenario)
        self.geometry = SnakeGeometry.from_scenario(scenario)
        self.lockable = has_lock_faults(scenario) if lockable is None else bool(lockable)
        self.spec = scene_spec(scenario, lockable=self.lockable)
        try:
            self.model = self.spec.compile()
        except ValueError as exc:  # values each valid alone that MuJoCo cannot build
            raise ConfigError(f"mujoco: the scenario's model does not compile ({' '.join(str(exc).split())}); "
                              "check robot.link_mass, robot.link_length and mujoco.link_radius") from None
        self.data = mujoco.MjData(self.model)
        robots = scenario.formation.robots
        self.layout = Layout.of(self.model, [rb.id for rb in robots], scenario.robot.n_links)
        lay, m, d = self.layout, self.model, self.data
        R, K = lay.n_robots, lay.n_joints
        self.h = float(m.opt.timestep)
        self.n_sub = int(round(scenario.simulation.dt / self.h))
        self._q = d.qpos.reshape(R, lay.nq_r)[:, lay.root_nq:]
        self._qd = d.qvel.reshape(R, lay.nv_r)[:, lay.root_nv:]
        self.friction = (ViscousFriction(m, d, lay, scenario.robot.c_t, scenario.robot.c_n)
                         if self.friction_model == "viscous" else None)
        self.pfl = ComputedTorque(m, d, lay) if self.actuation == "computed_torque" else None
        self.law = JointLaw(self.joint_map, R, K)
        self.servo = Servo(m, d, lay) if self.actuation == "servo" else None
        self.setpoint = (JointLawSetPoint(R, K)
                         if self.servo is not None and mj.servo_setpoint == "joint_law" else None)
        self.max_torque = mj.max_torque
        self.estimator = Estimator(m, d, lay, self.joint_map)
        self.theta0 = np.array([math.radians(rb.theta0_deg) for rb in robots])
        self.torque = np.zeros((R, K))
        self.time = 0.0
        self._warn_ids = np.array([int(w) for w in _WARNINGS], dtype=np.int64)
        self._warn_number = self.data.warning.number      # a live view of the counters
        self._warn0 = np.zeros(len(_WARNINGS), dtype=np.int64)
        self._state: ReducedState | None = None
        self._setup_kernel(_MODES[self.actuation, mj.servo_setpoint])
        warm("mujoco plant", self._warm_up)
        self.reset()

    def _setup_kernel(self, mode: int) -> None:
        """The address table of :func:`.kernel.run_period`: mjData's arrays and the buffers."""
        lay, m, d, K_ = self.layout, self.model, self.data, kernel
        R, K, nv = lay.n_robots, lay.n_joints, m.nv
        self._flags = np.zeros(K_.N_FLAGS, dtype=np.int64)
        self._flags[[K_.F_MODE, K_.F_VISCOUS, K_.F_BADQACC, K_.F_BADCTRL]] = (
            mode, self.friction is not None, _BADQACC, _BADCTRL)
        self._consts = consts = np.zeros(3)
        consts[K_.C_LIMIT], consts[K_.C_S_LAW] = self.max_torque, self.law.s
        consts[K_.C_S_PHI] = self.estimator.s_phi
        slots = dict(fn=capi.FN, m=m._address, d=d._address, flags=self._flags, consts=consts,
                     lay=lay.packed(), qpos=d.qpos, qvel=d.qvel, applied=d.qfrc_applied,
                     mass=d.M, passive=d.qfrc_passive, bias=d.qfrc_bias,
                     constraint=d.qfrc_constraint, qacc=d.qacc, sensor=d.sensordata,
                     ctrl=d.ctrl, act=d.actuator_force, xipos=d.xipos, xanchor=d.xanchor,
                     xaxis=d.xaxis, cvel=d.cvel, wnum=capi.warning_stats(d))
        fr = self.friction
        slots.update(dict(dof_body=fr.dof_body, dof_kind=fr.dof_kind,
                          force=fr.force.reshape(-1, 3), fq=fr.qfrc) if fr is not None else
                     dict(dof_body=np.zeros(0, np.int64), dof_kind=np.zeros(0, np.int64),
                          force=np.zeros((0, 3)), fq=np.zeros(nv)))
        p = self.pfl
        slots.update(dict(idx=p.idx, x=p.x, mx=p.mx, lu=p.lu) if p is not None else
                     dict(idx=np.zeros((R, 1, 1), np.int64), x=np.zeros(nv), mx=np.zeros(nv),
                          lu=np.zeros((1, 2))))
        sp, zero = self.setpoint, np.zeros(R * K)
        self._tau = np.zeros(R * K)
        self._constraint_prev = np.zeros(nv)
        self._ext = np.zeros((2, R * K))
        self._zero_cmd = (np.zeros((R, K)),) * 4
        est = self.estimator
        slots.update(
            ext=self._ext, b=np.zeros(nv), ff=self.servo.ff if self.servo is not None else zero,
            spq=sp.q.reshape(-1) if sp is not None else zero,
            spqd=sp.qd.reshape(-1) if sp is not None else zero,
            coef=self.law.coef, tau=self._tau, cprev=self._constraint_prev,
            torque=self.torque.reshape(-1), count0=np.zeros(2, dtype=np.int64),
            warn_ids=self._warn_ids, warn0=self._warn0, weights=est.weights,
            est_state=est.state, angles=est.angles)
        self._faults = faults = MujocoFaults(self)
        ct_link = fr.ct_link if fr is not None else np.zeros(R * lay.n_links)
        cn_link = fr.cn_link if fr is not None else np.zeros(R * lay.n_links)
        slots.update(gain=faults.gain, tlim=faults.limit, limp=faults.limp, ct_link=ct_link,
                     cn_link=cn_link)
        self._table, self._arrays = K_.slot_table(slots)   # the arrays kept alive with it
        self._trace = np.zeros((1, 1))
        self._trace_steps = 0
        self._dt, self._n = None, 0

    def _warm_up(self) -> None:
        """Compile the kernels (or load them from numba's cache): one physics step at rest."""
        self.reset()
        z = np.zeros(self.torque.shape)
        try:
            self.step(JointCommand(z, z, z, z, 0.0, 0.0), self.h)
        except PlantDiverged:
            pass

    # -- state ----------------------------------------------------------------------------------

    def reset(self, initial: InitialState | None = None) -> ReducedState:
        """Every robot straight at its initial pose (the model's qpos0), moving with v_t0 along
        its heading, joints at rest; or at ``initial``
        (:class:`~snake_mj.core.interface.InitialState`: each chain placed by
        :meth:`place_robot` so that the estimate reads it back). The model (friction, masses,
        gains as set) is kept: nothing is recompiled."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._faults.clear()
        theta0 = self.theta0
        if initial is not None:
            s = initial.resolved(self.layout.n_robots, self.layout.n_joints)
            theta0 = s.theta
            for r in range(self.layout.n_robots):
                self.place_robot(r, s)
        else:
            for r, rb in enumerate(self.scenario.formation.robots):
                th = self.theta0[r]
                self.set_robot(r, tail_xy=tail_pose(self.geometry, rb.x0, rb.y0, th), yaw=th,
                               q=np.zeros(self.layout.n_joints),
                               v_tail=(rb.vt0 * math.cos(th), rb.vt0 * math.sin(th)))
        self._constraint_prev[:] = 0.0
        self.torque[:] = 0.0
        self.time = 0.0
        self._warn0[:] = d.warning.number[self._warn_ids]
        self._forward()
        if self.setpoint is not None:
            self.setpoint.start(self._q, self._qd)
        self._state = self.estimator.reset(theta0, 0.0)
        return self._state

    def place_robot(self, r: int, s: InitialState) -> None:
        """Set robot ``r``'s configuration (:meth:`set_robot`) to the reduced state of row
        ``r`` of ``s`` (resolved: :meth:`InitialState.resolved`): hinge angles and rates from
        φ, v_φ through the joint map; link 1's angle and rate such that the mean link angle
        and rate are θ, v_θ; the tail such that the mass-weighted link centres (the
        estimator's weights) have their mean at p and its velocity (v_t, v_n) in the heading
        frame. Call :meth:`sync` afterwards (reset does)."""
        jm, w, l = self.joint_map, self.estimator.weights[r], self.geometry.link_length
        q = np.asarray(jm.to_q(s.phi[r]), dtype=float)
        qd = np.asarray(jm.to_q(s.v_phi[r]), dtype=float)
        rel = np.concatenate([[0.0], np.cumsum(q)])          # link angles from link 1's (N,)
        rel_d = np.concatenate([[0.0], np.cumsum(qd)])
        yaw = float(s.theta[r] - rel.mean())
        yaw_rate = float(s.v_theta[r] - rel_d.mean())
        a, ad = yaw + rel, yaw_rate + rel_d
        ux, uy = np.cos(a), np.sin(a)
        # link centres and their velocities relative to the tail end of link 1
        cx = l * (np.cumsum(ux) - 0.5 * ux)
        cy = l * (np.cumsum(uy) - 0.5 * uy)
        vx = -l * (np.cumsum(ad * uy) - 0.5 * ad * uy)
        vy = l * (np.cumsum(ad * ux) - 0.5 * ad * ux)
        c, sn = math.cos(s.theta[r]), math.sin(s.theta[r])
        v_cm = (c * s.vt[r] - sn * s.vn[r], sn * s.vt[r] + c * s.vn[r])
        self.set_robot(r, tail_xy=(s.px[r] - w @ cx, s.py[r] - w @ cy), yaw=yaw, q=q,
                       v_tail=(v_cm[0] - w @ vx, v_cm[1] - w @ vy), yaw_rate=yaw_rate, qd=qd)

    @property
    def ground_friction(self) -> dict[str, float]:
        """The ground's friction now: {"c_t", "c_n"} [kg/s] (viscous) or {"mu_t", "mu_n"} [-]
        (coulomb: the contact pairs' two tangential coefficients)."""
        if self.friction is not None:
            return {"c_t": float(self.friction.c_t), "c_n": float(self.friction.c_n)}
        f = self._faults.mu_nominal
        return {"mu_t": float(f[0]), "mu_n": float(f[1])}

    def set_friction(self, *, c_t: float | None = None, c_n: float | None = None,
                     mu_t: float | None = None, mu_n: float | None = None) -> None:
        """Change the ground friction (None: keep) from the next physics step on; it stays over
        :meth:`reset`. ``c_t, c_n`` [kg/s] for ``mujoco.friction = "viscous"`` (the nominal
        ones: the kernel's per-link coefficients off ground patches), ``mu_t, mu_n`` [-] for ``"coulomb"`` (``model.pair_friction`` of every
        link-floor pair). The same MjModel: nothing is recompiled. ConfigError for the other
        kind's coefficients or unless normal > tangential > 0."""
        new = merged_friction(self.ground_friction, {"c_t": c_t, "c_n": c_n, "mu_t": mu_t, "mu_n": mu_n})
        if self.friction is not None:
            self.friction.c_t, self.friction.c_n = new["c_t"], new["c_n"]
        else:
            self.model.pair_friction[:, 0], self.model.pair_friction[:, 1] = new["mu_t"], new["mu_n"]
        self._faults.nominal_changed(new)

    # -- faults (the contract of issue 14: docs/plant_faults.md; held in .faults) -------------

    def set_actuator_faults(self, *, gain, limit, limp) -> None:
        """From the next period on: per joint (R, N-1) ``gain`` [-] on the actuator torque,
        saturation ±``limit`` [N m] (np.inf: none), ``limp`` (no actuator torque). Computed
        torque: τ ← clip(gain τ_PFL, ±limit) after the mujoco.max_torque guard on τ_PFL; servo:
        kp, kv scaled by gain, force range min(torque_limit, limit)."""
        self._faults.set_actuator_faults(gain, limit, limp)

    def lock_joints(self, locked) -> None:
        """Hold the True joints (R, N-1) at their angles now (a joint equality of the lockable
        scene, actuator off), release the False ones; locked joints keep their lock angle."""
        self._faults.lock_joints(locked)

    def set_ground_patches(self, patches) -> None:
        """Ground patches (core.ground.GroundPatch, friction {"c_t", "c_n"} viscous or
        {"mu_t", "mu_n"} coulomb): each link whose centre of mass is in one at a period's start
        gets its coefficients for the period (the last listed wins); empty: uniform ground."""
        self._faults.set_ground_patches(patches)

    def ground_patch_of(self) -> np.ndarray:
        """(R, N) index of the patch under each link this period, -1: the nominal ground."""
        return self._faults.patch_of.copy()

    def set_push(self, force, link) -> None:
        """Hold a force (R, 2) [N] (world x-y) on the centre of mass of link ``link[r]``
        (0-based) of each robot (data.xfrc_applied) from now on; zeros: none."""
        self._faults.set_push(force, link)

    # -- physical parameters on the same model (no recompile) ------------------------------------

    @property
    def link_mass(self) -> np.ndarray:
        """(R, N) each link's mass [kg] now (``model.body_mass``)."""
        lay = self.layout
        return self.model.body_mass[lay.bodies].reshape(lay.n_robots, lay.n_links).copy()

    def set_link_mass(self, mass) -> None:
        """Change the link masses [kg] (a number: every link; (R,): per robot; (R, N): per
        link, tail to head) on the same MjModel; they stay over :meth:`reset`. Each link keeps
        the rod's inertia (m r²/2, m l²/12, m l²/12, as mjcf builds it) and everything
        compiled or cached from the masses is refreshed: ``mj_setConst`` (subtree masses,
        dof_M0, inverse weights), ``stat.meaninertia`` / ``meanmass`` (the solver's scales),
        the estimator's centre-of-mass weights, the current state's mass matrix and estimate.
        Computed torque reads M every step; servos keep their gains. A fresh compile of the
        scenario with these masses runs the same trajectory. ConfigError unless finite, > 0."""
        lay, m = self.layout, self.model
        R, N = lay.n_robots, lay.n_links
        new = per_robot("set_link_mass", "mass", mass, (R, N), "kg").reshape(-1)
        g = self.geometry
        m.body_mass[lay.bodies] = new
        m.body_inertia[lay.bodies] = np.stack(
            [0.5 * new * g.link_radius * g.link_radius, new * g.link_length * g.link_length / 12.0,
             new * g.link_length * g.link_length / 12.0], axis=1)
        self._refresh_mass()

    def _refresh_mass(self) -> None:
        """What the model and the plant derive from the body masses (see set_link_mass)."""
        m, lay = self.model, self.layout
        if getattr(self, "_const_data", None) is None:
            self._const_data = mujoco.MjData(m)   # mj_setConst's scratch (not the plant's data)
        mujoco.mj_setConst(m, self._const_data)
        m.stat.meaninertia = float(np.sum(m.dof_M0) / m.nv) if m.nv else 1.0
        total = 0.0
        for x in m.body_mass[1:]:                 # the compiler's order of summation
            total += x
        m.stat.meanmass = total / (m.nbody - 1)
        mass = m.body_mass[lay.bodies].reshape(lay.n_robots, lay.n_links)
        self.estimator.weights[:] = mass / mass.sum(-1, keepdims=True)   # in place: the kernel's
        self._forward()
        self._state = self.estimator.update(self.time)

    @property
    def servo_gains(self) -> dict[str, np.ndarray]:
        """{"kp": (R, N-1) [N m/rad], "kd": (R, N-1) [N m s/rad]}: the servos' gains now
        (``mujoco.actuation = "servo"`` only; ConfigError otherwise)."""
        sv = self._servo_or_error("servo_gains")
        return {"kp": sv.kp.copy(), "kd": sv.kv.copy()}

    def set_servo_gains(self, *, kp=None, kd=None) -> None:
        """Change the servo gains (None: keep) from the next physics step on, on the same
        MjModel (``actuator_gainprm`` / ``biasprm``, and the servos' kp, kv and velocity
        feed-forward kv/kp); they stay over :meth:`reset`. ``kp`` [N m/rad] > 0, ``kd``
        [N m s/rad] >= 0: a number, (R,) per robot or (R, N-1) per joint. A fresh compile with
        ``mujoco.servo_kp`` / ``servo_kd`` runs the same trajectory. ConfigError unless
        ``mujoco.actuation = "servo"`` (computed torque has no servos: a recompile)."""
        sv, lay, m = self._servo_or_error("set_servo_gains"), self.layout, self.model
        shape = (lay.n_robots, lay.n_joints)
        new_kp = sv.kp if kp is None else per_robot("set_servo_gains", "kp", kp, shape, "N m/rad")
        new_kv = sv.kv if kd is None else per_robot("set_servo_gains", "kd", kd, shape,
                                                    "N m s/rad", zero=True)
        m.actuator_gainprm[:, 0] = new_kp.reshape(-1)
        m.actuator_biasprm[:, 1] = -new_kp.reshape(-1)
        m.actuator_biasprm[:, 2] = -new_kv.reshape(-1)
        sv.kp, sv.kv = new_kp.copy(), new_kv.copy()
        sv.ff[:] = (sv.kv / sv.kp).reshape(-1)    # in place: the kernel's buffer
        self._faults.servo_gains_changed()         # an actuator fault scales the new gains

    def _servo_or_error(self, what: str) -> Servo:
        if self.servo is None:
            raise ConfigError(f"{what}: needs mujoco.actuation = 'servo' (this plant has "
                              f"{self.actuation!r}; another actuation is a new scene)")
        return self.servo

    def set_robot(self, r: int, *, tail_xy, yaw: float, q, v_tail=(0.0, 0.0), yaw_rate: float = 0.0,
                  qd=None) -> None:
        """Set robot ``r``'s (0-based) configuration: tail end of link 1 at ``tail_xy`` [m],
        link 1 at absolute angle ``yaw`` [rad], hinge angles ``q`` [rad]; the tail end moving
        with ``v_tail`` [m/s], link 1 turning at ``yaw_rate`` [rad/s], hinge rates ``qd``.

        Call :meth:`sync` afterwards to refresh the derived quantities (done by reset).
        """
        lay, m, d = self.layout, self.model, self.data
        qpos = d.qpos[r * lay.nq_r:(r + 1) * lay.nq_r]
        qvel = d.qvel[r * lay.nv_r:(r + 1) * lay.nv_r]
        body = lay.body0 + r * lay.n_links
        if lay.root == "free":
            qpos[:2] = tail_xy
            qpos[2] = m.body_pos[body][2]
            qpos[3:7] = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
            qvel[:6] = (v_tail[0], v_tail[1], 0.0, 0.0, 0.0, yaw_rate)  # ω in the body frame: z = z
        else:
            # slides move the body along its own (rotated) x, y axes at qpos0
            p0, yaw0 = m.body_pos[body][:2], 2.0 * math.atan2(m.body_quat[body][3], m.body_quat[body][0])
            c, s = math.cos(yaw0), math.sin(yaw0)
            dx, dy = tail_xy[0] - p0[0], tail_xy[1] - p0[1]
            qpos[:3] = (c * dx + s * dy, -s * dx + c * dy, yaw - yaw0)
            qvel[:3] = (c * v_tail[0] + s * v_tail[1], -s * v_tail[0] + c * v_tail[1], yaw_rate)
        qpos[lay.root_nq:] = q
        qvel[lay.root_nv:] = 0.0 if qd is None else qd

    def sync(self) -> ReducedState:
        """Recompute kinematics after :meth:`set_robot` and re-estimate (p_t unchanged); the
        servo set point (``servo_setpoint = "joint_law"``) restarts from the new joint state."""
        self._forward()
        if self.setpoint is not None:
            self.setpoint.start(self._q, self._qd)
        self._state = self.estimator.update(self.time)
        return self._state

    def _forward(self) -> None:
        """Position- and velocity-dependent quantities (kinematics, mass matrix, bias forces,
        sensors) of the current state. ``step`` keeps this invariant: after it returns,
        ``mj_step1`` has run on the current state, and its first physics step reuses it."""
        _stage1(self.model, self.data)

    def state(self) -> ReducedState:
        return self._state

    def link_poses(self) -> np.ndarray:
        """(R, N, 3) link centre poses: x [m], y [m], absolute angle [rad] (continuous)."""
        return self.estimator.link_poses()

    # -- stepping -------------------------------------------------------------------------------

    def step(self, command: JointCommand, dt: float) -> None:
        if dt == self._dt:
            n = self._n
        else:
            n = int(round(dt / self.h))
            if n < 1 or abs(n * self.h - dt) > 1e-9 * max(1.0, dt):
                raise ValueError(f"dt = {dt!r}: must be a positive multiple of mujoco.timestep = {self.h!r}")
            self._dt, self._n = dt, n
        if self._faults.patches:
            self._faults.before_period()           # the patch under each link, at the start
        law, h, t0 = self.law, self.h, self.time
        law.set(command, coefficients=False)       # the kernel computes them
        literal = law.literal
        self._flags[kernel.F_LITERAL] = literal
        cmd = self._zero_cmd if literal else law.inputs(command)
        t_end = t0 + n * h
        out = self.estimator.new_output()
        trace = self._trace_for(n)
        k = 0
        while True:
            if literal:
                self._literal_inputs(k * h)
            status, k = kernel.run_period(self._table, k, k + 1 if literal else n, n, h, t_end,
                                          law.k_p, law.k_d, *cmd, out, trace)
            if status == kernel.OK:
                if k < n:
                    continue
                break
            if status == kernel.TORQUE:
                self._torque_diverged(t0 + k * h, self._tau.reshape(self.torque.shape),
                                      self.max_torque)
            self.time = t0 + k * h
            self._check()                              # raises
            if status == kernel.CHECK:                 # (only where the sums round apart)
                self._forward()
                self._state = self.estimator.update(self.time)
                return
            k += 1
        self.time = t_end
        self._state = self.estimator.state_of(out)

    def _literal_inputs(self, tau: float) -> None:
        """``ext`` of the kernel for a command evaluated literally (not exactly a JointCommand)."""
        law, ext = self.law, self._ext
        if self.servo is None:
            ext[0] = law.accel(tau, self._q, self._qd).reshape(-1)
        elif self.setpoint is not None:
            ext[0] = law.accel(tau, self.setpoint.q, self.setpoint.qd).reshape(-1)
        else:
            q_ref, qd_ref = law.reference(tau)
            ext[0], ext[1] = q_ref.reshape(-1), qd_ref.reshape(-1)

    def record_steps(self, on: bool = True) -> None:
        """Keep every physics step's q̈_des (computed torque), hinge torque and MuJoCo qacc of
        the last control period in :attr:`steps` (tests, diagnostics)."""
        self._trace_steps = int(on)
        self._trace = np.zeros((1, 1))

    @property
    def steps(self) -> dict[str, np.ndarray]:
        """The last control period's physics steps (:meth:`record_steps`): ``qacc_des`` and
        ``torque`` (n, R, N-1), ``qacc`` (n, nv); rows of steps that did not run are zero."""
        R, K = self.torque.shape
        tr = self._trace
        return {"qacc_des": tr[:, :R * K].reshape(-1, R, K),
                "torque": tr[:, R * K:2 * R * K].reshape(-1, R, K), "qacc": tr[:, 2 * R * K:]}

    def _trace_for(self, n: int) -> np.ndarray:
        self._flags[kernel.F_TRACE] = self._trace_steps
        if not self._trace_steps:
            return self._trace
        width = 2 * self.torque.size + self.model.nv
        if self._trace.shape != (n, width):
            self._trace = np.zeros((n, width))
        else:
            self._trace[:] = 0.0
        return self._trace

    def _torque_diverged(self, time: float, tau: np.ndarray, limit: float) -> None:
        self.time = time
        bad = np.where(np.isfinite(tau), np.abs(tau), np.inf)
        r, j = np.unravel_index(int(np.argmax(bad)), tau.shape)
        value = tau[r, j]
        what = (f"|tau| = {abs(value):.3g} N m > mujoco.max_torque = {limit:g}"
                if math.isfinite(value) else f"non-finite torque {value}")
        raise PlantDiverged(time, "joint torque", f"robot {r + 1} joint {j + 1}: {what}")

    def _check(self) -> None:
        """MuJoCo's warnings first (they name the cause), then the state itself."""
        d = self.data
        number = self._warn_number[self._warn_ids]
        if (number > self._warn0).any():
            w = _WARNINGS[int(np.argmax(number > self._warn0))]
            raise PlantDiverged(self.time, w.name,
                                f"MuJoCo warning, info {d.warning[w].lastinfo} (the dof for bad "
                                "qpos/qvel/qacc, the actuator for bad ctrl)")
        for name, arr in (("qpos", d.qpos), ("qvel", d.qvel)):
            if not float(np.dot(arr, arr)) < 1e20:   # NaN, inf or beyond MuJoCo's 1e10 bound
                raise PlantDiverged(self.time, name, "non-finite or beyond 1e10 in the MuJoCo state")

    def close(self) -> None:
        pass


def has_lock_faults(scenario: Scenario) -> bool:
    """Whether ``scenario`` has a joint-lock fault (a ``[[faults]]`` entry of kind ``"lock"``),
    so its scene needs the joint locks."""
    return any(f.kind == "lock" for f in scenario.faults)


def _stage1(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """The first stage of a physics step (:func:`.kernel.stage1`) on ``d``."""
    kernel.stage1(capi.FN, m._address, d._address)
