"""The plant-side faults of issue 14 on both plants (docs/plant_faults.md): each method's
effect at the same state, that reset() clears it, and that the healthy defaults leave a run
as it was (to rounding: another kernel branch may round differently). The loops here drive the plants directly with the open-loop gait (10), (12)
at a fixed frequency (no speed or heading control answering the fault)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_equal_to_rounding, scenario

from snake_mj.control.paper import OpenLoopGait
from snake_mj.core.config import ConfigError
from snake_mj.core.ground import GroundPatch
from snake_mj.core.interface import JointCommand
from snake_mj.plants.mujoco import MujocoPlant
from snake_mj.plants.simplified import SimplifiedPlant

DT = 0.01
MJ_KINDS = {"viscous": {}, "coulomb": {"mujoco.friction": "coulomb"},
            "servo": {"mujoco.actuation": "servo"}}


def run(plant, ctl, n: int, t0: float = 0.0) -> list:
    """``n`` control periods of ``ctl`` on ``plant`` from time ``t0``; the states after each."""
    states = []
    for k in range(n):
        plant.step(ctl.step(t0 + k * DT, plant.state()).command, DT)
        states.append(plant.state())
    return states


def run_q(plant, ctl, n: int, t0: float) -> np.ndarray:
    """(n, N-1) robot 1's hinge angles after each of ``n`` periods (MuJoCo)."""
    out = []
    for k in range(n):
        plant.step(ctl.step(t0 + k * DT, plant.state()).command, DT)
        out.append(plant._q[0].copy())
    return np.array(out)


def healthy(R: int, K: int) -> dict:
    return {"gain": np.ones((R, K)), "limit": np.full((R, K), np.inf),
            "limp": np.zeros((R, K), dtype=bool)}


def trajectory(states) -> np.ndarray:
    return np.array([np.concatenate([np.ravel(getattr(s, f)) for s in (st,) for f in
                                     ("phi", "v_phi", "theta", "px", "py", "vt", "vn")])
                     for st in states])


def mj_pair(kind: str, n_robots: int = 1, lockable: bool = False, t: float = 1.0):
    """Two MuJoCo plants of one scenario run identically to ``t`` [s] with the gait."""
    sc = scenario(n_robots, **MJ_KINDS[kind])
    plants = [MujocoPlant(sc, lockable=lockable) for _ in range(2)]
    ctl = OpenLoopGait(sc, omega=8.0)
    for p in plants:
        p.reset()
        run(p, ctl, int(round(t / DT)))
    return plants, ctl


# -- the healthy defaults change nothing (to rounding) -----------------------------------------


@pytest.mark.parametrize("kind", list(MJ_KINDS))
def test_mujoco_healthy_defaults_change_nothing(kind):
    sc = scenario(2, **MJ_KINDS[kind])
    ctl = OpenLoopGait(sc, omega=8.0)
    ref = MujocoPlant(sc)
    ref.reset()
    a = trajectory(run(ref, ctl, 150))
    p = MujocoPlant(sc, lockable=True)     # the locks in the scene, none active
    p.reset()
    R, K = p.torque.shape
    p.set_actuator_faults(**healthy(R, K))
    p.lock_joints(np.zeros((R, K), dtype=bool))
    p.set_ground_patches([])
    p.set_push(np.zeros((R, 2)), np.zeros(R, dtype=int))
    b = trajectory(run(p, ctl, 150))
    assert_equal_to_rounding(b, a)      # the lockable scene: another model, its own rounding


def test_simplified_healthy_defaults_change_nothing():
    sc = scenario(3)
    ctl = OpenLoopGait(sc, omega=8.0)
    ref = SimplifiedPlant(sc)
    ref.reset()
    a = trajectory(run(ref, ctl, 200))
    p = SimplifiedPlant(sc)
    p.reset()
    R, K = p.x.shape[0], p._k
    p.set_actuator_faults(**healthy(R, K))
    p.lock_joints(np.zeros((R, K), dtype=bool))
    p.set_ground_patches([])
    p.set_push(np.zeros((R, 2)), np.zeros(R, dtype=int))
    assert not p._faults.active
    assert np.array_equal(a, trajectory(run(p, ctl, 200)))     # the very same branch
    # the faulted path (the ground under each robot, the gain tables) with every fault healthy
    # gives the healthy numbers, to rounding (another branch of the kernel)
    p.reset()
    p._faults.active = True
    assert_equal_to_rounding(trajectory(run(p, ctl, 200)), a)


