"""The Gymnasium adapter: gymnasium's env checker, a vector env, seeding, truncation at the
time limit and termination on divergence."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from snake_mj.core import config as cfg  # noqa: E402
from snake_mj.envs.gym import IDS, SnakeGymEnv, register  # noqa: E402


@pytest.mark.parametrize("task,plant,flatten,action", [
    ("track", "simplified", True, "gait"), ("formation", "mujoco", True, "joints"),
    ("formation", "simplified", False, "gait")])
def test_gymnasium_env_checker_passes(task, plant, flatten, action):
    env = SnakeGymEnv(task, plant=plant, flatten=flatten, action=action, time_limit=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")        # the checker's warnings fail the test too
        # the observations are unbounded (the dm_env specs are unbounded Arrays)
        warnings.filterwarnings("ignore", message=".*observation space (min|max)imum value is")
        check_env(env, skip_render_check=True)


def test_flat_observation_is_the_dict_in_spec_order():
    flat, nested = SnakeGymEnv("formation", friction_range=0.1), SnakeGymEnv("formation",
                                                                             flatten=False)
    obs, info = flat.reset(seed=3)
    d, _ = nested.reset(seed=3)
    assert obs.shape == flat.observation_space.shape and set(d) == set(flat.observation_keys)
    for k, sl in flat.observation_keys.items():
        np.testing.assert_array_equal(obs[sl], np.ravel(d[k]), err_msg=k)
    assert info["time"] == 0.0 and info["diverged"] is None and set(info["friction"]) == {"c_t", "c_n"}


def test_same_seed_same_episode_and_time_limit_truncates():
    env = SnakeGymEnv("track", time_limit=0.05, friction_range=0.2)
    runs = []
    for seed in (11, 11, 12):
        obs, info = env.reset(seed=seed)
        out, done = [obs], False
        while not done:
            obs, r, terminated, truncated, info = env.step(np.array([[0.01, 15.0]]))
            out.append(obs)
            done = terminated or truncated
        assert truncated and not terminated and len(out) == 6
        runs.append((np.array(out), info["friction"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] != runs[2][1]
    assert not np.allclose(runs[0][0][0], runs[2][0][0])


def test_divergence_terminates():
    sc = cfg.load("experiments/paper_single.toml").replace(
        **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
    env = SnakeGymEnv("track", plant="mujoco", scenario=sc)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([[0.0, 40.0]]))
    assert terminated and not truncated and reward == 0.0 and "joint torque" in info["diverged"]
    assert np.all(np.isfinite(obs))


def test_sync_vector_env_of_two_runs_and_make_finds_the_ids():
    register()
    register()                                               # idempotent
    vec = gymnasium.vector.SyncVectorEnv(
        [lambda: SnakeGymEnv("formation", time_limit=0.05)] * 2)
    obs, _ = vec.reset(seed=[0, 1])
    assert obs.shape == (2,) + vec.single_observation_space.shape
    assert not np.allclose(obs[0], obs[1])                   # other seeds, other starts
    for _ in range(8):                                       # past the 5-step limit: autoreset
        obs, reward, terminated, truncated, _ = vec.step(vec.action_space.sample())
        assert obs.shape[0] == reward.shape[0] == 2 and np.all(np.isfinite(obs))
    vec.close()
    for env_id, task in IDS.items():
        env = gymnasium.make(env_id, time_limit=0.05)
        assert env.unwrapped.dm_env.task.__class__.__name__.lower() == task
        env.reset(seed=0)
        env.step(env.action_space.sample())


@pytest.mark.parametrize("end", ["truncated", "terminated"])
def test_step_after_the_episode_ended_asks_for_reset(end):
    """Gymnasium's convention (OrderEnforcing): no step before reset or after the end; the
    dm_env below would start a new episode silently (and give a reward of None)."""
    if end == "truncated":
        env, action = SnakeGymEnv("track", time_limit=0.02), np.array([[0.0, 10.0]])
    else:
        sc = cfg.load("experiments/paper_single.toml").replace(
            **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
        env, action = SnakeGymEnv("track", plant="mujoco", scenario=sc), np.array([[0.0, 40.0]])
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"before reset\(\)"):
        env.step(action)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert (terminated, truncated) == (end == "terminated", end == "truncated")
    t_end = info["time"]
    for _ in range(2):   # asked again, never a new episode behind the caller's back
        with pytest.raises(gymnasium.error.ResetNeeded,
                           match=rf"step\(\) called after the episode ended \({end}\); call reset\(\)"):
            env.step(action)
    assert env.dm_env.physics.time() == t_end
    obs, info = env.reset(seed=0)
    assert info["time"] == 0.0
    env.step(action)                                        # a new episode runs
    env.close()


@pytest.mark.parametrize("action", ["gait", "joints"])
def test_an_action_must_have_exactly_the_action_space_shape(action):
    env = SnakeGymEnv("formation", action=action, time_limit=1.0)
    env.reset(seed=0)
    shape = env.action_space.shape
    good = env.action_space.sample()
    for bad in (good.ravel(), good[:-1], good[..., None], good.T, np.zeros(3), 0.0):
        if np.shape(bad) == shape:
            continue
        with pytest.raises(cfg.ConfigError,
                           match=rf"has shape {re.escape(str(np.shape(bad)))}: expected shape "
                           rf"{re.escape(str(shape))}"):
            env.step(bad)
    with pytest.raises(cfg.ConfigError, match="expected a numeric array"):
        env.step([[0.0, "x"]] * 3)
    assert env.dm_env.physics.time() == 0.0                  # nothing was stepped
    _, _, terminated, truncated, info = env.step(good)       # the episode goes on
    assert not (terminated or truncated) and info["time"] > 0
    env.close()
