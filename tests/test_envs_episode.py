"""The plants' episode API: reset to a given full state, link masses and servo gains changed on
the same model (each equal to a freshly built plant), and the tasks' seeded ``initial``,
``mass_range`` and ``servo_gain_range``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from snake_mj.control.gait import gait_phases, gait_reference, gait_vectors
from snake_mj.core import config as cfg
from snake_mj.core.interface import InitialState, JointCommand
from snake_mj.envs import load
from snake_mj.plants import make_plant

FORMATION = "experiments/paper_formation.toml"
FIELDS = ("theta", "px", "py", "vt", "vn", "v_theta", "phi", "v_phi")
PLANTS = [("simplified", "viscous"), ("mujoco", "viscous"), ("mujoco", "coulomb")]


def _scenario(friction="viscous", actuation="computed_torque", **changes):
    return cfg.load(FORMATION).replace(**{"mujoco.friction": friction,
                                          "mujoco.actuation": actuation, **changes})


def _random_state(seed: int, n_robots: int, n_joints: int) -> InitialState:
    rng = np.random.default_rng(seed)
    R, K = n_robots, n_joints
    return InitialState(theta=rng.uniform(-3, 3, R) + 2 * np.pi,   # beyond ±π: kept continuous
                        px=rng.uniform(-2, 2, R), py=rng.uniform(-2, 2, R),
                        vt=rng.uniform(0, 0.3, R), vn=rng.uniform(-0.1, 0.1, R),
                        v_theta=rng.uniform(-1, 1, R), phi=rng.uniform(-0.05, 0.05, (R, K)),
                        v_phi=rng.uniform(-0.2, 0.2, (R, K)))


def _assert_state(state, initial: InitialState, tol: float) -> None:
    for f in FIELDS:
        np.testing.assert_allclose(getattr(state, f), getattr(initial, f), rtol=0, atol=tol,
                                   err_msg=f)
    np.testing.assert_array_equal(state.pt, 0.0)


def _gait(plant, n_joints, steps=40, omega=10.0, kp=20.0, kd=5.0):
    """(steps, ...) the full state (MuJoCo: qpos, qvel; simplified: x) and v_t after each
    period of the open-loop gait (10) at λ̇ = ``omega`` from the plant's reset."""
    sc = plant.scenario
    phases = gait_phases(n_joints, sc.gait.phase_shift)
    plant.reset()
    R = plant.state().theta.shape[0]
    z = np.zeros(R)
    full, vt = [], []
    for i in range(steps):
        S, C = gait_vectors(np.full(R, omega * i * 0.01), sc.gait.amplitude, phases)
        refs = gait_reference(S, C, np.full(R, omega), z, z, z, z, z)
        plant.step(JointCommand(*refs, kp, kd), 0.01)
        full.append(np.concatenate([plant.data.qpos, plant.data.qvel]) if plant.name == "mujoco"
                    else plant.x.reshape(-1).copy())
        vt.append(plant.state().vt.copy())
    return np.array(full), np.array(vt)


# -- reset to a given state -----------------------------------------------------------------------


@pytest.mark.parametrize("name,friction", PLANTS)
def test_reset_to_a_full_initial_state_reads_it_back_on_the_same_model(name, friction):
    plant = make_plant(_scenario(friction), name)
    model = plant.model
    R, K = 3, plant.scenario.robot.n_links - 1
    s = _random_state(1, R, K)
    _gait(plant, K, steps=5)
    st = plant.reset(s)
    assert plant.time == 0.0
    _assert_state(st, s, 1e-12)
    # a state reached, restarted from: its reduced state again (p_t back to 0)
    _gait(plant, K, steps=5)
    reached = plant.state()
    again = plant.reset(InitialState.of(reached))
    _assert_state(again, InitialState.of(reached), 1e-12)
    # None is the scenario's start, as on a fresh plant
    fresh = make_plant(plant.scenario, name).reset()
    st = plant.reset()
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(st, f), getattr(fresh, f), err_msg=f)
    assert name == "simplified" or plant.model is model


