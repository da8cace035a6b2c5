"""One joint law (12): :func:`snake_mj.core.interface.joint_control` is its one definition.

- Each specialised form the plants run equals it on the same inputs: the simplified plant's
  closed form of (13) (the 2x2 matrix exponential, also under a gain fault), the compiled
  cubic in τ that the MuJoCo kernel evaluates (actuation.law_coefficients / law_accel /
  reference), and the MuJoCo plant's own loop (computed torque, and the servo's joint-law set
  point) against the same command evaluated literally.
- A JointCommand subclass with its own law runs literally on both plants, and the record
  matches the physics: the joint trajectory the plant produced is the one the subclass's law
  implies (issue 24: the simplified plant under rk4 used to run the plain law's closed form
  while the runner recorded the subclass's ū).
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import scenario
from snake_mj.control.base import ControlOutput
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core.interface import JointCommand, evaluated_literally, joint_control
from snake_mj.core.joint_map import JointMap
from snake_mj.core.simplified_model import pack
from snake_mj.simulation.runner import simulate


def _command(rng, r, k, k_p, k_d, cls=JointCommand):
    return cls(*(rng.normal(size=(r, k)) * s for s in (0.04, 0.3, 3.0, 30.0)), k_p, k_d)


def _law(cmd: JointCommand, gain=1.0):
    """ū(τ, φ, v_φ) = gain × joint_control on cmd's Taylor reference at τ (the one definition)."""
    def u(tau, phi, v_phi):
        ref, ref_dot, ref_ddot = cmd.reference(tau)
        return gain * joint_control(phi, v_phi, ref, ref_dot, ref_ddot, cmd.k_p, cmd.k_d)
    return u


def _joints_fine(u, phi, v_phi, dt, n=2000):
    """(φ, v_φ) after ``dt`` of φ̈ = u(τ, φ, v_φ) by n classical RK4 steps (numpy): to rounding
    for these smooth, linear joint dynamics (truncation ~ (√k_p dt / n)^5)."""
    h = dt / n
    for i in range(n):
        t = i * h
        a1, a2 = v_phi, u(t, phi, v_phi)
        b1, b2 = v_phi + 0.5 * h * a2, u(t + 0.5 * h, phi + 0.5 * h * a1, v_phi + 0.5 * h * a2)
        c1, c2 = v_phi + 0.5 * h * b2, u(t + 0.5 * h, phi + 0.5 * h * b1, v_phi + 0.5 * h * b2)
        d1, d2 = v_phi + h * c2, u(t + h, phi + h * c1, v_phi + h * c2)
        phi = phi + h / 6 * (a1 + 2 * (b1 + c1) + d1)
        v_phi = v_phi + h / 6 * (a2 + 2 * (b2 + c2) + d2)
    return phi, v_phi


def _random_plant(sc, rng, **changes):
    from snake_mj.plants.simplified import SimplifiedPlant
    plant = SimplifiedPlant(sc.replace(**changes))
    r, k = plant.x.shape[0], plant._k
    plant.x = pack(rng.normal(size=(r, k)) * 0.03, rng.normal(size=(r, k)) * 0.2,
                   rng.uniform(-1, 1, r), rng.normal(size=r) * 0.1, rng.normal(size=r),
                   rng.normal(size=r), rng.uniform(0.0, 0.3, r), rng.normal(size=r) * 0.05,
                   np.zeros(r))
    return plant


# -- each specialised form against joint_control ------------------------------------------------


@pytest.mark.parametrize("k_p, k_d, dt, substeps", [(20.0, 5.0, 0.01, 1), (50.0, 2.0, 0.05, 3),
                                                   (4.0, 9.0, 0.2, 2)])
def test_simplified_closed_form_is_13_under_joint_control(paper_formation, k_p, k_d, dt, substeps):
    """The joint error after one period from the closed form (the 2x2 matrix exponential of
    (13), the plant's kernel) equals an accurate integration of (6) with ū = joint_control."""
    rng = np.random.default_rng(24)
    plant = _random_plant(paper_formation, rng, **{"simulation.substeps": substeps})
    k = plant._k
    cmd = _command(rng, plant.x.shape[0], k, k_p, k_d)
    assert not evaluated_literally(cmd)
    phi, v_phi = _joints_fine(_law(cmd), plant.x[:, :k].copy(), plant.x[:, k:2 * k].copy(), dt)
    plant.step(cmd, dt)
    ref, ref_dot, _ = cmd.reference(dt)
    np.testing.assert_allclose(plant.x[:, :k] - ref, phi - ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.x[:, k:2 * k] - ref_dot, v_phi - ref_dot, rtol=0, atol=1e-12)
    assert np.abs(phi - ref).max() > 1e-4                     # a real error, not a trivial one


