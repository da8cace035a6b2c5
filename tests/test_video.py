"""The MP4 sink (snake_mj.sinks.video): frames rendered from the record, both cameras, safe
output, headless backend choice.

Short runs of the paper's triangle on the simplified plant, rendered small (160x120) and
decoded back with imageio-ffmpeg.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from snake_mj.sinks import video  # before anything else renders: picks the GL backend

import imageio_ffmpeg  # noqa: E402

from snake_mj.runner import simulate  # noqa: E402

W, H, FPS = 160, 120, 10


def _decode(path):
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = np.stack([np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen])
    return meta, frames


def _frames(record, **kw):
    kw = {"fps": FPS, "width": W, "height": H, **kw}
    return np.stack([f.copy() for f in video.render_frames(record, **kw)])


@pytest.fixture(scope="module")
def gl_ready():
    """An offscreen context can be made; skip (no EGL/OSMesa) with the sink's message."""
    import mujoco

    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    try:
        video.Offscreen(model, 32, 32).close()
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")


@pytest.fixture(scope="module")
def short_run(paper_formation, gl_ready):
    """3 s of the triangle: the robots still start together at the origin."""
    return simulate(paper_formation, plant="simplified", duration=3.0)


@pytest.fixture(scope="module")
def spread_run(paper_formation, gl_ready):
    """12 s of the triangle: the three robots are apart."""
    return simulate(paper_formation, plant="simplified", duration=12.0)


def _robot_pixels(frame, empty, color):
    """Pixels that differ from the empty scene and have the robot's hue (lit or shaded)."""
    changed = np.abs(frame.astype(int) - empty.astype(int)).sum(-1) > 40
    c = np.asarray(color) / np.linalg.norm(color)
    f = frame.astype(float)
    cos = (f @ c) / np.maximum(np.linalg.norm(f, axis=-1), 1e-9)
    return changed & (cos > 0.97)


# --------------------------------------------------------------------------------------------


def test_frame_times_rule():
    assert len(video.frame_times(3.0, 10)) == 31
    assert len(video.frame_times(60.0, 30)) == 1801
    assert len(video.frame_times(2.95, 10)) == 30  # last frame at or before the end
    assert video.frame_times(1.0, 4)[-1] == pytest.approx(1.0)


def test_write_video_frames_size_and_motion(short_run, tmp_path):
    out = tmp_path / "video.mp4"
    got = video.write_video(short_run, out, fps=FPS, width=W, height=H)
    assert got == out and out.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["video.mp4"]  # no .part left
    meta, frames = _decode(out)
    assert meta["fps"] == pytest.approx(FPS)
    assert frames.shape == (len(video.frame_times(3.0, FPS)), H, W, 3) == (31, H, W, 3)
    # the snakes move: consecutive frames differ, the last differs clearly from the first
    step = np.abs(np.diff(frames.astype(int), axis=0)).mean(axis=(1, 2, 3))
    assert (step > 0).mean() > 0.8
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0
    # what was encoded is what was rendered (orientation, colour order), up to compression
    raw = _frames(short_run)
    mse = ((frames.astype(float) - raw.astype(float)) ** 2).mean()
    assert 10 * np.log10(255**2 / mse) > 28  # PSNR [dB]


def test_snakes_visible_in_both_cameras(spread_run):
    for camera in video.CAMERAS:
        last = _frames(spread_run, camera=camera, trail=False, fps=1)[-1]
        empty = _frames(spread_run, camera=camera, trail=False, fps=1, show_robots=False)[-1]
        for j in range(spread_run.n_robots):
            n = _robot_pixels(last, empty, video.ROBOT_COLORS[j]).sum()
            assert n >= 8, f"{camera}: robot {j + 1} shows {n} pixels"


def test_image_orientation_top_camera(spread_run):
    """+y is up, +x right: robot 1 (path y = 1) above robot 3 (y = -1), robot 2 ahead."""
    last = _frames(spread_run, camera="top", trail=False, fps=1)[-1]
    empty = _frames(spread_run, camera="top", trail=False, fps=1, show_robots=False)[-1]
    rows, cols = {}, {}
    for j in range(3):
        r, c = np.nonzero(_robot_pixels(last, empty, video.ROBOT_COLORS[j]))
        rows[j], cols[j] = r.mean(), c.max()
    assert rows[0] < rows[1] < rows[2]
    assert cols[1] > cols[0] and cols[1] > cols[2]


def test_track_camera_keeps_every_link_in_view(spread_run):
    scene = video.VideoScene(spread_run, fps=FPS, width=W, height=H, camera="track")
    cam = scene.camera
    x = scene.poses[..., 0].reshape(scene.n_frames, -1) - cam.lookat[:, :1]
    y = scene.poses[..., 1].reshape(scene.n_frames, -1) - cam.lookat[:, 1:2]
    need = video._fit_distance(x, y, cam.elevation, video.FOVY_DEG, W / H)
    assert np.all(cam.distance >= need)
    # smooth: no jumps from frame to frame
    assert np.abs(np.diff(cam.distance, 2)).max() < 0.01
    top = video.VideoScene(spread_run, fps=FPS, width=W, height=H, camera="top").camera
    assert np.ptp(top.distance) == 0 and np.ptp(top.lookat, axis=0).max() == 0


