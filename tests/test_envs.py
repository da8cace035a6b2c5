"""snake_mj.envs: dm_env conformance on every task and plant, seeding, specs, divergence,
reset without recompiling, and the paper's controller as a policy against a random one."""

from __future__ import annotations

import itertools
import re
import time
import unittest

import dm_env
import numpy as np
import pytest
from dm_control.rl import control
from dm_env import test_utils

from snake_mj.core import config as cfg
from snake_mj.envs import TASKS, load
from snake_mj.envs.policy import PaperPolicy
from snake_mj.envs.tasks import (ACTIONS, LAMBDA_DOT_MAX, OBSERVATION_BOUNDS, PHI_O_MAX,
                                 PHI_REF_MARGIN)

CASES = [(task, plant) for task in TASKS for plant in ("simplified", "mujoco")]


def _random_actions(env, seed, n):
    spec, rs = env.action_spec(), np.random.RandomState(seed)
    return [rs.uniform(spec.minimum, spec.maximum) for _ in range(n)]


def _conformance(task: str, plant: str, action: str):
    class Conformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self):
            return load(task, plant=plant, random=0, time_limit=0.2, action=action)  # 20 steps

        def make_action_sequence(self):   # 45 steps: past two episode ends
            yield from _random_actions(self.environment, 1, 45)

    Conformance.__name__ = Conformance.__qualname__ = f"TestConformance_{task}_{plant}_{action}"
    return Conformance


for (_task, _plant), _action in itertools.product(CASES, ACTIONS):
    _cls = _conformance(_task, _plant, _action)
    globals()[_cls.__name__] = _cls
del _cls


def _episode(env, actions):
    out = [env.reset()]
    for a in actions:
        out.append(env.step(a))
        if out[-1].last():
            break
    return out


@pytest.mark.parametrize("task,plant", CASES)
def test_same_seed_same_episode_other_seed_other_start(task, plant):
    env_a, env_b = (load(task, plant=plant, random=7, time_limit=0.5) for _ in range(2))
    actions = _random_actions(env_a, 2, 50)
    a, b = _episode(env_a, actions), _episode(env_b, actions)
    assert len(a) == len(b) == 51 and a[-1].last()
    for sa, sb in zip(a, b):
        for k in sa.observation:
            np.testing.assert_array_equal(sa.observation[k], sb.observation[k], err_msg=k)
    other = load(task, plant=plant, random=8).reset().observation
    assert not np.allclose(other["theta"], a[0].observation["theta"])
    assert not np.allclose(other["py"], a[0].observation["py"])


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_zero_ranges_start_at_the_scenario_pose_and_ranges_bound_the_start(plant):
    sc = cfg.load("experiments/paper_formation.toml")
    y0 = np.array([rb.y0 for rb in sc.formation.robots])
    obs = load("formation", plant=plant, random=0, heading_range=0.0,
               lateral_range=0.0).reset().observation
    np.testing.assert_allclose(obs["theta"], 0.0, atol=1e-9)
    np.testing.assert_allclose(obs["py"], y0, atol=1e-9)
    y_path = np.array([rb.y_path for rb in sc.formation.robots])
    np.testing.assert_allclose(obs["cross_track"], y0 - y_path, atol=1e-9)
    np.testing.assert_allclose(obs["heading_error"], np.arctan((y0 - y_path) / 2.8), atol=1e-9)
    np.testing.assert_allclose(obs["speed_error"], 0.1 - 0.2, atol=1e-9)
    # all start at x = 0; robot 2 should lead by 1 m: Γ(p_x - D_x) = (1, -2, 1) for γ = 1
    np.testing.assert_allclose(obs["sync_error"], [1.0, -2.0, 1.0], atol=1e-9)
    env = load("formation", plant=plant, random=0, heading_range=0.05, lateral_range=0.02)
    for _ in range(5):
        obs = env.reset().observation
        assert np.all(np.abs(obs["theta"]) <= 0.05 + 1e-9)
        assert np.all(np.abs(obs["py"] - y0) <= 0.02 + 1e-6)


@pytest.mark.parametrize("task,plant", CASES)
def test_specs_conform_and_observations_stay_finite(task, plant):
    env = load(task, plant=plant, random=3, time_limit=2.0)
    spec = env.action_spec()
    n = env.physics.n_robots
    assert spec.shape == (n, 2)
    np.testing.assert_array_equal(spec.minimum, np.tile([-PHI_O_MAX, 0.0], (n, 1)))
    np.testing.assert_array_equal(spec.maximum, np.tile([PHI_O_MAX, LAMBDA_DOT_MAX], (n, 1)))
    obs_spec = env.observation_spec()
    expected = {"phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt", "gait_phase",
                "cross_track", "heading_error", "speed_error"} | ({"sync_error"} if
                                                                  task == "formation" else set())
    assert set(obs_spec) == expected
    bounded = {k for k, s in obs_spec.items() if isinstance(s, dm_env.specs.BoundedArray)}
    assert bounded == {"gait_phase"} and set(OBSERVATION_BOUNDS) == bounded
    assert (obs_spec["gait_phase"].minimum, obs_spec["gait_phase"].maximum) == (-1.0, 1.0)
    reward_spec = env.reward_spec()                  # bounded as PathTask documents: [0, 1]
    assert isinstance(reward_spec, dm_env.specs.BoundedArray) and reward_spec.shape == ()
    assert (reward_spec.minimum, reward_spec.maximum, reward_spec.dtype) == (0.0, 1.0, np.float64)
    steps = _episode(env, _random_actions(env, 4, 250))
    assert steps[-1].last() and len(steps) == 201 and steps[-1].discount == 1.0
    for ts in steps:
        for k, s in obs_spec.items():
            s.validate(ts.observation[k])
            assert np.all(np.isfinite(ts.observation[k])), k
        if not ts.first():
            reward_spec.validate(np.float64(ts.reward))
            assert 0.0 <= ts.reward <= 1.0