def test_simplified_gain_fault_closed_form_is_g_times_joint_control(paper_formation):
    """The GAIN fault's closed form (φ̈ = g ū, plants.simplified.fault_state) against the same integration."""
    rng = np.random.default_rng(25)
    plant = _random_plant(paper_formation, rng)
    r, k = plant.x.shape[0], plant._k
    gain = np.full((r, k), 0.6)
    plant.set_actuator_faults(gain=gain, limit=np.full((r, k), np.inf),
                              limp=np.zeros((r, k), dtype=bool))
    cmd = _command(rng, r, k, 20.0, 5.0)
    phi, v_phi = _joints_fine(_law(cmd, 0.6), plant.x[:, :k].copy(), plant.x[:, k:2 * k].copy(),
                              0.05)
    plant.step(cmd, 0.05)
    np.testing.assert_allclose(plant.x[:, :k], phi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.x[:, k:2 * k], v_phi, rtol=0, atol=1e-12)


def test_compiled_cubic_is_joint_control_in_joint_angles():
    """The compiled kernels the MuJoCo loop runs (law_coefficients, then law_accel_at per joint;
    reference_at for the servo) against s × joint_control at (q / s, q̇ / s)."""
    from snake_mj.plants.mujoco.actuation import N_COEF, law_accel, law_coefficients, reference
    rng = np.random.default_rng(26)
    R, K = 3, 9
    for jm in (JointMap(length=0.11), JointMap(length=0.14, sign=-1.0)):
        s = float(jm.sign / jm.length)
        for _ in range(4):
            k_p, k_d = rng.uniform(1, 60), rng.uniform(0.5, 12)
            cmd = _command(rng, R, K, k_p, k_d)
            coef = np.zeros((N_COEF, R * K))
            law_coefficients(s, cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref,
                             cmd.phi_dddot_ref, k_p, k_d, coef)
            for tau in (0.0, 0.0013, 0.01, 0.07):
                q, qd = rng.normal(size=(R, K)) * 0.3, rng.normal(size=(R, K))
                ref, ref_dot, ref_ddot = cmd.reference(tau)
                want = s * joint_control(q / s, qd / s, ref, ref_dot, ref_ddot, k_p, k_d)
                got = np.empty(R * K)
                law_accel(coef, tau, k_p, k_d, q.reshape(-1), qd.reshape(-1), got)
                np.testing.assert_allclose(got.reshape(R, K), want, rtol=1e-12,
                                           atol=1e-12 * np.abs(want).max())
                q_ref, qd_ref = np.empty(R * K), np.empty(R * K)
                reference(coef, tau, q_ref, qd_ref)
                np.testing.assert_allclose(q_ref.reshape(R, K), s * ref, rtol=1e-13, atol=1e-14)
                np.testing.assert_allclose(qd_ref.reshape(R, K), s * ref_dot, rtol=1e-13,
                                           atol=1e-13)


class Same(JointCommand):
    """The plain law, but a subclass: the plants evaluate it literally (joint_control)."""


@pytest.mark.parametrize("changes", [{}, {"mujoco.actuation": "servo"}],
                         ids=["computed_torque", "servo_joint_law"])
