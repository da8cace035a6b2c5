"""The Gymnasium adapter: gymnasium's env checker and what Stable-Baselines3's checks of the
spaces, the normalised actions and their mapping, a vector env, seeding, truncation at the time
limit and termination on divergence, ``rgb_array`` rendering and Gymnasium's RecordVideo."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from gymnasium import spaces  # noqa: E402

from helpers import decode_video  # noqa: E402
from snake_mj.core import config as cfg  # noqa: E402
from snake_mj.envs.gym import IDS, SnakeGymEnv, register  # noqa: E402
from snake_mj.envs.tasks import LAMBDA_DOT_MAX, PHI_O_MAX, PHI_REF_MARGIN  # noqa: E402


@pytest.mark.parametrize("task,plant,flatten,action", [
    ("track", "simplified", True, "gait"), ("formation", "mujoco", True, "joints"),
    ("formation", "simplified", False, "gait")])
def test_gymnasium_env_checker_passes(task, plant, flatten, action):
    env = SnakeGymEnv(task, plant=plant, flatten=flatten, action=action, time_limit=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")        # the checker's warnings fail the test too
        # the observations but gait_phase are unbounded (OBSERVATION_BOUNDS, documented)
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
    action = env.normalized_action([[0.01, 15.0]])           # φ_o [m], λ̇ [rad/s]
    runs = []
    for seed in (11, 11, 12):
        obs, info = env.reset(seed=seed)
        out, done = [obs], False
        while not done:
            obs, r, terminated, truncated, info = env.step(action)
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
    obs, reward, terminated, truncated, info = env.step(np.array([[0.0, 1.0]]))  # λ̇ = 40 rad/s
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
        env, action = SnakeGymEnv("track", time_limit=0.02), np.array([[0.0, -0.5]])
    else:
        sc = cfg.load("experiments/paper_single.toml").replace(
            **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
        env, action = SnakeGymEnv("track", plant="mujoco", scenario=sc), np.array([[0.0, 1.0]])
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


def assert_stable_baselines3_accepts_the_spaces(env) -> None:
    """What ``stable_baselines3.common.env_checker.check_env`` checks of the spaces, written out
    (SB3 is not a test dependency: it brings torch). It warns unless the action space is a
    symmetric, normalised ([-1, 1]) float32 Box, asserts its bounds are finite, warns unless a
    Box observation is 1-D (or an image), and asserts every returned observation has the
    space's shape, a dtype that casts to it and lies within its bounds, and holds no NaN or
    inf over 10 random steps (its VecCheckNan)."""
    a, o = env.action_space, env.observation_space
    assert isinstance(a, spaces.Box) and a.dtype == np.float32
    assert np.all(np.isfinite(a.low)) and np.all(np.isfinite(a.high))
    assert np.all(np.abs(a.low) == np.abs(a.high)) and np.all(a.low == -1) and np.all(a.high == 1)
    assert isinstance(o, spaces.Box) and len(o.shape) == 1
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        assert obs.shape == o.shape and np.can_cast(obs.dtype, o.dtype) and obs.dtype == o.dtype
        assert np.all(obs >= o.low) and np.all(obs <= o.high) and o.contains(obs)
        assert np.all(np.isfinite(obs))
        obs, reward, terminated, truncated, _ = env.step(a.sample())
        assert isinstance(reward, float) and 0.0 <= reward <= 1.0
        assert not (terminated or truncated)


@pytest.mark.parametrize("task,plant,action", [("track", "simplified", "gait"),
                                               ("formation", "mujoco", "gait"),
                                               ("formation", "simplified", "joints")])
def test_the_default_spaces_are_what_stable_baselines3_asks_for(task, plant, action):
    env = SnakeGymEnv(task, plant=plant, action=action, time_limit=0.5)
    assert_stable_baselines3_accepts_the_spaces(env)
    keys = env.observation_keys
    low, high = env.observation_space.low, env.observation_space.high
    assert np.all(low[keys["gait_phase"]] == -1) and np.all(high[keys["gait_phase"]] == 1)
    rest = np.ones(low.shape, bool)
    rest[keys["gait_phase"]] = False
    assert np.all(np.isinf(low[rest])) and np.all(np.isinf(high[rest]))  # documented: unbounded
    physical = SnakeGymEnv(task, plant=plant, action=action, normalize_actions=False)
    spec = physical.dm_env.action_spec()            # the escape: the dm spec, physical units
    assert physical.action_space.dtype == np.float64
    np.testing.assert_array_equal(physical.action_space.low, spec.minimum)
    np.testing.assert_array_equal(physical.action_space.high, spec.maximum)
    nested = SnakeGymEnv(task, plant=plant, flatten=False)
    assert nested.observation_space["gait_phase"].low.min() == -1.0
    assert np.isinf(nested.observation_space["px"].low).all()


def test_normalised_actions_map_affinely_onto_the_physical_ones():
    """The mapping of SnakeGymEnv's docstring table, and a normalised step is the physical one."""
    env = SnakeGymEnv("formation", time_limit=0.1)
    a = np.array([[-1, -1], [0, 0], [1, 0.5]], np.float32)
    u = env.physical_action(a)
    np.testing.assert_array_equal(u, [[-PHI_O_MAX, 0.0], [0.0, LAMBDA_DOT_MAX / 2],
                                      [PHI_O_MAX, 0.75 * LAMBDA_DOT_MAX]])
    np.testing.assert_array_equal(env.normalized_action(u), a)
    joints = SnakeGymEnv("formation", action="joints")
    alpha = joints.dm_env.physics.scenario.gait.amplitude
    np.testing.assert_allclose(joints.physical_action(np.ones(joints.action_space.shape)),
                               alpha + PHI_REF_MARGIN, rtol=1e-15)
    physical = SnakeGymEnv("formation", time_limit=0.1, normalize_actions=False)
    rs = np.random.default_rng(0)
    for e in (env, physical):
        e.reset(seed=5)
    for _ in range(5):
        a = rs.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32)  # beyond: clipped
        got, want = env.step(a), physical.step(env.physical_action(a))
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]
    np.testing.assert_array_equal(env.dm_env.physics.lam_dot,
                                  np.clip(env.physical_action(a)[:, 1], 0, LAMBDA_DOT_MAX))