def test_actions_are_clipped_to_the_spec():
    env = load("track", random=0)
    env.reset()
    env.step(np.array([[1.0, 1e6]]))
    assert env.physics.phi_o[0] == PHI_O_MAX and env.physics.lam_dot[0] == LAMBDA_DOT_MAX


def test_actions_are_reached_at_the_end_of_the_step_along_a_ramp():
    env = load("formation", random=0)
    env.reset()
    ph = env.physics
    a0, a1 = np.tile([0.01, 10.0], (3, 1)), np.tile([-0.02, 20.0], (3, 1))
    env.step(a0)
    lam0 = ph.lam.copy()
    env.step(a1)
    np.testing.assert_allclose(ph.lam - lam0, 0.5 * (10.0 + 20.0) * ph.dt, rtol=1e-12)
    np.testing.assert_array_equal(np.stack([ph.phi_o, ph.lam_dot], -1), a1)


def test_paper_policy_through_the_env_is_the_paper_closed_loop_on_the_simplified_plant():
    """Measured over 10 s: |Δp_y| 2.7 mm, |Δθ| 2.6 mrad (φ̈_o, φ⃛_o of the filter dropped)."""
    import snake_mj
    env = load("track", random=0, time_limit=10.0, heading_range=0.0, lateral_range=0.0)
    policy = PaperPolicy(env.physics.scenario, env.action_spec())
    ts = env.reset()
    obs = [ts.observation]
    while not ts.last():
        ts = env.step(policy(ts))
        obs.append(ts.observation)
    rec = snake_mj.simulate(env.physics.scenario, plant="simplified", duration=10.0)
    for key, tol in (("py", 0.01), ("theta", 0.01), ("vt", 0.005)):
        got = np.array([o[key][0] for o in obs])
        assert len(got) == len(rec[key]) == 1001
        assert np.abs(got - rec[key][:, 0]).max() < tol, key


def test_unknown_task_names_the_choices():
    with pytest.raises(cfg.ConfigError, match="'track', 'formation'"):
        load("swim")


