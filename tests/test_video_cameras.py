"""The video's time grids and cameras (snake_mj.presentation.video.cameras): numpy only, no
OpenGL. The frames' samples are picked from the record as the video does, streamed or whole.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from snake_mj.presentation.video import cameras
from snake_mj.simulation.derived import link_poses
from snake_mj.simulation.runner import simulate

W, H, FPS = 160, 120, 10


@pytest.fixture(scope="module")
def spread_run(paper_formation):
    """12 s of the triangle: the three robots are apart."""
    return simulate(paper_formation, plant="simplified", duration=12.0)


def _frames(record, fps=FPS):
    """Frame times (K,), link poses (K, R, N, 3) and formation centres (K, 2) of a record."""
    times = cameras.frame_times(float(record.t[-1]), fps)
    idx = cameras.nearest(record.t, times)
    poses = np.asarray(link_poses(record), float)[idx]
    cm = np.stack([record["px"], record["py"]], -1)[idx]
    return times, poses, np.array([cameras.frame_centre(c, p) for c, p in zip(cm, poses)])


def test_cameras_import_no_mujoco():
    code = ("import sys; import snake_mj.presentation.video.cameras; "
            "print('mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def test_frame_times_rule():
    assert len(cameras.frame_times(3.0, 10)) == 31
    assert len(cameras.frame_times(60.0, 30)) == 1801
    assert len(cameras.frame_times(2.95, 10)) == 30  # last frame at or before the end
    assert cameras.frame_times(1.0, 4)[-1] == pytest.approx(1.0)


def test_trail_times_rule():
    assert np.allclose(cameras.trail_times(2.0), [0.0, 0.5, 1.0, 1.5, 2.0])
    assert np.allclose(cameras.trail_times(1.2), [0.0, 0.5, 1.0, 1.2])  # the end appended


def test_unknown_camera():
    with pytest.raises(ValueError, match=r"camera = 'side'.*'track', 'top'"):
        cameras.planner("side", FPS, W / H)


def test_picker_is_nearest():
    """Samples one at a time pick what nearest() picks from the whole record."""
    for dt, fps, n in [(0.01, 30, 301), (0.01, 10, 57), (0.03, 7, 40), (0.002, 24, 1001),
                       (0.1, 30, 5), (0.05, 20, 1)]:
        t = np.arange(n) * dt
        for grid in (lambda i: i / fps, lambda i: i * cameras.TRAIL_DT):
            picker, got, prev_t, prev = cameras.Picker(grid), [], None, None
            for j, tj in enumerate(t):
                picker.pick(tj, prev_t, prev, j, got)
                prev_t, prev = tj, j
            times = np.array([grid(i) for i, _ in got])
            assert np.array_equal([j for _, j in got], cameras.nearest(t, times))
            assert grid(len(got)) > t[-1]  # every grid time up to the end was decided


def test_track_camera_keeps_every_link_in_view(spread_run):
    times, poses, centres = _frames(spread_run)
    cam = cameras.camera_path("track", poses, centres, FPS, aspect=W / H)
    k = len(times)
    x = poses[..., 0].reshape(k, -1) - cam.lookat[:, :1]
    y = poses[..., 1].reshape(k, -1) - cam.lookat[:, 1:2]
    need = cameras.fit_distance(x, y, cam.elevation, cameras.FOVY_DEG, W / H)
    assert np.all(cam.distance >= need)
    # smooth: no jumps from frame to frame
    assert np.abs(np.diff(cam.distance, 2)).max() < 0.01
    top = cameras.camera_path("top", poses, centres, FPS, aspect=W / H)
    assert np.ptp(top.distance) == 0 and np.ptp(top.lookat, axis=0).max() == 0
    # the top camera sees the whole run
    x0, x1, y0, y1 = top.footprint(cameras.FOVY_DEG, W / H)
    assert x0 <= np.nanmin(poses[..., 0]) and x1 >= np.nanmax(poses[..., 0])
    assert y0 <= np.nanmin(poses[..., 1]) and y1 >= np.nanmax(poses[..., 1])


def test_track_camera_streamed_equals_whole(spread_run):
    """The camera of each frame, decided as frames come, is exactly the whole run's."""
    times, poses, centres = _frames(spread_run)
    whole = cameras.camera_path("track", poses, centres, FPS, aspect=W / H)
    planner, plans = cameras.TrackPlanner(FPS, W / H), []
    for k in range(len(times)):
        planner.push(poses[k], centres[k])
        got = planner.ready()
        assert all(j <= k - cameras.lookahead_frames(FPS) for j, _, _ in got)  # 3 s ahead
        plans += got
    assert cameras.lookahead_frames(FPS) == 3 * FPS
    planner.end()
    plans += planner.ready()
    assert [k for k, _, _ in plans] == list(range(len(times)))
    assert np.array_equal(np.array([p[1] for p in plans]), whole.lookat)
    assert np.array_equal(np.array([p[2] for p in plans]), whole.distance)


def test_frame_centre_falls_back_to_the_links():
    poses = np.zeros((2, 3, 3))
    poses[0, :, 0] = [1.0, 2.0, 3.0]
    poses[1] = np.nan
    cm = np.full((2, 2), np.nan)
    assert np.allclose(cameras.frame_centre(cm, poses), [2.0, 0.0])
    with pytest.raises(ValueError, match="no finite robot position"):
        cameras.frame_centre(cm, np.full_like(poses, np.nan))
