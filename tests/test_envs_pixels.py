"""Pixels of the environments: ``SnakePhysics.render`` (dm_control's ``Physics.render``
convention) on both plants and cameras, dm_control's pixels wrapper over ``load``, the
captions, the argument checks and the freeing of the OpenGL contexts."""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.core import palette
from snake_mj.envs import load

H, W = 60, 80
GAIT = np.array([[0.0, 20.0]])      # per robot (φ_o [m], λ̇ [rad/s])


@pytest.fixture(scope="module")
def track_envs(gl_ready):
    """The track task on both plants, seeded alike: the same start state."""
    envs = {plant: load("track", plant=plant, random=4, time_limit=5.0)
            for plant in ("simplified", "mujoco")}
    yield envs
    for env in envs.values():
        env.close()


def _hue(frame: np.ndarray, rgb01) -> np.ndarray:
    """Pixels of the colour ``rgb01``'s hue (lit or shaded), saturated (not the grey floor)."""
    f = frame.astype(float)
    c = np.asarray(rgb01) / np.linalg.norm(rgb01)
    cos = (f @ c) / np.maximum(np.linalg.norm(f, axis=-1), 1e-9)
    return (cos > 0.97) & (np.ptp(f, axis=-1) > 40)


def test_both_plants_draw_the_same_start_and_the_robot_where_it_is(track_envs):
    frames = {}
    for plant, env in track_envs.items():
        env.reset()
        frames[plant] = [env.physics.render(H, W, camera_id=c) for c in (0, 1, "top")]
        for f in frames[plant]:
            assert f.shape == (H, W, 3) and f.dtype == np.uint8
    # one start state, one drawing: the simplified chain rebuilt from the reduced state is
    # MuJoCo's links as its estimator reads them (what the videos draw of each plant)
    for a, b in zip(frames["simplified"], frames["mujoco"]):
        np.testing.assert_array_equal(a, b)
    track, top, top_by_name = frames["mujoco"]
    np.testing.assert_array_equal(top, top_by_name)
    assert np.abs(track.astype(int) - top).mean() > 5         # two cameras, two views
    for f in (track, top):                                    # the snake, centred: it is followed
        ys, xs = np.nonzero(_hue(f, palette.robot_rgb01(0)))
        assert len(ys) > 20
        assert abs(ys.mean() - H / 2) < H / 5 and abs(xs.mean() - W / 2) < W / 5


def test_frames_follow_the_episode_and_a_new_array_each_time(gl_ready):
    env = load("track", random=0, heading_range=0.0, lateral_range=0.0)  # one start each time
    env.reset()
    first = env.physics.render(H, W)
    again = env.physics.render(H, W)
    assert again is not first and np.array_equal(again, first)
    for _ in range(30):
        env.step(GAIT)
    later = env.physics.render(H, W)
    assert not np.array_equal(later, first)
    env.reset()                                               # the camera starts afresh
    np.testing.assert_array_equal(env.physics.render(H, W), first)
    env.close()


def test_captions_are_drawn_in_the_bands_and_a_diverged_plant_gets_the_banner(gl_ready):
    env = load("formation", random=0)
    env.reset()
    plain, captioned = env.physics.render(240, 320), env.physics.render(240, 320, caption=True)
    differs = np.any(plain != captioned, axis=-1).any(axis=1)   # rows
    assert differs[:10].all() and differs[-10:].all()          # the top band and the panel
    assert not differs[40:180].any()                            # the scene between them
    sc = cfg.load("experiments/paper_single.toml").replace(
        **{"mujoco.max_torque": 1e-3, "mujoco.torque_limit": 1e-3})
    bad = load("track", plant="mujoco", scenario=sc, random=0)
    bad.reset()
    healthy = bad.physics.render(240, 320, caption=True)
    assert bad.step(np.array([[0.0, 40.0]])).discount == 0.0      # diverged
    red = bad.physics.render(240, 320, caption=True).astype(int)
    banner = (red[..., 0] > 120) & (red[..., 1] < 90) & (red[..., 2] < 90)
    was = (healthy[..., 0] > 120) & (healthy[..., 1] < 90) & (healthy[..., 2] < 90)
    assert banner.sum() > 15 * 320 and was.sum() < 320    # a red band 2 lines high
    env.close()
    bad.close()


def test_dm_control_pixels_wrapper_adds_frames_of_the_stated_shape(gl_ready):
    from dm_control.suite.wrappers import pixels

    env = pixels.Wrapper(load("formation", plant="mujoco", random=0, time_limit=0.05))
    spec = env.observation_spec()["pixels"]
    assert (spec.shape, spec.dtype) == ((240, 320, 3), np.uint8)   # Physics.render's default
    ts = env.reset()
    spec.validate(ts.observation["pixels"])
    shown = [ts.observation["pixels"]]
    while not ts.last():
        ts = env.step(np.tile(GAIT, (3, 1)))
        spec.validate(ts.observation["pixels"])
        shown.append(ts.observation["pixels"])
    assert len(shown) == 6 and not np.array_equal(shown[0], shown[-1])
    both = pixels.Wrapper(load("track", random=0), pixels_only=False,
                          render_kwargs={"height": H, "width": W, "camera_id": "top"})
    ts = both.reset()
    assert ts.observation["pixels"].shape == (H, W, 3) and "cross_track" in ts.observation
    env.close()
    both.close()


def test_bad_render_arguments_name_the_argument_and_its_range(track_envs):
    physics = track_envs["simplified"].physics
    for kwargs, message in (
            ({"height": 8}, r"render: height = 8: must be an integer in \[16, 8192\]"),
            ({"width": 320.0}, r"render: width = 320.0: must be an integer"),
            ({"camera_id": 2}, r"render: camera_id = 2: allowed values are 0 or 'track', 1 or "
                               r"'top'"),
            ({"camera_id": "side"}, r"camera_id = 'side': allowed values")):
        with pytest.raises(cfg.ConfigError, match=message):
            physics.render(**kwargs)


def test_close_frees_the_contexts_and_a_later_render_makes_them_again(gl_ready):
    env = load("track", random=0)
    env.reset()
    frame = env.physics.render(H, W)
    views = list(env.physics._views.values())
    assert len(views) == 1
    env.close()
    assert env.physics._views == {} and views[0].renderer._renderer._gl_context is None
    env.close()                                               # twice: harmless
    np.testing.assert_array_equal(env.physics.render(H, W), frame)
    env.close()