def test_mujoco_loop_runs_joint_control(changes):
    """In the MuJoCo plant's own loop, the compiled cubic (a plain command) and the command's
    accel evaluated literally (joint_control through the joint map, every physics step) give
    the same q̈_des at every physics step and the same state after the period."""
    from snake_mj.plants.mujoco import MujocoPlant
    plant = MujocoPlant(scenario(2, **changes))
    rng = np.random.default_rng(27)
    K = plant.layout.n_joints
    for r in range(2):
        plant.set_robot(r, tail_xy=rng.normal(size=2) + (0, 3 * r), yaw=rng.uniform(-3, 3),
                        q=rng.uniform(-0.3, 0.3, K), v_tail=rng.normal(size=2) * 0.2,
                        yaw_rate=rng.normal() * 0.5, qd=rng.normal(size=K))
    plant.sync()
    qpos, qvel = plant.data.qpos.copy(), plant.data.qvel.copy()
    plain = _command(rng, 2, K, 20.0, 5.0)
    same = Same(plain.phi_ref, plain.phi_dot_ref, plain.phi_ddot_ref, plain.phi_dddot_ref,
                plain.k_p, plain.k_d)
    assert evaluated_literally(same) and not evaluated_literally(plain)
    plant.record_steps()
    out = {}
    for name, cmd in (("plain", plain), ("literal", same)):
        plant.data.qpos[:], plant.data.qvel[:] = qpos, qvel
        plant.sync()
        plant.step(cmd, plant.scenario.simulation.dt)
        assert plant.law.literal == (name == "literal")
        sp = plant.setpoint
        out[name] = (plant.steps["qacc_des"].copy(), plant.data.qpos.copy(),
                     None if sp is None else sp.q.copy())
    (a_des, a_q, a_sp), (b_des, b_q, b_sp) = out["plain"], out["literal"]
    if not changes:
        assert np.abs(a_des).max() > 1.0
        np.testing.assert_allclose(b_des, a_des, rtol=0, atol=1e-9 * np.abs(a_des).max())
    else:
        np.testing.assert_allclose(b_sp, a_sp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b_q, a_q, rtol=0, atol=1e-10)


@pytest.mark.parametrize("faults", [False, True], ids=["healthy", "faults"])
def test_simplified_literal_rk4_is_the_closed_form_for_the_plain_law(paper_formation, faults):
    """The plain law as a subclass (evaluated literally: RK4 of the model's derivatives with ū
    = its accel at each stage) and as a plain command (closed form) agree to RK4's truncation
    over a period, healthy and with a gain fault, a locked joint, a ground patch and a push,
    and with link masses that differ; locked joints stay where they are."""
    from snake_mj.core.ground import GroundPatch
    rng = np.random.default_rng(28)
    plant = _random_plant(paper_formation, rng, **{"simulation.substeps": 2})
    r, k = plant.x.shape[0], plant._k
    plant.set_link_mass(np.linspace(0.8, 1.2, r))
    locked = np.zeros((r, k), dtype=bool)
    if faults:
        gain = np.ones((r, k))
        gain[0, :3] = 0.5
        gain[1, 4] = 0.0
        plant.set_actuator_faults(gain=gain, limit=np.full((r, k), np.inf),
                                  limp=np.zeros((r, k), dtype=bool))
        locked[2, 1] = True
        plant.lock_joints(locked)
        b = 2 * k
        x0, y0 = plant.x[0, b + 2], plant.x[0, b + 3]
        plant.set_ground_patches([GroundPatch(x0 - 1, x0 + 1, y0 - 1, y0 + 1,
                                              {"c_t": 2.0, "c_n": 20.0})])
        plant.set_push(rng.normal(size=(r, 2)))
    start = plant.x.copy()
    plain = _command(rng, r, k, 20.0, 5.0)
    same = Same(plain.phi_ref, plain.phi_dot_ref, plain.phi_ddot_ref, plain.phi_dddot_ref,
                plain.k_p, plain.k_d)
    out = {}
    for name, cmd in (("plain", plain), ("literal", same)):
        plant.x = start.copy()
        plant.step(cmd, 0.01)
        out[name] = plant.x.copy()
    assert np.abs(out["plain"] - start).max() > 1e-3
    np.testing.assert_allclose(out["literal"], out["plain"], rtol=0, atol=3e-9)   # 2e-10, 7e-10
    np.testing.assert_array_equal(out["literal"][:, :k][locked], start[:, :k][locked])


# -- a custom law end to end: the record matches the physics ------------------------------------


class ConstantAccel(JointCommand):
    """A law of its own: ū = ACCEL whatever the state (0: every joint coasts)."""
    ACCEL = 0.0

    def accel(self, tau, phi, v_phi):
        return np.full(np.shape(phi), self.ACCEL)


class Offset(JointCommand):
    """The plain law (12) plus a known extra term."""
    EXTRA = 0.5

    def accel(self, tau, phi, v_phi):
        return super().accel(tau, phi, v_phi) + self.EXTRA