# -- actuator faults ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["viscous", "servo"])
def test_mujoco_gain_limit_limp_at_the_same_state(kind):
    (a, b), ctl = mj_pair(kind)
    R, K = a.torque.shape
    gain, limit, limp = np.ones((R, K)), np.full((R, K), np.inf), np.zeros((R, K), dtype=bool)
    gain[0, 2], limit[0, 5], limp[0, 7] = 0.5, 0.05, True
    b.set_actuator_faults(gain=gain, limit=limit, limp=limp)
    for p in (a, b):
        p.record_steps()
        run(p, ctl, 1, t0=1.0)
    ta, tb = a.steps["torque"][0, 0], b.steps["torque"][0, 0]   # first physics step: same state
    assert abs(ta[5]) > 0.05 and abs(ta[7]) > 0
    assert tb[2] == pytest.approx(0.5 * ta[2], rel=1e-9)
    assert tb[5] == pytest.approx(np.sign(ta[5]) * 0.05, rel=1e-12)
    assert tb[7] == 0.0
    others = [j for j in range(K) if j not in (2, 5, 7)]
    assert np.allclose(tb[others], ta[others], rtol=1e-9, atol=1e-12)
    assert np.abs(b.steps["torque"][:, 0, 7]).max() == 0.0      # limp all period
    assert np.abs(b.steps["torque"][:, 0, 5]).max() <= 0.05 + 1e-12


def test_simplified_gain_scales_the_joint_acceleration():
    sc = scenario(1)
    ctl = OpenLoopGait(sc, omega=8.0)
    a, b = SimplifiedPlant(sc), SimplifiedPlant(sc)
    for p in (a, b):
        p.reset()
        run(p, ctl, 50)
    K = a._k
    gain = np.ones((1, K))
    gain[0, 3] = 0.5
    b.set_actuator_faults(gain=gain, limit=np.full((1, K), np.inf), limp=np.zeros((1, K), bool))
    cmd = ctl.step(0.5, a.state()).command
    u = cmd.accel(0.0, a.state().phi, a.state().v_phi)[0, 3]
    v0 = a.state().v_phi[0, 3]
    h = 1e-4                                   # a short step: Δv_φ ≈ g ū h
    a.step(cmd, h)
    b.step(cmd, h)
    dva, dvb = a.state().v_phi[0, 3] - v0, b.state().v_phi[0, 3] - v0
    assert dva == pytest.approx(u * h, rel=1e-2)
    assert dvb == pytest.approx(0.5 * dva, rel=1e-2)
    assert_equal_to_rounding(b.state().v_phi[0, :3], a.state().v_phi[0, :3])   # healthy joints
    with pytest.raises(ConfigError, match="no meaning on the simplified plant"):
        b.set_actuator_faults(gain=gain, limit=np.full((1, K), 1.0), limp=np.zeros((1, K), bool))
    with pytest.raises(ConfigError, match="no meaning on the simplified plant"):
        b.set_actuator_faults(gain=gain, limit=np.full((1, K), np.inf), limp=np.ones((1, K), bool))
    with pytest.raises(ConfigError, match="gain"):
        b.set_actuator_faults(gain=-gain, limit=np.full((1, K), np.inf), limp=np.zeros((1, K), bool))


