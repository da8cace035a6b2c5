"""The reduced-state estimator returns the true CM, heading and velocities of known poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import mujoco_plant
from snake_mj.core import config as cfg
from snake_mj.core.kinematics import chain_poses
from snake_mj.plants.mujoco import MujocoPlant


def _place(plant: MujocoPlant, r: int, theta: float, px: float, py: float, q, **vel) -> np.ndarray:
    """Put robot r at the chain pose of (θ, p, q) (snake_mj.core.kinematics.chain_poses)."""
    l = plant.scenario.robot.link_length
    poses = chain_poses(np.array(theta), np.array(px), np.array(py), np.asarray(q), l)
    x1, y1, a1 = poses[0]
    plant.set_robot(r, tail_xy=(x1 - 0.5 * l * math.cos(a1), y1 - 0.5 * l * math.sin(a1)),
                    yaw=a1, q=q, **vel)
    return poses


@pytest.mark.parametrize("friction", ["viscous", "coulomb"])
def test_known_poses(friction):
    plant = mujoco_plant(2, **{"mujoco.friction": friction})
    rng = np.random.default_rng(3)
    K = plant.layout.n_joints
    truth = []
    for r in range(2):
        theta, px, py, q = rng.uniform(-3, 3), rng.normal(), rng.normal(), rng.uniform(-0.5, 0.5, K)
        poses = _place(plant, r, theta, px, py, q)
        truth.append((theta, px, py, q, poses))
    plant.estimator.theta = np.array([t[0] for t in truth])    # the branch to unwrap against
    st = plant.sync()
    jm = plant.joint_map
    for r, (theta, px, py, q, poses) in enumerate(truth):
        assert st.theta[r] == pytest.approx(theta, abs=1e-9)
        assert st.px[r] == pytest.approx(px, abs=1e-9) and st.py[r] == pytest.approx(py, abs=1e-9)
        assert np.allclose(st.phi[r], jm.to_phi(q), atol=1e-12)
        lp = plant.link_poses()[r]
        assert np.allclose(lp, poses, atol=1e-9)
        assert np.allclose(st.vt[r], 0.0) and np.allclose(st.v_theta[r], 0.0)


def test_velocities_of_a_rigid_motion():
    """A bent snake translating with the tail at v and turning at ω about the tail, joints at
    rest: v_θ = ω, the CM velocity is v + ω × (p - tail), seen in the heading frame."""
    plant = mujoco_plant()
    K = plant.layout.n_joints
    rng = np.random.default_rng(4)
    q = rng.uniform(-0.3, 0.3, K)
    v, w = np.array([0.12, -0.05]), 0.7
    _place(plant, 0, 0.4, 1.0, 2.0, q, v_tail=tuple(v), yaw_rate=w)
    plant.estimator.theta = np.array([0.4])
    st = plant.sync()
    l = plant.scenario.robot.link_length
    tail = plant.data.xpos[plant.layout.body0][:2]
    rel = np.array([st.px[0], st.py[0]]) - tail
    vcm = v + w * np.array([-rel[1], rel[0]])
    th = st.theta[0]
    assert st.v_theta[0] == pytest.approx(w, abs=1e-12)
    assert st.vt[0] == pytest.approx(vcm @ [math.cos(th), math.sin(th)], abs=1e-12)
    assert st.vn[0] == pytest.approx(vcm @ [-math.sin(th), math.cos(th)], abs=1e-12)
    assert np.allclose(st.v_phi, 0.0)
    # joint rates map through the joint map
    qd = rng.normal(size=K)
    _place(plant, 0, 0.4, 1.0, 2.0, q, qd=qd)
    st = plant.sync()
    assert np.allclose(st.v_phi[0], plant.joint_map.to_phi(qd), atol=1e-12)
    assert l > 0


def test_heading_is_continuous_across_pi_and_over_turns():
    plant = mujoco_plant()
    K = plant.layout.n_joints
    q = 0.3 * np.sin(np.arange(K))                          # links straddle ±π at θ ≈ π
    plant.estimator.theta = np.array([3.0])
    thetas = np.linspace(3.0, 3.0 + 5 * 2 * math.pi, 400)  # five turns, 0.08 rad apart
    got = []
    for th in thetas:
        _place(plant, 0, th, 0.0, 0.0, q)
        got.append(plant.sync().theta[0])
    assert np.allclose(got, thetas, atol=1e-9)
    # and back, clockwise, through -π and beyond
    back = np.linspace(thetas[-1], thetas[-1] - 8 * 2 * math.pi, 640)
    got = []
    for th in back:
        _place(plant, 0, th, 0.0, 0.0, q)
        got.append(plant.sync().theta[0])
    assert np.allclose(got, back, atol=1e-9)
    # link poses' angles follow θ's branch
    lp = plant.link_poses()[0]
    assert lp[:, 2].mean() == pytest.approx(plant.state().theta[0], abs=1e-9)


def test_pt_integrates_vt():
    """A straight snake sliding along its axis: p_t is the distance travelled."""
    sc = cfg.Scenario().replace(**{"robot.c_t": 1e-9, "robot.c_n": 1.0,
                                   "formation.robots": [{"id": 1, "vt0": 0.1}]})
    plant = MujocoPlant(sc)
    st = plant.reset()
    zero = np.zeros((1, plant.layout.n_joints))
    from snake_mj.core.interface import JointCommand
    cmd = JointCommand(zero, zero, zero, zero, 20.0, 5.0)
    x0 = st.px[0]
    for _ in range(50):
        plant.step(cmd, sc.simulation.dt)
    st = plant.state()
    assert st.pt[0] == pytest.approx(st.px[0] - x0, rel=1e-6)
    assert st.pt[0] == pytest.approx(0.05, rel=1e-6)
