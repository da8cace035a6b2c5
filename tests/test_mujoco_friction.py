"""The viscous ground friction law, checked against MuJoCo's own kinematics and dynamics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from helpers import mujoco_plant
from snake_mj.plants.mujoco import MujocoPlant
from snake_mj.plants.mujoco.friction import link_force
from snake_mj.plants.mujoco.plant import _stage1


def _random_motion(plant: MujocoPlant, seed: int = 0) -> None:
    """Every robot bent and moving: random root pose and velocity, joint angles and rates."""
    rng = np.random.default_rng(seed)
    K = plant.layout.n_joints
    for r in range(plant.layout.n_robots):
        plant.set_robot(r, tail_xy=rng.normal(size=2), yaw=rng.uniform(-math.pi, math.pi),
                        q=rng.uniform(-0.5, 0.5, K), v_tail=rng.normal(size=2) * 0.3,
                        yaw_rate=rng.normal(), qd=rng.normal(size=K))
    _stage1(plant.model, plant.data)


def test_link_forces_equal_the_formula():
    p = mujoco_plant(2)
    _random_motion(p, 1)
    p.friction.apply()
    m, d = p.model, p.data
    rt = p.scenario.robot
    vel = np.zeros(6)
    force = p.friction.force.reshape(-1, 3)
    for k, b in enumerate(range(p.layout.body0, p.layout.body0 + 2 * p.layout.n_links)):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)   # at the link com
        angle = math.atan2(d.ximat[b][3], d.ximat[b][0])
        expected = link_force(rt.c_t, rt.c_n, angle, vel[3:5])
        assert np.allclose(force[k, :2], expected, rtol=1e-12, atol=1e-14)
        assert np.allclose(force[k, 2:], 0.0)
        # along / across the link: -c_t v_t and -c_n v_n
        t = np.array([math.cos(angle), math.sin(angle)])
        n = np.array([-t[1], t[0]])
        assert expected @ t == pytest.approx(-rt.c_t * (vel[3:5] @ t))
        assert expected @ n == pytest.approx(-rt.c_n * (vel[3:5] @ n))
    assert not d.xfrc_applied.any()                  # applied as generalised forces


def test_generalised_forces_are_the_jacobian_transpose_of_the_link_forces():
    """The backward pass gives Σ J_iᵀ f_i: against mj_jacBodyCom, and against what MuJoCo
    itself makes of the same forces applied at the link centres (xfrc_applied)."""
    p = mujoco_plant(2)
    _random_motion(p, 2)
    m, d = p.model, p.data
    p.friction.apply()
    qfrc = p.friction.qfrc.copy()
    assert np.array_equal(d.qfrc_applied, qfrc)
    jac = np.zeros((3, m.nv))
    expected = np.zeros(m.nv)
    for k, b in enumerate(range(p.layout.body0, p.layout.body0 + 2 * p.layout.n_links)):
        mujoco.mj_jacBodyCom(m, d, jac, None, b)
        expected += jac.T @ p.friction.force.reshape(-1, 3)[k]
        d.xfrc_applied[b][:3] = p.friction.force.reshape(-1, 3)[k]
    assert np.allclose(qfrc, expected, rtol=1e-12, atol=1e-12)
    assert np.abs(qfrc).max() > 0.1
    d.qfrc_applied[:] = 0.0
    mujoco.mj_fwdAcceleration(m, d)
    applied = d.qfrc_smooth - d.qfrc_passive + d.qfrc_bias     # what xfrc_applied contributes
    assert np.allclose(applied, qfrc, rtol=1e-12, atol=1e-12)


def test_translating_straight_snake_decelerates_by_the_law():
    """A straight snake sliding at 30° to its axis, no joint torques: every link (and the centre
    of mass) accelerates by f/m, the joints do not move, and MuJoCo integrates v_t, v_n with
    the time constants m/c_t, m/c_n."""
    p = mujoco_plant(1)
    m, d = p.model, p.data
    rt = p.scenario.robot
    yaw, v0 = 0.3, 0.2
    vdir = yaw + math.radians(30.0)
    p.set_robot(0, tail_xy=(0.0, 0.0), yaw=yaw, q=np.zeros(9),
                v_tail=(v0 * math.cos(vdir), v0 * math.sin(vdir)))
    _stage1(m, d)
    p.friction.apply()                                 # into qfrc_applied
    mujoco.mj_fwdAcceleration(m, d)
    f = link_force(rt.c_t, rt.c_n, yaw, [v0 * math.cos(vdir), v0 * math.sin(vdir)])
    # root slides (in the body frame rotated by qpos0's yaw = 0 here), yaw and joints
    assert np.allclose(d.qacc_smooth[:2], f / rt.link_mass, atol=1e-12)
    assert np.allclose(d.qacc_smooth[2:], 0.0, atol=1e-10)
    # integrate 1 s without torques: v_t and v_n decay exponentially
    T = 1.0
    for _ in range(int(round(T / p.h))):
        _stage1(m, d)
        p.friction.apply()
        mujoco.mj_step2(m, d)
    _stage1(m, d)
    st = p.estimator.update(T)
    vt0, vn0 = v0 * math.cos(math.radians(30.0)), v0 * math.sin(math.radians(30.0))
    assert st.vt[0] == pytest.approx(vt0 * math.exp(-rt.c_t / rt.link_mass * T), rel=2e-3)
    assert st.vn[0] == pytest.approx(vn0 * math.exp(-rt.c_n / rt.link_mass * T), rel=5e-3)
    assert st.theta[0] == pytest.approx(yaw, abs=1e-9)
    assert np.allclose(st.phi, 0.0, atol=1e-12)


def test_coulomb_scene_has_no_viscous_forces():
    p = mujoco_plant(1, **{"mujoco.friction": "coulomb"})
    assert p.friction is None