def test_divergence_ends_the_episode_and_raises_as_physics_error():
    sc = cfg.load("experiments/paper_single.toml").replace(
        **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
    env = load("track", plant="mujoco", scenario=sc, random=0)
    env.reset()
    ts = env.step(np.array([[0.0, LAMBDA_DOT_MAX]]))
    assert ts.last() and ts.discount == 0.0 and ts.reward == 0.0
    assert all(np.all(np.isfinite(v)) for v in ts.observation.values())
    with pytest.raises(control.PhysicsError, match="joint torque"):
        env.physics.check_divergence()
    assert env.step(np.array([[0.0, 1.0]])).first()        # the next step starts an episode
    env.physics.check_divergence()


def test_mujoco_reset_reuses_the_compiled_scene_in_under_2_ms():
    env = load("formation", plant="mujoco", random=0)
    model = env.physics.plant.model
    env.reset()
    for a in _random_actions(env, 0, 20):
        env.step(a)
    times = []
    for _ in range(30):
        t0 = time.perf_counter()
        ts = env.reset()
        times.append(time.perf_counter() - t0)
        assert ts.first() and env.physics.time() == 0.0
    assert env.physics.plant.model is model
    assert np.median(times) < 2e-3, f"median reset {np.median(times) * 1e3:.2f} ms"


@pytest.mark.parametrize("task,plant,margin", [("track", "simplified", 1.5), ("track", "mujoco", 1.5),
                                               ("formation", "simplified", 5.0),
                                               ("formation", "mujoco", 5.0)])
def test_paper_policy_beats_random_policies(task, plant, margin):
    """20 s episodes; measured: track 813 vs at best 256 (simplified), 944 vs 445 (MuJoCo);
    formation 809 vs 51, 893 vs 116 (random seeds 0-2). Random actions do not diverge."""
    env = load(task, plant=plant, random=0, time_limit=20.0)
    policy = PaperPolicy(env.physics.scenario, env.action_spec())
    spec = env.action_spec()
    returns = {}
    for name in ("paper", 0, 1, 2):
        rs = np.random.RandomState(name if name != "paper" else 0)
        ts, total = env.reset(), 0.0
        while not ts.last():
            ts = env.step(policy(ts) if name == "paper" else rs.uniform(spec.minimum, spec.maximum))
            total += ts.reward
        assert env.physics.diverged is None and ts.discount == 1.0
        returns[name] = total
    best_random = max(returns[k] for k in (0, 1, 2))
    assert returns["paper"] > margin * best_random, returns


@pytest.mark.parametrize("task,plant", CASES)
def test_joint_actions_are_bounded_ramped_and_tracked(task, plant):
    """φ_ref in ±(α + PHI_REF_MARGIN) per robot and joint; a held φ_ref is reached through
    (13) (k_p = 20, k_d = 5: within 1 mm after 3 s on both plants;
    measured 0.04 mm on either)."""
    env = load(task, plant=plant, random=0, time_limit=3.0, action="joints")
    n, k = env.physics.n_robots, env.physics.scenario.robot.n_links - 1
    spec = env.action_spec()
    assert spec.shape == (n, k) and np.all(spec.maximum == 0.045 + PHI_REF_MARGIN)
    np.testing.assert_array_equal(spec.minimum, -spec.maximum)
    target = 0.03 * np.sin(np.arange(k))[None].repeat(n, 0)
    ts = env.reset()
    ph = env.physics
    ts = env.step(target)
    np.testing.assert_array_equal(ph.phi_ref, target)            # reached at the period's end
    while not ts.last():
        ts = env.step(10.0 * target)                             # clipped to the bound
        np.testing.assert_array_equal(ph.phi_ref, np.clip(10.0 * target, spec.minimum,
                                                          spec.maximum))
    err = np.abs(ts.observation["phi"] - ph.phi_ref).max()
    assert err < 1e-3
    with pytest.raises(cfg.ConfigError, match="action = 'torque': allowed values are 'gait'"):
        load(task, action="torque")


def test_an_action_of_another_shape_is_refused_naming_the_spec_shape():
    """A flat action of the right size was once reshaped silently (robot-major or not, a
    guess); another size gave numpy's reshape error."""
    env = load("formation", random=0)
    env.reset()
    spec = env.action_spec()
    for bad in (np.zeros(spec.shape).ravel(), np.zeros((2, 2)), np.zeros((3, 2, 1))):
        with pytest.raises(cfg.ConfigError, match=re.escape(
                f"action (phi_o, lambda_dot) has shape {bad.shape}: expected shape (3, 2)")):
            env.step(bad)
    ph = env.physics
    with pytest.raises(cfg.ConfigError, match=r"set_control: control has shape \(6,\): expected "
                       r"shape \(3, 2\)"):
        ph.set_control(np.zeros(6))
    with pytest.raises(cfg.ConfigError, match=r"set_joint_control: phi_ref has shape"):
        ph.set_joint_control(np.zeros(ph.phi_ref.size))


def test_a_fresh_environment_steps_into_its_reset_ignoring_the_action():
    """dm_control's reset-on-first-step, as docs/envs.md's snippet says: a fresh environment's
    first ``step`` is the reset (FIRST, reward None), its action is not applied."""
    env = load("track", random=0)
    ts = env.step(np.array([[PHI_O_MAX, LAMBDA_DOT_MAX]]))
    assert ts.first() and ts.reward is None and ts.discount is None
    assert env.physics.time() == 0.0 and env.physics.lam_dot_end[0] == 0.0
    ts = env.step(np.array([[PHI_O_MAX, LAMBDA_DOT_MAX]]))
    assert ts.mid() and env.physics.lam_dot[0] == LAMBDA_DOT_MAX


def test_the_period_command_is_the_gait_10_along_the_ramp_of_the_action():
    """SnakePhysics.command(): the gait (10) at the period's start, with λ̇ and φ_o ramping to
    the action over the period (λ̈ = Δλ̇ / dt, φ̇_o = Δφ_o / dt held), written out here."""
    from snake_mj.control.gait import scenario_phases
    env = load("formation", plant="simplified", random=0)
    ph = env.physics
    ph.lam, ph.lam_dot, ph.phi_o = np.array([0.3, 1.1, -2.0]), np.array([5.0, 9.0, 0.0]), \
        np.array([0.01, -0.02, 0.0])
    ph.set_control(np.array([[0.03, 7.0], [-0.02, 12.0], [0.05, 40.0]]))
    cmd, lam_ddot = ph.command()
    a, dt = ph.scenario.gait.amplitude, ph.dt
    arg = ph.lam[:, None] + scenario_phases(ph.scenario)[None, :]
    ld, ldd = ph.lam_dot[:, None], ((ph.lam_dot_end - ph.lam_dot) / dt)[:, None]
    s, c = a * np.sin(arg), a * np.cos(arg)
    np.testing.assert_allclose(lam_ddot, ldd[:, 0], rtol=1e-15)
    np.testing.assert_allclose(cmd.phi_ref, s + ph.phi_o[:, None], rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(cmd.phi_dot_ref, ld * c + ((ph.phi_o_end - ph.phi_o) / dt)[:, None],
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(cmd.phi_ddot_ref, ldd * c - ld ** 2 * s, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(cmd.phi_dddot_ref, -3 * ld * ldd * s - ld ** 3 * c, rtol=1e-13,
                               atol=1e-11)