class Retyped:
    """The open-loop gait, its command given as ``cls`` (the controller's own joint law); keeps
    each command it issued."""

    def __init__(self, sc, cls):
        self.gait, self.cls, self.issued = OpenLoopGait(sc, omega=8.0), cls, []

    def reset(self, state):
        self.gait.reset(state)

    def step(self, t, state):
        out = self.gait.step(t, state)
        c = out.command
        cmd = self.cls(c.phi_ref, c.phi_dot_ref, c.phi_ddot_ref, c.phi_dddot_ref, c.k_p, c.k_d)
        self.issued.append(cmd)
        return ControlOutput(cmd, out.signals)


PLANTS = [("simplified", {"simulation.integrator": "rk4"}),
          ("simplified", {"simulation.integrator": "rk4", "simulation.substeps": 3}),
          ("simplified", {"simulation.integrator": "euler"}),
          ("mujoco", {})]
PLANT_IDS = ["rk4", "rk4x3", "euler", "mujoco"]


@pytest.mark.parametrize("accel", [0.0, 0.02], ids=["zero", "constant"])
@pytest.mark.parametrize("plant, changes", PLANTS, ids=PLANT_IDS)
def test_constant_acceleration_law_runs_on_both_plants(plant, changes, accel, monkeypatch):
    """ū = c (c = 0: a zero-acceleration law): the record's ū is c and the plant's joints do
    exactly what φ̈ = c implies from rest: v_φ = c t, φ = c t²/2 (RK4, exact for this
    polynomial), its Euler sum c dt² n(n-1)/2, or MuJoCo's semi-implicit Euler sum
    c h² m(m+1)/2 (m physics steps of h). Under rk4 the plant used to run the plain law."""
    monkeypatch.setattr(ConstantAccel, "ACCEL", accel)
    sc = scenario(2, **changes)
    rec = simulate(sc, plant=plant, controller=Retyped(sc, ConstantAccel), duration=1.0,
                   link_poses=False)
    assert rec.meta.get("failure") is None
    t = rec.t[:, None, None]
    assert np.array_equal(rec["u_bar"], np.full(rec["u_bar"].shape, accel))
    phi, v_phi = rec["phi"], rec["v_phi"]
    if plant == "mujoco":
        h = sc.mujoco.timestep
        m = np.round(t / h)
        want_phi, tol = accel * h * h * m * (m + 1) / 2, 1e-8
    elif changes["simulation.integrator"] == "euler":
        dt = sc.simulation.dt
        n = np.round(t / dt)
        want_phi, tol = accel * dt * dt * n * (n - 1) / 2, 1e-14
    else:
        want_phi, tol = accel * t * t / 2, 1e-14
    np.testing.assert_allclose(v_phi, np.broadcast_to(accel * t, v_phi.shape), rtol=0, atol=tol)
    np.testing.assert_allclose(phi, np.broadcast_to(want_phi, phi.shape), rtol=0, atol=tol)
    assert np.abs(rec["phi_ref"]).max() > 0.01      # while the plain law would follow the gait


TIMING_FAULTS = [{"kind": "drop", "probability": 1.0, "start_s": 0.2},
                 {"kind": "jitter", "max_s": 0.008},
                 {"kind": "stop", "robot": 2, "start_s": 0.3, "end_s": 0.7},
                 {"kind": "delay", "periods": 3}]


@pytest.mark.parametrize("plant, changes, fault", [
    (*PLANTS[i], f) for i in (0, 2) for f in TIMING_FAULTS
    if not (i == 2 and f["kind"] == "jitter")],   # Euler over δ and dt - δ: not the periods' sum
    ids=[f"{n}-{f['kind']}" for n in ("rk4", "euler") for f in TIMING_FAULTS
         if not (n == "euler" and f["kind"] == "jitter")])
