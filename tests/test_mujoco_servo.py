"""Servo actuation (``mujoco.actuation = "servo"``): torque-limited PD position servos as MuJoCo
actuators, integrated implicitly, tracking the joint law's set point with velocity feedforward.

- the servo scene: one force-limited ``general`` actuator per hinge, ``implicitfast``;
- the torque law MuJoCo applies is clip(kp (q_s - q) + kv (q̇_s - q̇), ±limit) for any state;
- the torque limit holds in closed loop, and the plant reports MuJoCo's torques (divergence guard);
- the implicit damping is stable far beyond the explicit bound k_v h / I ≈ 2;
- the set point follows the joint law (13) (the joints move like the computed-torque plant's);
- the paper's controller converges through the servos (single robot; the 60 s triangle, slow);
- bad servo input is rejected by config validation with a clear message.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from helpers import (assert_formation_reached, assert_single_robot_converges,
                     assert_single_robot_moves_on_coulomb, gait_on_both_plants, run_gait_command,
                     scenario)
from snake_mj.core import config as cfg
from snake_mj.control.paper import OpenLoopGait
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.mujoco import MujocoPlant, mjcf
from snake_mj.plants.mujoco.actuation import servo_torque
from snake_mj.simulation.runner import simulate
from snake_mj.core.interface import JointCommand

SERVO = {"mujoco.actuation": "servo"}


def _scenario(n_robots=1, **changes) -> cfg.Scenario:
    """helpers.scenario with servo actuation."""
    return scenario(n_robots, **SERVO, **changes)


# -- the model ------------------------------------------------------------------------------------


@pytest.mark.parametrize("friction", ["viscous", "coulomb"])
def test_servo_scene_has_one_force_limited_servo_per_hinge(friction):
    sc = _scenario(2, **{"mujoco.friction": friction, "mujoco.servo_kp": 1234.0,
                         "mujoco.servo_kd": 7.5, "mujoco.torque_limit": 42.0})
    m = mjcf.build_model(sc)
    K = sc.robot.n_links - 1
    assert m.nu == 2 * K
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    lay = mjcf.Layout.of(m, [1, 2], sc.robot.n_links)
    assert lay.n_servos == 2 * K
    for a in range(m.nu):
        r, i = divmod(a, K)
        assert m.actuator(a).name == f"r{r + 1}_servo{i + 1}"
        assert m.actuator_trnid[a, 0] == m.joint(f"r{r + 1}_joint{i + 1}").id
        assert m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        assert m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        assert m.actuator_gainprm[a, 0] == 1234.0
        assert tuple(m.actuator_biasprm[a, :3]) == (0.0, -1234.0, -7.5)
        assert m.actuator_forcelimited[a] and tuple(m.actuator_forcerange[a]) == (-42.0, 42.0)
        assert not m.actuator_ctrllimited[a]
    # computed torque: no actuators, the Euler integrator, as before
    ct = mjcf.build_model(sc.replace(**{"mujoco.actuation": "computed_torque"}))
    assert ct.nu == 0 and ct.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_committed_servo_scenes_carry_the_default_servos():
    d = cfg.MujocoConfig()
    for name in ("paper_single", "paper_formation"):
        for friction in ("viscous", "coulomb"):
            m = mujoco.MjModel.from_xml_path(
                str(mjcf.EXPERIMENTS.parent / "models" / "scenes" / f"{name}_{friction}_servo.xml"))
            assert m.nu > 0 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
            assert np.all(m.actuator_gainprm[:, 0] == d.servo_kp)
            assert np.all(m.actuator_biasprm[:, 2] == -d.servo_kd)
            assert np.all(m.actuator_forcerange[:, 1] == d.torque_limit)


# -- the torque law -------------------------------------------------------------------------------


@pytest.mark.parametrize("friction", ["viscous", "coulomb"])
def test_servo_torque_is_the_clipped_pd_law_mujoco_applies(friction):
    """For random states and set points, MuJoCo's actuator force (and the hinge's generalised
    actuator force) equals clip(kp (q_s - q) + kv (q̇_s - q̇), ±limit): the velocity feedforward
    through ctrl = q_s + (kv / kp) q̇_s is exact, inside and beyond the limit."""
    kp, kv, limit = 900.0, 12.0, 25.0
    sc = _scenario(3, **{"mujoco.friction": friction, "mujoco.servo_kp": kp,
                         "mujoco.servo_kd": kv, "mujoco.torque_limit": limit})
    plant = MujocoPlant(sc)
    m, d, lay = plant.model, plant.data, plant.layout
    R, K = lay.n_robots, lay.n_joints
    rng = np.random.default_rng(4)
    inside = saturated = 0
    for _ in range(20):
        for r in range(R):
            plant.set_robot(r, tail_xy=rng.normal(size=2), yaw=rng.uniform(-3, 3),
                            q=rng.uniform(-0.5, 0.5, K), v_tail=rng.normal(size=2) * 0.2,
                            qd=rng.normal(size=K) * 2.0)
        plant.sync()
        q_s = plant._q + rng.normal(size=(R, K)) * 0.02
        qd_s = rng.normal(size=(R, K)) * 2.0
        plant.servo.command(q_s, qd_s)
        mujoco.mj_forward(m, d)
        want = servo_torque(plant._q, plant._qd, q_s, qd_s, kp, kv, limit)
        got = d.actuator_force.reshape(R, K)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-9)
        hinge = d.qfrc_actuator.reshape(R, lay.nv_r)[:, lay.root_nv:]
        assert np.allclose(hinge, want, rtol=1e-12, atol=1e-9)
        assert np.all(d.qfrc_actuator.reshape(R, lay.nv_r)[:, :lay.root_nv] == 0.0)
        inside += int((np.abs(want) < limit).sum())
        saturated += int((np.abs(want) == limit).sum())
    assert inside > 100 and saturated > 100              # both regimes exercised


def test_reference_setpoint_commands_the_reference_with_velocity_feedforward():
    """servo_setpoint = "reference": after a control period ctrl holds q_ref(τ) + (kv/kp) q̇_ref(τ)
    of the period's last physics step."""
    sc = _scenario(1, **{"mujoco.servo_setpoint": "reference"})
    plant = MujocoPlant(sc)
    assert plant.setpoint is None
    rng = np.random.default_rng(5)
    K = plant.layout.n_joints
    cmd = JointCommand(*(rng.normal(size=(1, K)) * s for s in (0.01, 0.05, 0.5, 5.0)), 20.0, 5.0)
    plant.step(cmd, sc.simulation.dt)
    tau = (plant.n_sub - 1) * plant.h
    ref, ref_dot, _ = cmd.reference(tau)
    q_ref, qd_ref = plant.joint_map.to_q(ref), plant.joint_map.to_q(ref_dot)
    mj = sc.mujoco
    assert np.allclose(plant.data.ctrl.reshape(1, K), q_ref + mj.servo_kd / mj.servo_kp * qd_ref,
                       rtol=1e-12, atol=1e-12)


