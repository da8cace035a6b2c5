"""The MuJoCo full-dynamics plant: N-link rotational snakes driven by the paper's controller.

:class:`MujocoPlant` implements :class:`~snake_mj.plants.base.Plant`: per control period it
runs ``dt / timestep`` split physics steps (friction, actuation, mj_step2), checks for
divergence and hands the estimator's reduced state back. The physics step, divergence
checks and design notes: docs/mujoco_plant.md.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from snake_mj.core.config import ConfigError, Scenario
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.mujoco.actuation import ComputedTorque, JointLaw, JointLawSetPoint, Servo
from snake_mj.plants.mujoco.estimator import Estimator
from snake_mj.plants.mujoco.friction import ViscousFriction
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco.mjcf import Layout, SnakeGeometry, scene_spec, tail_pose

_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)
_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
             mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL,
             mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)


class MujocoPlant:
    """``R`` snakes in one MuJoCo scene; see the module docstring.

    Attributes:
      model, data: the MuJoCo model and data (read them, do not step them from outside).
      layout: where each robot's bodies and coordinates are (:class:`.mjcf.Layout`).
      joint_map: the φ <-> q map.
      torque: (R, N-1) hinge torques of the last physics step [N m].
    """

    name = "mujoco"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        mj = scenario.mujoco
        self.friction_model, self.actuation = mj.friction, mj.actuation
        self.joint_map = JointMap.from_scenario(scenario)
        self.geometry = SnakeGeometry.from_scenario(scenario)
        self.spec = scene_spec(scenario)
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
        self._tau_applied = d.qfrc_applied.reshape(R, lay.nv_r)[:, lay.root_nv:]
        self.friction = (ViscousFriction(m, d, lay, scenario.robot.c_t, scenario.robot.c_n)
                         if self.friction_model == "viscous" else None)
        self._constraint_prev = np.zeros(m.nv)
        self._other = np.zeros(m.nv)
        self.pfl = ComputedTorque(m, d, lay) if self.actuation == "computed_torque" else None
        self.law = JointLaw(self.joint_map, R, K)
        if self.pfl is not None:
            self.law.use_output(self.pfl.qacc_a)    # q̈_des straight into the PFL's vector
        self.servo = Servo(m, d, lay) if self.actuation == "servo" else None
        self.setpoint = (JointLawSetPoint(R, K)
                         if self.servo is not None and mj.servo_setpoint == "joint_law" else None)
        self.max_torque = mj.max_torque
        self.estimator = Estimator(m, d, lay, self.joint_map)
        self.theta0 = np.array([math.radians(rb.theta0_deg) for rb in robots])
        self.torque = np.zeros((R, K))
        self.time = 0.0
        self._warn_ids = np.array([int(w) for w in _WARNINGS])
        self._warn_number = self.data.warning.number      # a live view of the counters
        self._warn0 = np.zeros(len(_WARNINGS), dtype=int)
        self._state: ReducedState | None = None
        self.reset()

    # -- state ----------------------------------------------------------------------------------

    def reset(self) -> ReducedState:
        """Every robot straight at its initial pose (the model's qpos0), moving with v_t0 along
        its heading, joints at rest."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for r, rb in enumerate(self.scenario.formation.robots):
            th = self.theta0[r]
            self.set_robot(r, tail_xy=tail_pose(self.geometry, rb.x0, rb.y0, th), yaw=th,
                           q=np.zeros(self.layout.n_joints),
                           v_tail=(rb.vt0 * math.cos(th), rb.vt0 * math.sin(th)))
        self._constraint_prev[:] = 0.0
        self.torque[:] = 0.0
        self.time = 0.0
        self._warn0 = d.warning.number[self._warn_ids].copy()
        self._forward()
        if self.setpoint is not None:
            self.setpoint.start(self._q, self._qd)
        self._state = self.estimator.reset(self.theta0, 0.0)
        return self._state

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
        n = int(round(dt / self.h))
        if n < 1 or abs(n * self.h - dt) > 1e-9 * max(1.0, dt):
            raise ValueError(f"dt = {dt!r}: must be a positive multiple of mujoco.timestep = {self.h!r}")
        m, d = self.model, self.data
        q, qd = self._q, self._qd
        fr, pfl, servo, law, sp = self.friction, self.pfl, self.servo, self.law, self.setpoint
        qfrc_applied, tau_applied, smooth = d.qfrc_applied, self._tau_applied, d.qfrc_smooth
        other = self._other
        coulomb = fr is None
        h, t0, limit = self.h, self.time, self.max_torque
        limit2 = limit * limit
        wnum = self._warn_number
        badqacc0 = int(wnum[_BADQACC])
        badctrl0 = int(wnum[_BADCTRL])
        law.set(command)
        tau = self.torque
        for k in range(n):
            tau_t = k * h
            if k:
                _stage1(m, d)      # (the first one ran at the end of the last period)
            qfrc_applied.fill(0.0)
            if fr is not None:
                fr.apply()                                  # xfrc_applied
            if pfl is not None:
                mujoco.mj_fwdAcceleration(m, d)             # qfrc_smooth: every force but τ
                if coulomb:
                    np.add(smooth, self._constraint_prev, out=other)
                    tau = pfl.torque(law.accel(tau_t, q, qd), other)
                else:
                    tau = pfl.torque(law.accel(tau_t, q, qd), smooth)
                if not np.vdot(tau, tau) <= limit2:    # max |τ| <= ||τ||; NaN fails too
                    if not np.abs(tau).max() <= limit:
                        self._torque_diverged(t0 + tau_t, tau, limit)
                tau_applied[:] = tau
            elif sp is not None:                            # ctrl; MuJoCo computes τ in step2
                servo.command(sp.q, sp.qd)
                sp.advance(law, tau_t, h)
            else:
                q_ref, qd_ref = law.reference(tau_t)
                servo.command(q_ref, qd_ref)
            mujoco.mj_step2(m, d)
            if servo is not None:
                tau = servo.torque                          # actuator_force of this step
                if not np.vdot(tau, tau) <= limit2:
                    if not np.abs(tau).max() <= limit:
                        self._torque_diverged(t0 + tau_t, tau, limit)
            if wnum[_BADQACC] != badqacc0 or wnum[_BADCTRL] != badctrl0:   # at its step
                self.time = t0 + tau_t
                self._check()
            if coulomb:
                self._constraint_prev[:] = d.qfrc_constraint
        self.torque[:] = tau
        self.time = t0 + n * h
        self._check()
        self._forward()
        self._state = self.estimator.update(self.time)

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


def _stage1(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """What ``mj_step1`` computes, minus its state checks and energy (this plant checks qpos /
    qvel itself each control period): position stage (kinematics, mass matrix, collisions),
    position sensors, velocity stage (bias forces, com velocities), velocity sensors. The
    Python binding of ``mj_step1`` costs about twice these calls here."""
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_sensorPos(m, d)
    mujoco.mj_fwdVelocity(m, d)
    mujoco.mj_sensorVel(m, d)