def test_a_custom_law_keeps_its_own_law_through_command_faults(plant, changes, fault, monkeypatch):
    """ū = c through the fault runtime: a dropped update holds the previous command continued,
    a jitter steps part of the period with it, a stop freezes a robot's reference, a delay
    lags the measurement; each time the plant still runs the subclass's law (the joints do
    what φ̈ = c implies from rest, as without faults), not the plain law (12) on the held
    reference (the runtime used to rebuild a plain JointCommand there)."""
    monkeypatch.setattr(ConstantAccel, "ACCEL", 0.02)
    sc = scenario(2, **changes).replace(faults=[fault])
    rec = simulate(sc, plant=plant, controller=Retyped(sc, ConstantAccel), duration=1.0,
                   link_poses=False)
    assert rec.meta.get("failure") is None and rec["fault_active"].any()
    t, dt = rec.t[:, None, None], sc.simulation.dt
    if changes["simulation.integrator"] == "euler":
        n = np.round(t / dt)
        want_phi = 0.02 * dt * dt * n * (n - 1) / 2
    else:
        want_phi = 0.02 * t * t / 2
    np.testing.assert_allclose(rec["v_phi"], np.broadcast_to(0.02 * t, rec["v_phi"].shape),
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(rec["phi"], np.broadcast_to(want_phi, rec["phi"].shape),
                               rtol=0, atol=1e-14)


@pytest.mark.slow
def test_a_custom_law_keeps_its_own_law_through_dropped_updates_on_mujoco(monkeypatch):
    """As above on MuJoCo (semi-implicit Euler sum c h² m(m+1)/2 over m physics steps)."""
    monkeypatch.setattr(ConstantAccel, "ACCEL", 0.02)
    sc = scenario(1).replace(faults=[TIMING_FAULTS[0]])
    rec = simulate(sc, plant="mujoco", controller=Retyped(sc, ConstantAccel), duration=0.5,
                   link_poses=False)
    h, t = sc.mujoco.timestep, rec.t[:, None, None]
    m = np.round(t / h)
    np.testing.assert_allclose(rec["phi"], np.broadcast_to(0.02 * h * h * m * (m + 1) / 2,
                                                           rec["phi"].shape), rtol=0, atol=1e-8)


@pytest.mark.parametrize("changes", [{"simulation.integrator": "rk4"},
                                     {"simulation.integrator": "rk4", "simulation.substeps": 2},
                                     {"simulation.integrator": "euler"}],
                         ids=["rk4", "rk4x2", "euler"])
def test_plain_law_plus_a_term_runs_on_the_simplified_plant(changes):
    """ū = (12) + EXTRA: every recorded period of the simplified plant is the subclass's law
    integrated from the recorded joint state (rk4: the plant's RK4 steps of that law to
    rounding, within RK4's truncation of its exact solution; euler: one Euler step), and the
    record's ū is that law at the recorded state; the plain law's period is off by
    about EXTRA dt²/2."""
    sc = scenario(2, **changes)
    ctrl = Retyped(sc, Offset)
    rec = simulate(sc, plant="simplified", controller=ctrl, duration=0.5, link_poses=False)
    dt = sc.simulation.dt
    phi, v_phi, u_bar = rec["phi"], rec["v_phi"], rec["u_bar"]
    assert len(ctrl.issued) == len(rec.t)
    worst = plain_off = 0.0
    for i in range(0, len(rec.t) - 1, 5):
        cmd = ctrl.issued[i]
        np.testing.assert_array_equal(u_bar[i], cmd.accel(0.0, phi[i], v_phi[i]))
        if changes["simulation.integrator"] == "euler":
            want = (phi[i] + dt * v_phi[i], v_phi[i] + dt * cmd.accel(0.0, phi[i], v_phi[i]))
            tol = 1e-15
        else:   # the plant's RK4 steps of the law (to rounding), and the law's exact solution
            steps = _joints_fine(cmd.accel, phi[i], v_phi[i], dt, n=sc.simulation.substeps)
            np.testing.assert_allclose(phi[i + 1], steps[0], rtol=0, atol=1e-15)
            np.testing.assert_allclose(v_phi[i + 1], steps[1], rtol=0, atol=1e-14)
            want = _joints_fine(cmd.accel, phi[i], v_phi[i], dt, n=200)
            tol = 1e-8                                     # RK4's truncation (measured 1.5e-9)
        worst = max(worst, np.abs(phi[i + 1] - want[0]).max(), np.abs(v_phi[i + 1] - want[1]).max())
        plain = _joints_fine(_law(cmd), phi[i], v_phi[i], dt, n=200)
        plain_off = max(plain_off, np.abs(phi[i + 1] - plain[0]).max())
    assert worst < tol
    assert plain_off > 0.2 * Offset.EXTRA * dt * dt      # the extra term is visible