# -- torque limit, divergence guard --------------------------------------------------------------


def test_torque_limit_holds_and_the_plant_reports_mujocos_torque():
    """A servo far too weak for the gait saturates: every physics step's actuator force stays
    within the limit, reaches it, and plant.torque is the last step's actuator force."""
    limit = 0.5
    sc = _scenario(1, **{"mujoco.torque_limit": limit})
    plant = MujocoPlant(sc)
    plant.record_steps()
    forces = []
    step = plant.step

    def spy(command, dt):
        step(command, dt)
        forces.extend(plant.steps["torque"].reshape(-1, plant.torque.size).copy())

    plant.step = spy
    rec = simulate(sc, plant=plant, controller=OpenLoopGait(sc, omega=8.0), duration=1.0)
    assert rec.meta["completed"]
    f = np.abs(np.array(forces))
    assert len(f) == round(1.0 / sc.mujoco.timestep)
    assert f.max() == pytest.approx(limit) and np.all(f <= limit)
    assert (f >= limit * (1 - 1e-12)).mean() > 0.5        # mostly saturated
    assert np.array_equal(plant.torque.reshape(-1), forces[-1])


@pytest.mark.parametrize("setpoint", ["joint_law", "reference"])
def test_non_finite_servo_command_is_a_divergence(setpoint):
    """MuJoCo replaces a non-finite ctrl by 0 (a servo holding q = 0) and warns: the plant
    stops the run at that physics step instead of going on with a zeroed set point."""
    sc = _scenario(1, **{"mujoco.servo_setpoint": setpoint})
    plant = MujocoPlant(sc)
    K = plant.layout.n_joints
    bad = np.full((1, K), np.nan)
    cmd = JointCommand(bad, bad, bad, bad, 20.0, 5.0)
    with pytest.raises(PlantDiverged) as info:
        plant.step(cmd, sc.simulation.dt)
    assert info.value.signal == "mjWARN_BADCTRL"
    assert info.value.time < sc.simulation.dt
    assert np.all(np.isfinite(plant.torque))


def test_implicit_servo_damping_is_stable_beyond_the_explicit_bound():
    """k_v h / I far above 2 (the explicit-PD bound; I ≈ 1.0e-3-1.6e-3 kg m² here): a servo
    stepped to a new set point settles without chatter or blow-up, inside its limit."""
    sc = _scenario(1, **{"mujoco.servo_kp": 3000.0, "mujoco.servo_kd": 20.0,
                         "mujoco.torque_limit": 1000.0})   # never saturates
    plant = MujocoPlant(sc)
    m, d = plant.model, plant.data
    K = plant.layout.n_joints
    target = 0.3 * (-1.0) ** np.arange(K)
    assert sc.mujoco.servo_kd * m.opt.timestep / 1.6e-3 > 10
    peak = []
    for _ in range(300):
        d.ctrl[:] = target
        mujoco.mj_step(m, d)
        peak.append(np.abs(d.actuator_force).max())
    assert max(peak) < 1000.0
    assert np.abs(plant._q[0] - target).max() < 1e-3
    assert np.abs(plant._qd[0]).max() < 1e-2


