"""Joint actuation: the joint law per physics step, computed torque (PFL) and servos."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from helpers import gait_on_both_plants, scenario
from snake_mj.control.paper import OpenLoopGait, PaperController
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.mujoco import MujocoPlant
from snake_mj.plants.mujoco.actuation import JointLaw
from snake_mj.core.joint_map import JointMap
from snake_mj.plants.mujoco.plant import _stage1
from snake_mj.core.interface import JointCommand


def _command(rng, R, K, k_p=20.0, k_d=5.0) -> JointCommand:
    return JointCommand(*(rng.normal(size=(R, K)) * s for s in (0.04, 0.3, 3.0, 30.0)), k_p, k_d)


def test_joint_law_is_the_commands_law_through_the_joint_map():
    rng = np.random.default_rng(0)
    R, K = 3, 9
    jm = JointMap(length=0.11)
    law = JointLaw(jm, R, K)
    for _ in range(5):
        cmd = _command(rng, R, K, k_p=rng.uniform(1, 50), k_d=rng.uniform(1, 10))
        law.set(cmd)
        for tau in (0.0, 0.0037, 0.01):
            q, qd = rng.normal(size=(R, K)) * 0.3, rng.normal(size=(R, K))
            expected = jm.to_q(cmd.accel(tau, jm.to_phi(q), jm.to_phi(qd)))
            assert np.allclose(law.accel(tau, q, qd), expected, rtol=1e-12, atol=1e-12)
            ref, ref_dot, _ = cmd.reference(tau)
            q_ref, qd_ref = law.reference(tau)
            assert np.allclose(q_ref, jm.to_q(ref), atol=1e-14)
            assert np.allclose(qd_ref, jm.to_q(ref_dot), atol=1e-13)


def test_joint_law_evaluates_other_command_types_literally():
    class Doubled(JointCommand):
        def accel(self, tau, phi, v_phi):
            return 2.0 * super().accel(tau, phi, v_phi)

    rng = np.random.default_rng(1)
    jm = JointMap(length=0.14)
    law = JointLaw(jm, 1, 4)
    base = _command(rng, 1, 4)
    cmd = Doubled(base.phi_ref, base.phi_dot_ref, base.phi_ddot_ref, base.phi_dddot_ref, 20.0, 5.0)
    law.set(cmd)
    q, qd = rng.normal(size=(1, 4)), rng.normal(size=(1, 4))
    assert np.allclose(law.accel(0.004, q, qd), jm.to_q(cmd.accel(0.004, jm.to_phi(q), jm.to_phi(qd))))


@pytest.mark.parametrize("n_robots", [1, 3])
def test_computed_torque_gives_mujocos_joint_accelerations_the_commanded_ones(n_robots):
    """In the plant's own loop: after every physics step MuJoCo's hinge accelerations (qacc,
    from its forward dynamics with the torques and the friction applied) equal q̈_des."""
    plant = MujocoPlant(scenario(n_robots))
    rng = np.random.default_rng(2)
    K, lay = plant.layout.n_joints, plant.layout
    for r in range(n_robots):
        plant.set_robot(r, tail_xy=rng.normal(size=2), yaw=rng.uniform(-3, 3),
                        q=rng.uniform(-0.4, 0.4, K), v_tail=rng.normal(size=2) * 0.2,
                        yaw_rate=rng.normal() * 0.5, qd=rng.normal(size=K))
    plant.sync()
    cmd = _command(rng, n_robots, K)
    jm = plant.joint_map
    first = jm.to_q(cmd.accel(0.0, jm.to_phi(plant._q), jm.to_phi(plant._qd)))
    plant.record_steps()
    plant.step(cmd, plant.scenario.simulation.dt)
    steps = plant.steps
    seen = steps["qacc_des"]
    qacc = steps["qacc"].reshape(-1, n_robots, lay.nv_r)[:, :, lay.root_nv:]
    assert len(seen) == len(qacc) == plant.n_sub
    assert np.allclose(seen[0], first, rtol=1e-12, atol=1e-12)     # the command's law
    for want, got in zip(seen, qacc):
        assert np.abs(want).max() > 0.0
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.array_equal(steps["torque"][-1], plant.torque)
    assert np.abs(plant.torque).max() > 0.0


def test_joint_tracking_on_both_friction_models():
    """The gait under the joint law (12): with viscous friction the MuJoCo joints follow the
    error dynamics (13) like the simplified plant's (the same transient from rest, to the
    physics step's Euler error); with Coulomb contacts (PFL on the previous step's contact
    forces) the joint error stays within a few per cent of the amplitude."""
    sc = scenario(1)
    ref, runs = gait_on_both_plants(sc, omega=8.0, duration=4.0)
    alpha = sc.gait.amplitude
    for friction, rec in runs.items():
        if friction == "viscous":
            assert np.abs(rec["joint_err"] - ref["joint_err"]).max() < 0.01 * alpha
        else:
            assert np.abs(rec["joint_err"][rec.t >= 3.0]).max() < 0.06 * alpha


def test_servo_respects_its_torque_limit_and_tracks():
    from snake_mj.simulation.runner import simulate

    def run(kp, kd, limit):
        sc = scenario(1, **{"mujoco.actuation": "servo", "mujoco.servo_kp": kp,
                            "mujoco.servo_kd": kd, "mujoco.torque_limit": limit})
        plant = MujocoPlant(sc)
        peaks = []
        step = plant.step

        def spy(command, dt):
            step(command, dt)
            peaks.append(np.abs(plant.torque).max())

        plant.step = spy
        rec = simulate(sc, plant=plant, controller=OpenLoopGait(sc, omega=4.0), duration=3.0)
        assert rec.meta["completed"]
        return rec, max(peaks), sc.gait.amplitude

    # saturating servo: the torque never exceeds the limit
    _, peak, _ = run(20.0, 1.0, 0.5)
    assert peak == pytest.approx(0.5)
    # a stiffer servo (explicit PD: k_d h / I_eff must stay well below 2) follows the gait
    # to a fraction of its amplitude (a PD loop without feedforward lags) and moves forward
    rec, peak, alpha = run(100.0, 2.0, 5.0)
    assert peak <= 5.0
    assert np.abs(rec["joint_err"][rec.t >= 1.0]).max() < 0.35 * alpha
    assert rec["vt"][rec.t >= 1.0].mean() > 0.05


def test_torque_beyond_max_torque_is_a_divergence():
    sc = scenario(1, **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
    plant = MujocoPlant(sc)
    state = plant.reset()
    ctrl = PaperController(sc)
    ctrl.reset(state)
    with pytest.raises(PlantDiverged) as info:
        plant.step(ctrl.step(0.0, state).command, sc.simulation.dt)
    assert info.value.signal == "joint torque"
    assert "mujoco.max_torque" in str(info.value) and info.value.time < sc.simulation.dt


def test_non_finite_state_is_a_divergence():
    sc = scenario(1)
    plant = MujocoPlant(sc)
    state = plant.reset()
    ctrl = PaperController(sc)
    ctrl.reset(state)
    cmd = ctrl.step(0.0, state).command
    plant.step(cmd, sc.simulation.dt)
    plant.data.qvel[4] = math.nan
    with pytest.raises(PlantDiverged) as info:
        plant.step(cmd, sc.simulation.dt)
    assert info.value.time == pytest.approx(2 * sc.simulation.dt, abs=sc.simulation.dt)
    assert info.value.signal in ("joint torque", "qpos", "qvel", "mjWARN_BADQACC")


def test_mujoco_warning_is_a_divergence():
    """A state whose accelerations blow up (bad qacc), with the torque bounded by a servo."""
    sc = scenario(1, **{"mujoco.actuation": "servo"})
    plant = MujocoPlant(sc)
    state = plant.reset()
    ctrl = OpenLoopGait(sc, omega=4.0)
    cmd = ctrl.step(0.0, state).command
    plant.data.qvel[plant.layout.root_nv:] = 1e8
    plant.sync()
    with pytest.raises(PlantDiverged) as info:
        plant.step(cmd, sc.simulation.dt)
    assert info.value.signal == "mjWARN_BADQACC"
    assert info.value.time == pytest.approx(0.0)      # the step it happened in