def test_rgb_array_render_and_the_checker_with_rendering():
    with pytest.raises(cfg.ConfigError, match=r"render_mode = 'human': allowed values are None, "
                                              r"'rgb_array'"):
        SnakeGymEnv("track", render_mode="human")
    with pytest.raises(cfg.ConfigError, match=r"render: width = 8: must be an integer in \[16"):
        SnakeGymEnv("track", render_mode="rgb_array", render_kwargs={"width": 8})
    with pytest.raises(cfg.ConfigError, match=r"unknown keys \['size'\]"):
        SnakeGymEnv("track", render_mode="rgb_array", render_kwargs={"size": 8})
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert SnakeGymEnv("track").render() is None                 # no render mode
    env = SnakeGymEnv("track", render_mode="rgb_array", time_limit=0.1,
                      render_kwargs={"height": 32, "width": 48, "camera_id": "top"})
    assert "rgb_array" in env.metadata["render_modes"] and env.metadata["render_fps"] == 100.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*observation space (min|max)imum value is")
        warnings.filterwarnings("ignore", message=".*environment not having a spec")
        check_env(env)                                   # the render check included
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 48, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    assert env.dm_env.physics._views == {}              # the OpenGL contexts are freed


def test_record_video_writes_a_playable_file_of_the_episode(tmp_path):
    """Gymnasium's RecordVideo (it needs moviepy) over the rgb_array rendering: the file decodes
    to frames of the rendered size, one at the reset and one per step, in order: each decoded
    frame is nearest to the frame the env rendered at that step."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = SnakeGymEnv("formation", time_limit=0.3, render_mode="rgb_array",
                      render_kwargs={"height": 96, "width": 128})
    rendered, render = [], env.render
    env.render = lambda: rendered.append(render()) or rendered[-1]   # what RecordVideo got
    rec = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True,
                      gc_trigger=None)
    rec.reset(seed=0)
    n, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = rec.step(np.zeros(env.action_space.shape, np.float32))
        n, done = n + 1, terminated or truncated
    rec.close()
    files = sorted((tmp_path / "videos").glob("*.mp4"))
    assert n == 30 and len(rendered) == n + 1 and len(files) == 1
    _, frames = decode_video(files[0])
    assert frames.shape[1:] == (96, 128, 3)
    assert n + 1 <= len(frames) <= n + 2                 # moviepy 1.x repeats the last frame
    ref = np.array(rendered, int)
    dist = np.abs(frames[:n + 1, None].astype(int) - ref[None]).mean((2, 3, 4))  # (decoded, rendered)
    assert np.mean(dist.argmin(1) == np.arange(n + 1)) >= 0.9
    assert dist.diagonal().max() < 8                     # H.264 at this size: about 5