# -- the set point follows the joint law -------------------------------------------------------------


def test_joint_law_setpoint_moves_the_joints_like_computed_torque():
    """servo_setpoint = "joint_law": the open-loop gait's joint error matches the simplified
    plant's error dynamics (13) (as under computed torque) to the servo's tracking error, on
    both friction models."""
    sc = _scenario(1)
    ref, runs = gait_on_both_plants(sc, omega=8.0, duration=4.0)
    alpha = sc.gait.amplitude
    for rec in runs.values():
        assert rec.meta["completed"]
        assert np.abs(rec["joint_err"] - ref["joint_err"]).max() < 0.02 * alpha
        assert np.abs(rec["joint_err"][rec.t >= 3.0]).max() < 0.02 * alpha


def test_setpoint_restarts_from_the_joints_on_sync():
    sc = _scenario(1)
    plant = MujocoPlant(sc)
    K = plant.layout.n_joints
    q = np.linspace(-0.2, 0.2, K)
    plant.set_robot(0, tail_xy=(0.0, 0.0), yaw=0.0, q=q, qd=np.ones(K))
    plant.sync()
    assert np.array_equal(plant.setpoint.q[0], q) and np.array_equal(plant.setpoint.qd[0], np.ones(K))


# -- closed loop ----------------------------------------------------------------------------------


def test_single_robot_converges_through_the_servos(paper_single):
    sc = paper_single.replace(**SERVO)
    rec = simulate(sc, plant="mujoco", duration=20.0)
    assert_single_robot_converges(rec, heading=0.06, speed=0.01, py=(0.5, np.inf),
                                  joint_err=0.03)
    assert np.abs(rec["lambda_dot"]).max() < 30.0          # no λ̇ runaway


def test_single_robot_through_servos_on_coulomb_contacts(paper_single):
    sc = paper_single.replace(**SERVO, **{"mujoco.friction": "coulomb"})
    rec = simulate(sc, plant="mujoco", duration=15.0)
    assert_single_robot_moves_on_coulomb(rec, speed_ratio=0.05, py=(0.3, np.inf))


def test_gait_command_switches_to_servos_with_gains(tmp_path, experiments_dir):
    out = tmp_path / "gait"
    g = run_gait_command(out, experiments_dir / "paper_single.toml", "--plant", "mujoco",
                         "--amplitude", "0.3", "--phase", "40", "--omega", "8", "--kp", "2500",
                         "--kd", "15", "--duration", "6")
    assert g["completed"] and 0.15 < g["mean_forward_speed"] < 0.25
    sc = cfg.load(out / "scenario.toml")
    assert sc.mujoco.actuation == "servo"
    assert (sc.mujoco.servo_kp, sc.mujoco.servo_kd) == (2500.0, 15.0)


@pytest.mark.slow
def test_paper_triangle_through_the_servos(paper_formation):
    """The goal: 60 s of the triangle through the servos reaches the formation, as computed
    torque does. Limits: 3 x the value measured on this tree (the largest over the robots)."""
    rec = simulate(paper_formation.replace(**SERVO), plant="mujoco")
    assert_formation_reached(rec, sync_err=3 * 0.0003, vt=3 * 0.00019,
                             cross_track_mean=3 * 0.0167, cross_track_final=3 * 0.041,
                             joint_err=3 * 0.0115)


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize("changes, message", [
    ({"mujoco.torque_limit": 0.0}, "mujoco.torque_limit = 0.0: allowed range is (0, inf)"),
    ({"mujoco.torque_limit": -5.0}, "mujoco.torque_limit = -5.0: allowed range is (0, inf)"),
    ({"mujoco.torque_limit": float("nan")}, "mujoco.torque_limit = nan: allowed range is (0, inf)"),
    ({"mujoco.torque_limit": 2e3},
     "mujoco.torque_limit = 2000.0: must not exceed mujoco.max_torque = 1000.0"),
    ({"mujoco.servo_kp": 0.0}, "mujoco.servo_kp = 0.0: allowed range is (0, inf)"),
    ({"mujoco.servo_kp": -100.0}, "mujoco.servo_kp = -100.0: allowed range is (0, inf)"),
    ({"mujoco.servo_kd": -1.0}, "mujoco.servo_kd = -1.0: allowed range is [0, inf)"),
    ({"mujoco.servo_kd": float("inf")}, "mujoco.servo_kd = inf: allowed range is [0, inf)"),
    ({"mujoco.servo_setpoint": "magic"},
     "mujoco.servo_setpoint = 'magic': allowed values are 'joint_law', 'reference'"),
])
def test_bad_servo_input_is_rejected_with_a_clear_message(changes, message):
    with pytest.raises(cfg.ConfigError) as info:
        cfg.Scenario().replace(**changes)
    assert message in str(info.value)
