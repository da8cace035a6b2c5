"""The MP4 sink (snake_mj.presentation.video): frames rendered from the record, both cameras, safe
output, streaming, headless backend choice (the cameras alone: test_video_cameras.py).

Short runs of the paper's triangle on the simplified plant, rendered small (160x120) and
decoded back with mediapy.read_video.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time

from snake_mj.presentation import video

video.select_gl_backend()  # before mujoco is first imported (when this module is the first)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from helpers import decode_video  # noqa: E402

from snake_mj.core import palette  # noqa: E402
from snake_mj.presentation.video import cameras, gl  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

W, H, FPS = 160, 120, 10


def _frames(record, **kw):
    kw = {"fps": FPS, "width": W, "height": H, **kw}
    return np.stack([f.copy() for f in video.render_frames(record, **kw)])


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


def test_write_video_frames_size_and_motion(short_run, tmp_path):
    out = tmp_path / "video.mp4"
    got = video.write_video(short_run, out, fps=FPS, width=W, height=H)
    assert got == out and out.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["video.mp4"]  # no .part left
    meta, frames = decode_video(out)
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
            n = _robot_pixels(last, empty, palette.robot_rgb01(j)).sum()
            assert n >= 8, f"{camera}: robot {j + 1} shows {n} pixels"


def test_image_orientation_top_camera(spread_run):
    """+y is up, +x right: robot 1 (path y = 1) above robot 3 (y = -1), robot 2 ahead."""
    last = _frames(spread_run, camera="top", trail=False, fps=1)[-1]
    empty = _frames(spread_run, camera="top", trail=False, fps=1, show_robots=False)[-1]
    rows, cols = {}, {}
    for j in range(3):
        r, c = np.nonzero(_robot_pixels(last, empty, palette.robot_rgb01(j)))
        rows[j], cols[j] = r.mean(), c.max()
    assert rows[0] < rows[1] < rows[2]
    assert cols[1] > cols[0] and cols[1] > cols[2]


def test_video_scene_frames_and_cameras(spread_run):
    """The scene's frames show the samples nearest their times, with the cameras'
    camera_path of those (test_video_cameras.py checks the cameras themselves)."""
    from snake_mj.simulation.derived import link_poses

    for camera in video.CAMERAS:
        scene = video.VideoScene(spread_run, fps=FPS, width=W, height=H, camera=camera)
        assert scene.n_frames == len(video.frame_times(12.0, FPS)) == 121
        idx = cameras.nearest(spread_run.t, scene.times)
        assert np.array_equal(scene.poses, link_poses(spread_run)[idx])
        cm = np.stack([spread_run["px"], spread_run["py"]], -1)[idx]
        centres = [cameras.frame_centre(c, p) for c, p in zip(cm, scene.poses)]
        path = cameras.camera_path(camera, scene.poses, centres, FPS, aspect=W / H)
        assert np.array_equal(scene.camera.lookat, path.lookat)
        assert np.array_equal(scene.camera.distance, path.distance)
        assert scene.camera.elevation == (-70.0 if camera == "track" else -90.0)


def test_scene_colours_are_the_palette(paper_formation):
    """Robot j's links in robot_rgb01(j), its head (link N) in head_rgb01(j), the shade
    the models use."""
    import mujoco

    scene = video.SceneModel(paper_formation, width=W, height=H, camera="track", t_end=3.0)
    m, n = scene.model, scene.n_links
    assert palette.HEAD_SHADE == 0.55
    for j in range(paper_formation.n_robots):
        for i in range(n):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"r{j + 1}_link{i + 1}")
            want = palette.head_rgb01(j) if i == n - 1 else palette.robot_rgb01(j)
            assert np.allclose(m.geom_rgba[g], [*want, 1.0])
        head = np.array(palette.head_rgb01(j))
        assert np.allclose(head, palette.HEAD_SHADE * np.array(palette.robot_rgb01(j)))


def test_top_camera_video(short_run, tmp_path):
    out = tmp_path / "top.mp4"
    video.write_video(short_run, out, fps=FPS, width=W, height=H, camera="top")
    _, frames = decode_video(out)
    assert frames.shape == (31, H, W, 3)
    _, track = decode_video(video.write_video(short_run, tmp_path / "track.mp4", fps=FPS,
                                         width=W, height=H))
    assert np.abs(frames.astype(int) - track.astype(int)).mean() > 1.0


def test_recorded_link_poses_are_used(short_run):
    """A MuJoCo run records ``link_pose``; the sink draws those, not a reconstruction."""
    from snake_mj.simulation.derived import link_poses
    from snake_mj.simulation.record import RunRecord

    poses = link_poses(short_run).copy()
    same = RunRecord(short_run.scenario, "mujoco", short_run.t,
                     {**short_run.signals, "link_pose": poses}, {})
    # the captions name the plant: compared without them
    assert np.array_equal(_frames(same, fps=2, caption=False),
                          _frames(short_run, fps=2, caption=False))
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


def test_gl_backend_choice(monkeypatch, caplog):
    """select_gl_backend sets MUJOCO_GL only when unset (EGL, else OSMesa, else EGL) and
    never changes it; after mujoco was imported it says that this process keeps GLFW."""
    gl._probe.cache_clear()
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert video.select_gl_backend() == "osmesa" == os.environ["MUJOCO_GL"]
    assert "set by the environment" in gl.gl_note()
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    for egl, osmesa, want in ((True, False, "egl"), (False, True, "osmesa"),
                              (False, False, "egl")):
        gl._probe.cache_clear()
        monkeypatch.delenv("MUJOCO_GL")
        monkeypatch.setattr(gl, "egl_device_display_works", lambda: egl)
        monkeypatch.setattr(gl, "osmesa_present", lambda: osmesa)
        assert video.choose_gl_backend() == want and "MUJOCO_GL" not in os.environ
        assert video.select_gl_backend() == want == os.environ["MUJOCO_GL"]
        assert "chosen by select_gl_backend" in gl.gl_note()
        monkeypatch.setattr(gl, "egl_device_display_works", lambda: not egl)  # idempotent
        gl._probe.cache_clear()
        assert video.select_gl_backend() == want == os.environ["MUJOCO_GL"]
    monkeypatch.delenv("MUJOCO_GL")
    assert "unset" in gl.gl_note()
    monkeypatch.setitem(sys.modules, "mujoco", object())
    with caplog.at_level(logging.WARNING, logger=gl.__name__):
        video.select_gl_backend()
    assert "after mujoco was imported" in caplog.text
    gl._probe.cache_clear()


def test_importing_the_video_modules_changes_no_environment():
    """No side effect at import: MUJOCO_GL stays unset, and the package, gl and cameras
    import no mujoco (so the CLI can select the backend before it is imported)."""
    code = """if True:
        import importlib, json, os, sys
        before = dict(os.environ)
        from snake_mj.presentation.video import select_gl_backend, gl, cameras
        light = "mujoco" in sys.modules
        for name in ("scene", "render", "encode", "write", "protocol", "stream", "worker"):
            importlib.import_module("snake_mj.presentation.video." + name)
        print(json.dumps([light, dict(os.environ) == before, "MUJOCO_GL" in os.environ]))
    """
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout
    assert json.loads(out) == [False, True, False]


def test_public_names_load_from_their_modules():
    import importlib

    assert sorted(video.__all__) == sorted(video._EXPORTS)
    for name in video.__all__:
        module = importlib.import_module(f"snake_mj.presentation.video.{video._EXPORTS[name]}")
        assert getattr(video, name) is getattr(module, name)
    with pytest.raises(AttributeError, match="no attribute 'Offscreen'"):
        video.Offscreen  # noqa: B018 - the home-made GL context is gone


def test_no_gl_backend_is_a_clear_error(short_run, monkeypatch, tmp_path):
    import mujoco

    def broken(*args, **kwargs):
        raise ImportError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(RuntimeError, match=r"(?s)libEGL.*EGL.*OSMesa.*select_gl_backend"):
        video.write_video(short_run, tmp_path / "v.mp4", fps=FPS, width=W, height=H)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_full_triangle_video(formation_run, tmp_path, gl_ready):
    """The 60 s triangle at the defaults (640x480, 30 fps): 1801 frames that show it."""
    out = video.write_video(formation_run, tmp_path / "triangle.mp4")
    meta, frames = decode_video(out)
    assert frames.shape == (1801, 480, 640, 3)
    assert meta["fps"] == pytest.approx(30.0)
    # the last frame shows every robot (against the same scene without robots), robot 2
    # ahead (+x to the right) and robot 1 (path y = 1) above robot 3 (y = -1)
    empty = _frames(formation_run, fps=1, width=640, height=480, show_robots=False)[-1]
    rows, cols = {}, {}
    for j in range(3):
        r, c = np.nonzero(_robot_pixels(frames[-1], empty, palette.robot_rgb01(j)))
        assert len(r) >= 30, f"robot {j + 1} shows {len(r)} pixels in the last frame"
        rows[j], cols[j] = r.mean(), c.max()
    assert cols[1] > cols[0] and cols[1] > cols[2]
    assert rows[0] < rows[2]
    # the video moves throughout: every second of it differs from the one before
    seconds = frames[::30].astype(int)
    assert np.all(np.abs(np.diff(seconds, axis=0)).mean(axis=(1, 2, 3)) > 0.05)


# --------------------------------------------------------------------------------------------
# Streaming: the video drawn while the run goes (VideoStream), the runner's observers
# --------------------------------------------------------------------------------------------


def _group_alive(pgid):
    """Processes (not zombies) of process group ``pgid``."""
    out = []
    for stat in os.listdir("/proc"):
        if not stat.isdigit():
            continue
        try:
            with open(f"/proc/{stat}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat))
    return out


def _streamed(scenario, path, duration, plant="simplified", **kw):
    kw = {"fps": FPS, "width": W, "height": H, **kw}
    with video.VideoStream(scenario, path, duration=duration, plant=plant, **kw) as stream:
        record = simulate(scenario, plant=plant, duration=duration, observers=[stream])
        assert stream.close() == path
    return record, stream


def test_observers_see_every_sample(paper_formation):
    seen = []
    record = simulate(paper_formation, plant="simplified", duration=0.5,
                      observers=[seen.append, lambda s: None])
    assert [s.k for s in seen] == list(range(len(record.t)))
    assert np.array_equal([s.t for s in seen], record.t)
    assert np.array_equal(np.stack([s.state.px for s in seen]), record["px"])
    assert np.array_equal(np.stack([s.u_bar for s in seen]), record["u_bar"])
    assert all(s.extra == {} for s in seen)  # the simplified plant has no link poses


@pytest.mark.parametrize("camera", video.CAMERAS)
def test_streamed_video_equals_post_rendered(paper_formation, gl_ready, tmp_path, camera):
    out = tmp_path / "streamed.mp4"
    record, stream = _streamed(paper_formation, out, 3.0, camera=camera)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["streamed.mp4"]  # no .part left
    assert stream.stats["done_s"] > 0 and _group_alive(stream.pid) == []
    meta, frames = decode_video(out)
    assert meta["fps"] == pytest.approx(FPS) and tuple(meta["size"]) == (W, H)
    assert frames.shape == (len(video.frame_times(3.0, FPS)), H, W, 3) == (31, H, W, 3)
    assert stream.frames_sent == 31
    _, post = decode_video(video.write_video(record, tmp_path / "post.mp4", fps=FPS, width=W,
                                        height=H, camera=camera))
    # the same frames (bit for bit where the link poses are: a simplified run's links are
    # placed per sample while streaming, from the whole record afterwards)
    assert np.abs(frames.astype(int) - post.astype(int)).mean() < 0.5
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0  # it moves


def test_streamed_mujoco_video(paper_formation, gl_ready, tmp_path):
    """A MuJoCo run streams its recorded link poses: the same file as afterwards."""
    out = tmp_path / "mj.mp4"
    record, stream = _streamed(paper_formation, out, 1.0, plant="mujoco", fps=5)
    post = video.write_video(record, tmp_path / "post.mp4", fps=5, width=W, height=H)
    assert out.read_bytes() == post.read_bytes()


def test_stream_paces_the_run(paper_formation, gl_ready, tmp_path):
    """The run waits for a worker more than ``max_lag`` behind the look-ahead it needs (here
    one still starting: the simplified run is much faster), never with ``max_lag=None``."""
    for lag, waits in ((0.0, True), (None, False)):
        out = tmp_path / f"v{lag}.mp4"
        _, stream = _streamed(paper_formation, out, 8.0, max_lag=lag)
        assert (stream.waited_s > 0) == waits
        assert stream.stats["drawn_at_end"] >= (81 - 3 * FPS - 3 if waits else 0)
        assert decode_video(out)[1].shape == (81, H, W, 3)


@pytest.mark.parametrize("kind", ["diverge", "interrupt"])
def test_failed_run_stream_leaves_nothing(paper_formation, gl_ready, tmp_path, monkeypatch,
                                          kind):
    """A run that fails while the worker is encoding: no file, no process left."""
    from snake_mj.plants.base import PlantDiverged
    from snake_mj.plants.simplified import SimplifiedPlant
    from snake_mj.simulation.runner import RunFailed

    out = tmp_path / "video.mp4"
    part = video.part_path(out)
    original = SimplifiedPlant.step

    def step(self, command, dt):
        if self.time >= 5.0:
            for _ in range(300):  # until the worker has started encoding
                if part.exists():
                    break
                time.sleep(0.05)
            assert part.exists()
            if kind == "diverge":
                raise PlantDiverged(self.time, "test signal", "forced")
            raise KeyboardInterrupt
        return original(self, command, dt)

    monkeypatch.setattr(SimplifiedPlant, "step", step)
    stream = video.VideoStream(paper_formation, out, fps=FPS, width=W, height=H, duration=8.0)
    with pytest.raises(RunFailed, match="test signal" if kind == "diverge" else "interrupted"):
        with stream:
            simulate(paper_formation, plant="simplified", duration=8.0, observers=[stream])
    assert stream.frames_sent > 0
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ProcessLookupError):
        os.kill(stream.pid, 0)
    assert _group_alive(stream.pid) == []  # the worker's ffmpeg is gone too
    stream.abort()  # again: nothing happens


def test_stream_encoder_failure(paper_formation, gl_ready, tmp_path, monkeypatch):
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\necho 'no encoder here' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setenv("SNAKE_MJ_FFMPEG", str(fake))
    out = tmp_path / "v.mp4"
    with pytest.raises(RuntimeError, match="no encoder here"):
        _streamed(paper_formation, out, 4.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ffmpeg"]


def test_unaligned_rows_encode_as_rendered(short_run, tmp_path):
    """Rows of 3 (W + 2) bytes, not a multiple of 4: drawn and encoded as they are (channel
    order, stride), and each frame the renderer returns is its own array."""
    w = W + 2
    raw = _frames(short_run, width=w)
    _, frames = decode_video(video.write_video(short_run, tmp_path / "v.mp4", fps=FPS, width=w,
                                          height=H))
    assert frames.shape == raw.shape == (31, H, w, 3)
    mse = ((frames.astype(float) - raw.astype(float)) ** 2).mean()
    assert 10 * np.log10(255**2 / mse) > 28  # PSNR [dB]
    swapped = ((frames.astype(float) - raw[..., ::-1].astype(float)) ** 2).mean()
    assert swapped > 4 * mse  # not BGR
    scene = video.VideoScene(short_run, fps=1, width=w, height=H)
    with video.FrameRenderer(scene.model, w, H) as renderer:
        first = renderer.draw(scene.scene, scene.pose(0))
        again = first.copy()
        last = renderer.draw(scene.scene, scene.pose(2))
    assert np.array_equal(first, again) and not np.array_equal(first, last)


def test_cli_streams_the_video(tmp_path, gl_ready, monkeypatch):
    """``snake-mj run --video`` draws the video during the run, not from the record after."""
    from snake_mj import cli

    def no_post_render(*a, **k):
        raise AssertionError("write_video called")

    monkeypatch.setattr(video, "write_video", no_post_render)
    out = tmp_path / "run"
    config = os.path.join(os.path.dirname(__file__), "..", "experiments", "paper_formation.toml")
    assert cli.main(["run", config, "--duration", "2", "--out", str(out), "--quiet",
                     "--no-rrd", "--no-figures", "--size", f"{W}x{H}", "--fps", "10"]) == 0
    meta, frames = decode_video(out / "video.mp4")
    assert frames.shape == (21, H, W, 3)
    assert not list(out.glob("*.part*"))
    assert cli.main(["run", config, "--duration", "1", "--out", str(out), "--quiet",
                     "--size", "161x120"]) == 2  # odd width: bad input, before the run