# -- joint locks -------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(MJ_KINDS))
def test_mujoco_locked_joint_holds_its_angle(kind):
    (p, _), ctl = mj_pair(kind, lockable=True)
    K = p.torque.shape[1]
    locked = np.zeros((1, K), dtype=bool)
    locked[0, 4] = True
    q0 = p._q[0, 4]
    p.lock_joints(locked)
    q = run_q(p, ctl, 200, 1.0)
    err = np.abs(q[:, 4] - q0)
    # measured (docs/plant_faults.md): the stop 2.6e-4 / 2.2e-4 / 4.6e-3 rad, then 1.3e-6 /
    # 2.1e-6 / 1.1e-3 rad (viscous, Coulomb, servo)
    assert err.max() < (1e-2 if kind == "servo" else 1e-3)
    assert err[10:].max() < (3e-3 if kind == "servo" else 1e-5)
    assert np.ptp(q[:, 3]) > 0.3                      # its neighbours keep the gait
    assert p.torque[0, 4] == 0.0                       # its actuator is off
    p.lock_joints(np.zeros((1, K), dtype=bool))       # released: it moves again
    q = run_q(p, ctl, 100, 3.0)
    assert np.ptp(q[:, 4]) > 0.1


def test_mujoco_lock_needs_a_lockable_scene():
    p = MujocoPlant(scenario(1))
    with pytest.raises(ConfigError, match="lockable=True"):
        p.lock_joints(np.ones((1, p.torque.shape[1]), dtype=bool))


def test_simplified_locked_joint_is_exact_and_reset_clears():
    sc = scenario(1)
    ctl = OpenLoopGait(sc, omega=8.0)
    p = SimplifiedPlant(sc)
    p.reset()
    ref = trajectory(run(p, ctl, 150))
    p.reset()
    run(p, ctl, 50)
    K = p._k
    locked = np.zeros((1, K), dtype=bool)
    locked[0, 2] = True
    phi0 = p.state().phi[0, 2]
    p.lock_joints(locked)
    states = run(p, ctl, 200, t0=0.5)
    assert all(s.phi[0, 2] == phi0 and s.v_phi[0, 2] == 0.0 for s in states)
    assert np.ptp([s.phi[0, 1] for s in states]) > 0.05
    p.reset()
    assert np.array_equal(ref, trajectory(run(p, ctl, 150)))


# -- ground patches ----------------------------------------------------------------------------


def _mean_speed(states) -> float:
    return float(np.mean([s.vt[0] for s in states]))


@pytest.mark.parametrize("kind", ["viscous", "coulomb"])
def test_mujoco_patch_with_more_tangential_friction_slows(kind):
    (a, b), ctl = mj_pair(kind)
    nominal = b.ground_friction
    t_key, n_key = tuple(nominal)
    x = b.state().px[0]
    # the patch covers every link now and for the next 2 s; more friction along the links
    patch = GroundPatch(x - 50.0, x + 50.0, -50.0, 50.0,
                        {t_key: 2.5 * nominal[t_key], n_key: nominal[n_key]})
    b.set_ground_patches([GroundPatch(100.0, 101.0, 0.0, 1.0, dict(patch.friction)), patch])
    va, vb = _mean_speed(run(a, ctl, 200, t0=1.0)), _mean_speed(run(b, ctl, 200, t0=1.0))
    assert vb < 0.8 * va
    assert (b.ground_patch_of() == 1).all() and b.ground_patch_of().shape == (1, 10)
    assert b.ground_friction == nominal
    # half the body on a patch: the links ahead of the centre of mass, by link
    xs = b.link_poses()[0, :, 0]
    b.set_ground_patches([GroundPatch(float(xs.mean()), 1e3, -50.0, 50.0, dict(patch.friction))])
    idx = b.ground_patch_of()[0]
    assert ((idx == 0) == (xs >= xs.mean())).all() and 0 < (idx == 0).sum() < 10
    with pytest.raises(ConfigError, match="ground has"):
        b.set_ground_patches([GroundPatch(0, 1, 0, 1, {"c_t": 1.0, "c_n": 2.0} if kind == "coulomb"
                                          else {"mu_t": 0.1, "mu_n": 0.2})])
    b.reset()
    assert (b.ground_patch_of() == -1).all()