def test_mujoco_reset_to_a_state_uses_the_link_masses_and_keeps_the_mass_over_reset():
    plant = make_plant(_scenario(), "mujoco")
    R, N = 3, plant.scenario.robot.n_links
    mass = np.linspace(0.5, 2.0, N)[None].repeat(R, 0) * [[1.0], [1.5], [0.7]]  # heavy head
    plant.set_link_mass(mass)
    st = plant.reset()
    np.testing.assert_array_equal(plant.link_mass, mass)          # stays over reset
    xi = plant.data.xipos[plant.layout.bodies].reshape(R, N, 3)
    np.testing.assert_allclose(st.px, (mass * xi[..., 0]).sum(1) / mass.sum(1), atol=1e-12)
    x0 = np.array([rb.x0 for rb in plant.scenario.formation.robots])
    assert np.all(st.px - x0 > 0.05)      # the straight chain's CM moved towards the head
    s = _random_state(2, R, N - 1)
    _assert_state(plant.reset(s), s, 1e-12)  # placed with these masses: reads back
    _gait(plant, N - 1, steps=3)
    plant.reset(s)
    plant.set_link_mass(mass[:, ::-1])        # mid-episode: the estimate follows at once
    xi = plant.data.xipos[plant.layout.bodies].reshape(R, N, 3)
    np.testing.assert_allclose(plant.state().py, (mass[:, ::-1] * xi[..., 1]).sum(1)
                               / mass.sum(1), atol=1e-12)


def test_initial_state_names_a_bad_field():
    plant = make_plant(_scenario(), "simplified")
    s = InitialState(theta=np.zeros(3), px=0.0, py=0.0)
    st = plant.reset(s)                                        # None: zero, numbers broadcast
    assert np.all(st.phi == 0.0) and np.all(st.vt == 0.0)
    with pytest.raises(cfg.ConfigError, match=r"initial.phi: shape \(2, 9\) .*\(3, 9\)"):
        plant.reset(dataclasses.replace(s, phi=np.zeros((2, 9))))
    with pytest.raises(cfg.ConfigError, match="initial.vt = .*must be finite"):
        plant.reset(dataclasses.replace(s, vt=[0.1, np.nan, 0.1]))


# -- link masses ----------------------------------------------------------------------------------


def test_simplified_heavier_links_slow_the_same_gait_and_equal_a_plant_built_with_them():
    sc = _scenario()
    plant = make_plant(sc, "simplified")
    K = sc.robot.n_links - 1
    _, vt1 = _gait(plant, K, steps=200)
    plant.set_link_mass([1.0, 2.0, 4.0])
    np.testing.assert_array_equal(plant.link_mass, [1.0, 2.0, 4.0])
    full, vt = _gait(plant, K, steps=200)                        # set_link_mass stays over reset
    late = vt[100:].mean(0)
    assert late[0] > late[1] + 0.005 and late[1] > late[2] + 0.01, late  # measured .178 .167 .148
    np.testing.assert_array_equal(vt[:, 0], vt1[:, 0])           # robot 1 kept m = 1
    w = full.shape[1] // 3
    for r, m in ((1, 2.0), (2, 4.0)):    # robot by robot == every robot at that mass
        other, _ = _gait(make_plant(sc.replace(**{"robot.link_mass": m}), "simplified"), K, steps=200)
        np.testing.assert_array_equal(full[:, r * w:(r + 1) * w], other[:, r * w:(r + 1) * w])
    with pytest.raises(cfg.ConfigError, match=r"set_link_mass\(mass=...\): shape \(3, 10\)"):
        plant.set_link_mass(np.ones((3, 10)))                   # one mass per robot here
    with pytest.raises(cfg.ConfigError, match=r"set_link_mass\(mass=-1.0\): must be finite and > 0"):
        plant.set_link_mass(-1.0)
    np.testing.assert_array_equal(plant.link_mass, [1.0, 2.0, 4.0])


def test_simplified_euler_steps_robots_of_other_masses_as_plants_built_with_them():
    sc = _scenario(**{"simulation.integrator": "euler"})
    plant = make_plant(sc, "simplified")
    plant.set_link_mass([1.0, 2.0, 1.0])
    mixed, _ = _gait(plant, 9, steps=30)
    heavy, _ = _gait(make_plant(sc.replace(**{"robot.link_mass": 2.0}), "simplified"), 9, steps=30)
    light, _ = _gait(make_plant(sc, "simplified"), 9, steps=30)
    w = mixed.shape[1] // 3
    np.testing.assert_array_equal(mixed[:, w:2 * w], heavy[:, w:2 * w])
    np.testing.assert_array_equal(mixed[:, :w], light[:, :w])
    assert np.abs(heavy - light).max() > 1e-3