def test_top_camera_video(short_run, tmp_path):
    out = tmp_path / "top.mp4"
    video.write_video(short_run, out, fps=FPS, width=W, height=H, camera="top")
    _, frames = _decode(out)
    assert frames.shape == (31, H, W, 3)
    _, track = _decode(video.write_video(short_run, tmp_path / "track.mp4", fps=FPS,
                                         width=W, height=H))
    assert np.abs(frames.astype(int) - track.astype(int)).mean() > 1.0


def test_recorded_link_poses_are_used(short_run):
    """A MuJoCo run records ``link_pose``; the sink draws those, not a reconstruction."""
    from snake_mj.kinematics import link_poses
    from snake_mj.record import RunRecord

    poses = link_poses(short_run).copy()
    same = RunRecord(short_run.scenario, "mujoco", short_run.t,
                     {**short_run.signals, "link_pose": poses}, {})
    assert np.array_equal(_frames(same, fps=2), _frames(short_run, fps=2))
    moved = poses.copy()
    moved[..., 1] += 0.3
    other = RunRecord(short_run.scenario, "mujoco", short_run.t,
                      {**short_run.signals, "link_pose": moved}, {})
    assert not np.array_equal(_frames(other, fps=2), _frames(short_run, fps=2))


def test_bigger_than_default_offscreen_buffer(short_run):
    frame = next(video.render_frames(short_run, fps=1, width=800, height=600))
    assert frame.shape == (600, 800, 3)


def test_shadows_and_reflections(short_run):
    plain = next(video.render_frames(short_run, fps=1, width=W, height=H)).copy()
    fancy = next(video.render_frames(short_run, fps=1, width=W, height=H, shadows=True,
                                     reflections=True)).copy()
    assert fancy.shape == plain.shape
    assert np.abs(fancy.astype(int) - plain.astype(int)).mean() > 0.5


def test_unknown_camera_and_bad_sizes(short_run, tmp_path):
    with pytest.raises(ValueError, match=r"camera = 'side'.*'track', 'top'"):
        video.write_video(short_run, tmp_path / "v.mp4", camera="side")
    with pytest.raises(ValueError, match="width"):
        video.write_video(short_run, tmp_path / "v.mp4", width=161)
    with pytest.raises(ValueError, match="fps"):
        video.write_video(short_run, tmp_path / "v.mp4", fps=0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_interrupted_render_leaves_no_file(short_run, tmp_path, monkeypatch, error):
    out = tmp_path / "video.mp4"
    out.write_bytes(b"previous video")
    pose = video.VideoScene.pose

    def failing_pose(self, k):
        if k == 12:
            assert video.part_path(out).exists()  # encoding had started
            raise error("stop")
        return pose(self, k)

    monkeypatch.setattr(video.VideoScene, "pose", failing_pose)
    with pytest.raises(error):
        video.write_video(short_run, out, fps=FPS, width=W, height=H)
    assert out.read_bytes() == b"previous video"  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["video.mp4"]


def test_encoder_failure_leaves_no_file(short_run, tmp_path, monkeypatch):
    out = tmp_path / "video.mp4"
    monkeypatch.setenv("SNAKE_MJ_FFMPEG", str(tmp_path / "no-ffmpeg"))
    with pytest.raises(RuntimeError, match="SNAKE_MJ_FFMPEG"):
        video.write_video(short_run, out, fps=FPS, width=W, height=H)
    # an ffmpeg that exits at once: the frames cannot be written
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\necho 'no encoder here' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setenv("SNAKE_MJ_FFMPEG", str(fake))
    with pytest.raises(RuntimeError, match="no encoder here"):
        video.write_video(short_run, out, fps=FPS, width=W, height=H)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ffmpeg"]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        video.write_video(short_run, tmp_path / "missing" / "v.mp4", fps=FPS, width=W, height=H)


def test_ffmpeg_choice(monkeypatch, tmp_path):
    monkeypatch.delenv("SNAKE_MJ_FFMPEG", raising=False)
    assert os.access(video.ffmpeg_exe(), os.X_OK)  # imageio-ffmpeg's bundled binary
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv("SNAKE_MJ_FFMPEG", str(fake))
    assert video.ffmpeg_exe() == str(fake)


def test_gl_backend_choice(monkeypatch):
    """MUJOCO_GL is only set when unset and mujoco not yet imported: EGL, else OSMesa."""
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert "set by the environment" in video._choose_gl_backend()
    assert os.environ["MUJOCO_GL"] == "osmesa"
    monkeypatch.delenv("MUJOCO_GL")
    assert "imported before" in video._choose_gl_backend()  # mujoco is imported here
    assert "MUJOCO_GL" not in os.environ
    monkeypatch.delitem(sys.modules, "mujoco")
    monkeypatch.setattr(video, "_egl_device_display_works", lambda: True)
    video._choose_gl_backend()
    assert os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(video, "_egl_device_display_works", lambda: False)
    monkeypatch.setattr(video, "_osmesa_present", lambda: True)
    video._choose_gl_backend()
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_no_gl_backend_is_a_clear_error(short_run, monkeypatch, tmp_path):
    def broken():
        raise ImportError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(video, "_context_candidates", lambda: [("egl", broken)])
    with pytest.raises(RuntimeError, match=r"(?s)libEGL.*EGL.*OSMesa"):
        video.write_video(short_run, tmp_path / "v.mp4", fps=FPS, width=W, height=H)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_full_triangle_video(formation_run, tmp_path, gl_ready):
    """The 60 s triangle at the defaults (640x480, 30 fps): 1801 frames."""
    out = video.write_video(formation_run, tmp_path / "triangle.mp4")
    meta, frames = _decode(out)
    assert frames.shape == (1801, 480, 640, 3)