def test_simplified_patch_slows_and_reports():
    sc = scenario(2, **{"formation.robots": [{"id": 1, "y_path": 0.0, "y0": 0.0},
                                             {"id": 2, "y_path": 3.0, "y0": 3.0}]})
    ctl = OpenLoopGait(sc, omega=8.0)
    a, b = SimplifiedPlant(sc), SimplifiedPlant(sc)
    for p in (a, b):
        p.reset()
        run(p, ctl, 100)
    y1 = b.state().py[1]
    nominal = b.ground_friction
    b.set_ground_patches([GroundPatch(-1e3, 1e3, y1 - 0.3, y1 + 0.3,
                                      {"c_t": 2.5 * nominal["c_t"], "c_n": nominal["c_n"]})])
    sa, sb = run(a, ctl, 200, t0=1.0), run(b, ctl, 200, t0=1.0)
    assert b.ground_patch_of().tolist() == [[-1], [0]]
    va, vb = np.mean([s.vt for s in sa], axis=0), np.mean([s.vt for s in sb], axis=0)
    assert vb[1] < 0.8 * va[1]
    assert vb[0] == va[0]                      # robot 1 is off the patch: untouched
    b.set_friction(c_t=nominal["c_t"] * 1.1)   # the nominal ground changes; the patch stays
    assert b.ground_friction["c_t"] == pytest.approx(1.1 * nominal["c_t"])
    b.reset()
    assert b.ground_patch_of().tolist() == [[-1], [-1]]


# -- pushes ------------------------------------------------------------------------------------


def _momentum(state, nm: float) -> np.ndarray:
    c, s = np.cos(state.theta[0]), np.sin(state.theta[0])
    vt, vn = state.vt[0], state.vn[0]
    return nm * np.array([vt * c - vn * s, vt * s + vn * c])


@pytest.mark.parametrize("plant", ["mujoco", "simplified"])
def test_push_changes_momentum_by_f_dt(plant):
    """A robot at rest on an (almost) frictionless viscous ground, joints held: one period of
    a force F on a link (MuJoCo) or the centre of mass (simplified) adds F dt of momentum."""
    sc = scenario(1, **{"formation.robots": [{"id": 1, "y_path": 0.0, "vt0": 0.0}]})
    p = MujocoPlant(sc) if plant == "mujoco" else SimplifiedPlant(sc)
    p.set_friction(c_t=1e-9, c_n=2e-9)
    p.reset()
    nm = sc.robot.n_links * sc.robot.link_mass
    K = sc.robot.n_links - 1
    z = np.zeros((1, K))
    hold = JointCommand(z, z, z, z, 20.0, 5.0)
    f = np.array([[3.0, -2.0]])
    p0 = _momentum(p.state(), nm)
    p.set_push(f, np.array([3]))
    p.step(hold, DT)
    p1 = _momentum(p.state(), nm)
    dp, fdt = p1 - p0, f[0] * DT
    # the semi-implicit Euler's first-order error while the pushed body turns: measured
    # 7e-4 |F| dt on MuJoCo at h = 1 ms (along the body, x), 1e-11 on the simplified plant
    assert np.linalg.norm(dp - fdt) < (2e-3 if plant == "mujoco" else 1e-9) * np.linalg.norm(fdt)
    if plant == "mujoco":
        assert dp[1] == pytest.approx(fdt[1], rel=1e-6)     # across the body: exact
    p.set_push(np.zeros((1, 2)), np.array([3]))
    p.step(hold, DT)
    assert _momentum(p.state(), nm) == pytest.approx(p1, rel=1e-3, abs=1e-9)
    p.set_push(f, np.array([3]))
    p.reset()
    p.step(hold, DT)
    assert np.abs(_momentum(p.state(), nm)).max() < 1e-9     # reset removed the push


# -- reset, the Euler integrator, lock detection -------------------------------------------