@pytest.mark.parametrize("friction", ["viscous", "coulomb"])
@pytest.mark.parametrize("actuation", ["computed_torque", "servo"])
def test_mujoco_changed_masses_and_gains_equal_a_freshly_compiled_plant(friction, actuation):
    """The real test that no cache was missed: qpos, qvel bit for bit over 40 periods (a
    missing mj_setConst changed Coulomb runs by up to 3.8 in qpos / qvel, viscous ones by 1e-13). Under Coulomb
    friction with computed torque the motion does not depend on the mass (every force scales
    with it: measured 5e-12 m); elsewhere 1.7 kg links move differently (0.03-1.9)."""
    sc = _scenario(friction, actuation)
    plant = make_plant(sc, "mujoco")
    model, K = plant.model, sc.robot.n_links - 1
    base, _ = _gait(plant, K)
    plant.set_link_mass(1.7)
    changed, _ = _gait(plant, K)
    fresh, _ = _gait(make_plant(sc.replace(**{"robot.link_mass": 1.7}), "mujoco"), K)
    np.testing.assert_array_equal(changed, fresh)
    moved = np.abs(changed - base).max()
    assert (moved < 1e-9 if (friction, actuation) == ("coulomb", "computed_torque")
            else moved > 1e-2), moved
    assert plant.model is model
    if actuation == "servo":
        plant.set_servo_gains(kp=2000.0, kd=15.0)
        g = plant.servo_gains
        assert np.all(g["kp"] == 2000.0) and np.all(g["kd"] == 15.0)
        gains, _ = _gait(plant, K)
        fresh, _ = _gait(make_plant(sc.replace(**{"robot.link_mass": 1.7, "mujoco.servo_kp": 2000.0,
                                                  "mujoco.servo_kd": 15.0}), "mujoco"), K)
        np.testing.assert_array_equal(gains, fresh)
        assert np.abs(gains - changed).max() > 1e-6
    plant.set_link_mass(1.0)                                    # back: the nominal run exactly
    if actuation == "servo":
        plant.set_servo_gains(kp=sc.mujoco.servo_kp, kd=sc.mujoco.servo_kd)
    np.testing.assert_array_equal(_gait(plant, K)[0], base)


def test_mujoco_parameter_setters_name_the_argument_and_range():
    plant = make_plant(_scenario(), "mujoco")
    with pytest.raises(cfg.ConfigError, match=r"set_link_mass\(mass=0.0\): must be finite and > 0"):
        plant.set_link_mass(0.0)
    with pytest.raises(cfg.ConfigError, match=r"shape \(2,\); allowed \(\), \(3,\), \(3, 10\)"):
        plant.set_link_mass([1.0, 2.0])
    with pytest.raises(cfg.ConfigError, match="set_servo_gains: needs mujoco.actuation = 'servo'"):
        plant.set_servo_gains(kp=100.0)
    servo = make_plant(_scenario(actuation="servo"), "mujoco")
    with pytest.raises(cfg.ConfigError, match=r"set_servo_gains\(kp=0.0\): must be finite and > 0"):
        servo.set_servo_gains(kp=0.0)
    with pytest.raises(cfg.ConfigError, match=r"set_servo_gains\(kd=-1.0\): must be finite and >= 0"):
        servo.set_servo_gains(kd=-1.0)
    servo.set_servo_gains(kd=[0.0, 10.0, 20.0])                 # per robot; kp kept
    g = servo.servo_gains
    assert np.all(g["kp"] == 3000.0) and np.all(g["kd"] == [[0.0], [10.0], [20.0]])
    np.testing.assert_array_equal(servo.servo.ff, (g["kd"] / g["kp"]).reshape(-1))
    np.testing.assert_array_equal(servo.model.actuator_biasprm[:, 2], -g["kd"].reshape(-1))


# -- the tasks ------------------------------------------------------------------------------------