def test_mujoco_reset_clears_every_fault():
    sc = scenario(1)
    ctl = OpenLoopGait(sc, omega=8.0)
    ref = MujocoPlant(sc, lockable=True)
    ref.reset()
    a = trajectory(run(ref, ctl, 80))
    p = MujocoPlant(sc, lockable=True)
    p.reset()
    R, K = p.torque.shape
    run(p, ctl, 30)
    gain = np.full((R, K), 0.7)
    p.set_actuator_faults(gain=gain, limit=np.full((R, K), 0.5), limp=np.eye(R, K, dtype=bool))
    p.lock_joints(np.eye(R, K, k=3, dtype=bool))
    x = p.state().px[0]
    p.set_ground_patches([GroundPatch(x - 9, x + 9, -9, 9, {"c_t": 1.0, "c_n": 20.0})])
    p.set_push(np.array([[1.0, 2.0]]), np.array([5]))
    run(p, ctl, 30, t0=0.3)
    p.reset()
    assert (p.ground_patch_of() == -1).all() and not p.data.eq_active.any()
    assert_equal_to_rounding(trajectory(run(p, ctl, 80)), a)


def test_simplified_euler_integrator_faults():
    sc = scenario(1, **{"simulation.integrator": "euler"})
    ctl = OpenLoopGait(sc, omega=8.0)
    a, b = SimplifiedPlant(sc), SimplifiedPlant(sc)
    for p in (a, b):
        p.reset()
        run(p, ctl, 50)
    K = b._k
    locked = np.zeros((1, K), dtype=bool)
    locked[0, 1] = True
    phi0 = b.state().phi[0, 1]
    b.lock_joints(locked)
    b.set_push(np.array([[0.0, 5.0]]), np.array([0]))
    sa, sb = run(a, ctl, 100, t0=0.5), run(b, ctl, 100, t0=0.5)
    assert all(s.phi[0, 1] == phi0 and s.v_phi[0, 1] == 0.0 for s in sb)
    dy = sb[-1].py[0] - sa[-1].py[0]
    assert dy > 0.1 * 0.5 * 5.0 / (sc.robot.n_links * sc.robot.link_mass)   # pushed towards +y


def test_lockable_from_the_scenario_faults():
    from snake_mj.core import config as cfg
    from snake_mj.plants.mujoco.plant import has_lock_faults
    sc = scenario(1)
    assert not has_lock_faults(sc)
    with_faults = lambda *kinds: cfg.from_dict({**cfg.to_dict(sc), "faults": [  # noqa: E731
        {"kind": k, **({"gain": 0.5} if k == "gain_loss" else {})} for k in kinds]})
    assert has_lock_faults(with_faults("gain_loss", "lock"))
    assert not has_lock_faults(with_faults("limp"))


@pytest.mark.parametrize("friction", ["viscous", "coulomb"])
def test_mujoco_push_accelerates_the_centre_of_mass_by_f_over_nm(friction):
    """At the first instant (robot at rest), Σ m_i a_i over the links = F in x-y
    (xfrc_applied at the link's centre of mass; on the Coulomb floor with μ ≈ 0, so that only
    the contacts' normal forces, along z, act besides)."""
    import mujoco
    sc = scenario(1, **{"formation.robots": [{"id": 1, "y_path": 0.0, "vt0": 0.0}],
                        "mujoco.friction": friction})
    p = MujocoPlant(sc)
    if friction == "coulomb":
        p.set_friction(mu_t=1e-9, mu_n=2e-9)
    p.reset()
    if friction == "coulomb":                 # settle on the floor first
        z = np.zeros((1, sc.robot.n_links - 1))
        for _ in range(50):
            p.step(JointCommand(z, z, z, z, 20.0, 5.0), DT)
    f = np.array([[3.0, -2.0]])
    p.set_push(f, np.array([3]))
    m, d, lay = p.model, p.data, p.layout
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    jp, jr, total = np.zeros((3, m.nv)), np.zeros((3, m.nv)), np.zeros(3)
    for b in range(lay.body0, lay.body0 + lay.n_links):
        mujoco.mj_jacBodyCom(m, d, jp, jr, b)
        total += m.body_mass[b] * jp @ d.qacc
    if friction == "viscous":
        assert total == pytest.approx([3.0, -2.0, 0.0], abs=1e-12)
    else:
        assert total[:2] == pytest.approx([3.0, -2.0], abs=2e-3)   # measured 8e-4


# -- with the episode setters (per-robot masses, servo gains) -------------------------------