def _episodes(plant, seed, scenario=None, n=2, **kw):
    env = load("formation", plant=plant, scenario=scenario, random=seed, time_limit=0.3, **kw)
    out = []
    for _ in range(n):
        ts = env.reset()
        first = ts.observation
        while not ts.last():
            ts = env.step(np.tile([0.01, 15.0], (3, 1)))
        masses = None if env.task.link_mass is None else env.task.link_mass.copy()
        gains = None if env.task.servo_gains is None else {k: v.copy() for k, v in
                                                             env.task.servo_gains.items()}
        out.append((first["theta"].copy(), masses, gains, ts.observation["px"].copy()))
    return env, out


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_mass_range_is_seeded_bounded_leaves_the_start_draws_and_changes_the_episode(plant):
    env, a = _episodes(plant, 5, mass_range=0.3)
    _, b = _episodes(plant, 5, mass_range=0.3)
    _, other = _episodes(plant, 6, mass_range=0.3)
    _, off = _episodes(plant, 5)
    for (th, m, _, px), (th2, m2, _, px2) in zip(a, b):        # same seed: same episodes
        np.testing.assert_array_equal(m, m2)
        np.testing.assert_array_equal(px, px2)
    assert not np.array_equal(a[0][1], a[1][1]) and not np.array_equal(a[0][1], other[0][1])
    for _, m, _, _ in a + other:
        assert m.shape == (3,) and np.all((0.7 <= m) & (m <= 1.3))
    np.testing.assert_array_equal(env.physics.plant.link_mass.reshape(3, -1)[:, 0], a[1][1])
    np.testing.assert_array_equal(a[0][0], off[0][0])           # the start draws come first
    assert off[0][1] is None and np.abs(a[0][3] - off[0][3]).max() > 1e-6


def test_default_episode_start_is_the_documented_draw():
    """Defaults unchanged: heading then lateral from the task's RandomState, nothing else."""
    env = load("formation", random=3)
    obs = env.reset().observation
    rs = np.random.RandomState(3)
    heading, lateral = rs.uniform(-1, 1, 3) * np.radians(10.0), rs.uniform(-1, 1, 3) * 0.1
    robots = env.physics.scenario.formation.robots
    np.testing.assert_array_equal(obs["theta"], [np.radians(rb.theta0_deg) for rb in robots] + heading)
    np.testing.assert_array_equal(obs["py"], [rb.y0 for rb in robots] + lateral)
    assert env.task.link_mass is None and env.task.servo_gains is None
    np.testing.assert_array_equal(env.physics.plant.link_mass, 1.0)


def test_servo_gain_range_sets_every_servo_and_needs_servos():
    sc = _scenario(actuation="servo")
    env, a = _episodes("mujoco", 0, scenario=sc, servo_gain_range=0.2)
    _, b = _episodes("mujoco", 0, scenario=sc, servo_gain_range=0.2)
    model = env.physics.plant.model
    for (*_, g, px), (*_, g2, px2) in zip(a, b):
        np.testing.assert_array_equal(g["kp"], g2["kp"])
        np.testing.assert_array_equal(px, px2)
        assert np.all((2400 <= g["kp"]) & (g["kp"] <= 3600) & (16 <= g["kd"]) & (g["kd"] <= 24))
    assert not np.array_equal(a[0][2]["kp"], a[1][2]["kp"])
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], np.repeat(a[1][2]["kp"], 9))
    np.testing.assert_array_equal(model.actuator_biasprm[:, 2], -np.repeat(a[1][2]["kd"], 9))
    for plant, scenario in (("simplified", None), ("mujoco", None)):
        with pytest.raises(cfg.ConfigError, match="servo_gain_range = 0.2: needs plant = 'mujoco'"):
            load("formation", plant=plant, scenario=scenario, servo_gain_range=0.2).reset()
    with pytest.raises(cfg.ConfigError, match=r"mass_range = 1.0: must be in \[0, 1\)"):
        load("formation", mass_range=1.0)


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_task_initial_starts_every_episode_there_with_the_draws_on_top(plant):
    s = _random_state(4, 3, 9)
    env = load("formation", plant=plant, random=0, heading_range=0.0, lateral_range=0.0,
               initial=s)
    model = env.physics.plant.model
    for _ in range(2):
        obs = env.reset().observation
        for f in FIELDS:
            np.testing.assert_allclose(obs[f], getattr(s, f), atol=1e-12, err_msg=f)
        np.testing.assert_array_equal(env.physics.phi_ref, obs["phi"])   # joint ramp starts there
        env.step(np.tile([0.0, 10.0], (3, 1)))
    assert env.physics.plant.model is model
    env = load("formation", plant=plant, random=1, initial=s)
    obs = env.reset().observation
    rs = np.random.RandomState(1)
    np.testing.assert_allclose(obs["theta"], s.theta + rs.uniform(-1, 1, 3) * np.radians(10.0),
                               atol=1e-12)
    np.testing.assert_allclose(obs["py"], s.py + rs.uniform(-1, 1, 3) * 0.1, atol=1e-12)
    np.testing.assert_allclose(obs["vt"], s.vt, atol=1e-12)
    with pytest.raises(cfg.ConfigError, match="initial = 3: must be an InitialState"):
        load("formation", initial=3)