def test_simplified_push_and_patch_with_per_robot_masses():
    sc = scenario(2, **{"formation.robots": [{"id": 1, "y_path": 0.0, "y0": 0.0, "vt0": 0.0},
                                             {"id": 2, "y_path": 3.0, "y0": 3.0, "vt0": 0.0}]})
    p = SimplifiedPlant(sc)
    p.set_friction(c_t=1e-9, c_n=2e-9)
    p.set_link_mass([1.0, 2.5])
    p.reset()
    K = p._k
    z = np.zeros((2, K))
    f = np.array([[3.0, -2.0], [1.0, 4.0]])
    p.set_push(f, np.zeros(2, dtype=int))
    p.step(JointCommand(z, z, z, z, 20.0, 5.0), DT)
    s = p.state()
    for r, m in enumerate((1.0, 2.5)):
        v = np.array([s.vt[r] * np.cos(s.theta[r]) - s.vn[r] * np.sin(s.theta[r]),
                      s.vt[r] * np.sin(s.theta[r]) + s.vn[r] * np.cos(s.theta[r])])
        assert sc.robot.n_links * m * v == pytest.approx(f[r] * DT, rel=1e-9)
    # a patch under robot 2: its coefficients are the patch's with its own mass
    p.set_ground_patches([GroundPatch(-1e3, 1e3, 2.0, 4.0, {"c_t": 1.0, "c_n": 3.0})])
    p.step(JointCommand(z, z, z, z, 20.0, 5.0), DT)
    import dataclasses
    want = dataclasses.replace(p.model, m=2.5, c_t=1.0, c_n=3.0).coefficients
    assert np.array_equal(p._fault_coef[1], want)
    assert np.array_equal(p._fault_coef[0], p._coefs[0])


def test_mujoco_servo_gain_fault_scales_the_servo_gains_set():
    sc = scenario(1, **MJ_KINDS["servo"])
    p = MujocoPlant(sc)
    p.reset()
    R, K = p.torque.shape
    p.set_servo_gains(kp=2000.0, kd=10.0)
    gain = np.ones((R, K))
    gain[0, 2] = 0.5
    p.set_actuator_faults(gain=gain, limit=np.full((R, K), np.inf), limp=np.zeros((R, K), bool))
    m = p.model
    assert m.actuator_gainprm[2, 0] == 1000.0 and m.actuator_biasprm[2, 2] == -5.0
    p.set_servo_gains(kp=1000.0)              # new nominal gains, the fault still on
    assert m.actuator_gainprm[2, 0] == 500.0 and m.actuator_gainprm[1, 0] == 1000.0
    p.reset()                                  # healthy again, the gains set stay
    assert (m.actuator_gainprm[:, 0] == 1000.0).all() and (m.actuator_biasprm[:, 2] == -10.0).all()


def test_mujoco_viscous_patch_acts_link_by_link():
    """Half the body on a patch: each link's friction force is the law with its own link's
    coefficients (the kernel's per-link arrays), after a step on the patch."""
    from snake_mj.plants.mujoco.friction import link_force
    (p, _), ctl = mj_pair("viscous")
    xs = p.link_poses()[0, :, 0]
    nominal = p.ground_friction
    patch = {"c_t": 3.0 * nominal["c_t"], "c_n": 0.5 * nominal["c_n"]}
    p.set_ground_patches([GroundPatch(float(xs.mean()), 1e3, -50.0, 50.0, patch)])
    run(p, ctl, 1, t0=1.0)
    on = p.ground_patch_of()[0] == 0
    assert 0 < on.sum() < 10
    p.friction.apply()                          # the law on the current sensors
    lay = p.layout
    axis, vel = lay.link_axis(p.data)[0], lay.link_velocity(p.data)[0]
    angle = np.arctan2(axis[:, 1], axis[:, 0])
    ct = np.where(on, patch["c_t"], nominal["c_t"])
    cn = np.where(on, patch["c_n"], nominal["c_n"])
    want = link_force(ct, cn, angle, vel[:, :2])
    assert np.allclose(p.friction.force[0, :, :2], want, rtol=1e-9, atol=1e-12)
    assert not np.allclose(want, link_force(nominal["c_t"], nominal["c_n"], angle, vel[:, :2]))
