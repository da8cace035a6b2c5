"""The video of a finished run, rendered from its record: :class:`VideoScene` (the frames'
link poses, camera path and posed scene), :func:`render_frames` and :func:`write_video`."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import mujoco
import numpy as np

from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.caption import Captioner, caption_spec, record_values
from snake_mj.presentation.video.fault_overlay import fault_marks
from snake_mj.presentation.video.encode import (Encoder, check_size, check_target, discard,
                                                ffmpeg_exe, part_path)
from snake_mj.presentation.video.render import FrameRenderer
from snake_mj.presentation.video.scene import SceneModel, TrailPoints, floor_levels
from snake_mj.simulation.derived import link_poses
from snake_mj.simulation.record import RunRecord

__all__ = ["VideoScene", "render_frames", "write_video"]


class VideoScene:
    """The frames of a recorded run: their times (K,) [s], link poses (K, R, N, 3), the
    camera path and the scene model posed frame by frame (:meth:`pose`).

    Each frame shows the record's sample nearest to its time (:func:`cameras.nearest`).

    Args:
      record: the run.
      fps, width, height, camera, trail, reflections: as in :func:`write_video`.
      show_robots: draw the snakes (False gives the empty scene, for comparisons).
      faults: draw the record's faults (:mod:`~snake_mj.presentation.video.fault_overlay`; False:
        the fault-free drawing, for comparisons).

    ``values`` (K, R, 4): the caption panel's values per frame (:func:`record_values`);
    ``faults``: the frames' :class:`~snake_mj.presentation.video.fault_overlay.FaultMarks`, None
    when the record has no faults (or they are not drawn).
    """

    def __init__(self, record: RunRecord, *, fps: float = 30, width: int = 640,
                 height: int = 480, camera: str = "track", trail: bool = True,
                 reflections: bool = False, show_robots: bool = True, faults: bool = True):
        cameras.check_camera(camera)
        if len(record.t) == 0:
            raise ValueError("the record has no samples")
        t = np.asarray(record.t, float)
        t_end = float(t[-1])
        aspect = int(width) / int(height)
        self.times = cameras.frame_times(t_end, fps)
        idx = cameras.nearest(t, self.times)
        self.poses = np.asarray(link_poses(record), float)[idx]  # (K, R, N, 3)
        self.values = record_values(record, idx)  # (K, R, 4)
        self.faults = fault_marks(record, idx, self.times) if faults else None
        cm = np.stack([np.asarray(record["px"], float), np.asarray(record["py"], float)], -1)
        centres = [cameras.frame_centre(cm[i], p) for i, p in zip(idx, self.poses)]
        self.camera = cameras.camera_path(camera, self.poses, centres, fps, aspect=aspect)
        self.trail = TrailPoints()
        if trail:
            ts = cameras.trail_times(t_end)
            for tp, p in zip(ts, cm[cameras.nearest(t, ts)]):
                self.trail.add(tp, p)
        fixed = {"view": (self.camera.lookat[0], float(self.camera.distance[0]))} \
            if camera == "top" else {"levels": floor_levels(self.camera, aspect)}
        self.scene = SceneModel(record.scenario, width=width, height=height, camera=camera,
                                t_end=t_end, trail=trail, reflections=reflections,
                                show_robots=show_robots, faults=self.faults, **fixed)
        self.model, self.data = self.scene.model, self.scene.data

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def pose(self, k: int) -> mujoco.MjvCamera:
        """Pose the model at frame ``k``; return the camera for it."""
        on = self.faults.frame(k) if self.faults is not None else None
        return self.scene.apply(float(self.times[k]), self.poses[k], self.camera.lookat[k],
                                float(self.camera.distance[k]), self.trail, faults_on=on)

    def fault_line(self, k: int) -> str | None:
        """The caption's fault line at frame ``k`` (None: no faults drawn)."""
        return self.faults.lines[k] if self.faults is not None else None


def render_frames(record: RunRecord, *, fps: float = 30, width: int = 640, height: int = 480,
                  camera: str = "track", shadows: bool = False, reflections: bool = False,
                  trail: bool = True, show_robots: bool = True,
                  caption: bool = True, faults: bool = True) -> Iterator[np.ndarray]:
    """Yield the video's frames, (height, width, 3) uint8 RGB, top row first, one per
    :func:`cameras.frame_times` (each a new array). The scene and the OpenGL context are
    made on the first ``next()``; arguments as in :func:`write_video`."""
    check_size(fps, width, height)
    return _frames(record, fps=fps, width=width, height=height, camera=camera,
                   shadows=shadows, reflections=reflections, trail=trail,
                   show_robots=show_robots, caption=caption, faults=faults)


def record_captioner(record: RunRecord, width: int, height: int, t_end: float,
                     faults: bool = False) -> Captioner:
    """The :class:`Captioner` of a record's video (a stopped run's banner from its meta;
    ``faults``: a fault line)."""
    spec = caption_spec(record.scenario, record.plant, meta=record.meta,
                        t_last=float(record.t[-1]), faults=faults)
    return Captioner(spec, width, height, t_end=t_end)


def _frames(record: RunRecord, *, fps, width, height, camera, shadows, reflections, trail,
            show_robots=True, caption=True, faults=True) -> Iterator[np.ndarray]:
    scene = VideoScene(record, fps=fps, width=width, height=height, camera=camera, trail=trail,
                       reflections=reflections, show_robots=show_robots, faults=faults)
    cap = record_captioner(record, width, height, float(scene.times[-1]),
                           faults=scene.faults is not None) if caption else None
    with FrameRenderer(scene.model, width, height, shadows=shadows,
                       reflections=reflections) as renderer:
        for k in range(scene.n_frames):
            cam = scene.pose(k)
            frame = renderer.draw(scene.scene, cam)
            if cap is not None:
                cap.draw(frame, float(scene.times[k]), scene.values[k], scene.fault_line(k))
            yield frame


def write_video(record: RunRecord, path: str | Path, *, fps: float = 30, width: int = 640,
                height: int = 480, camera: str = "track", shadows: bool = False,
                reflections: bool = False, trail: bool = True, crf: int = 23,
                preset: str = "ultrafast", caption: bool = True,
                progress: Callable[[int, int], None] | None = None) -> Path:
    """Render ``record`` to an H.264 MP4 at ``path``; return the path.

    Args:
      record: the run, either plant (a loaded ``timeseries.npz`` works).
      path: the output file; its directory must exist. Written as ``<stem>.part<suffix>``
        beside it and renamed when complete (:func:`part_path`); on any error or
        KeyboardInterrupt the partial file is removed and a file already at ``path`` is left
        as it was.
      fps: frame rate [1/s]; one frame per 1/fps of simulated time, ``floor(t_end*fps) + 1``
        frames (:func:`cameras.frame_times`).
      width, height: frame size [px], even integers >= 16.
      camera: one of :data:`cameras.CAMERAS`: ``"track"`` follows the formation, ``"top"``
        is fixed over the whole run.
      shadows, reflections: MuJoCo's shadow and floor-reflection passes (slower).
      trail: draw the centre-of-mass trails.
      caption: draw the captions (:mod:`~snake_mj.presentation.video.caption`: scenario,
        plant, time, each robot's errors, the active faults; where and why a stopped run
        stopped). A record with faults also gets them drawn in the scene
        (:mod:`~snake_mj.presentation.video.fault_overlay`).
      crf, preset: x264 constant rate factor (lower: better and larger) and speed preset
        (``"ultrafast"`` keeps the encoder from being the bottleneck; docs/video.md,
        *Encoding*, measures ``"veryfast"``).
      progress: called as ``progress(frames_done, n_frames)`` after every rendered frame.

    Raises:
      ValueError: unknown camera, bad size or frame rate, empty record.
      FileNotFoundError: the directory of ``path`` does not exist.
      RuntimeError: no offscreen OpenGL context (EGL/OSMesa missing), no ffmpeg, or ffmpeg
        failed.
    """
    cameras.check_camera(camera)
    check_size(fps, width, height)
    path = check_target(path)
    part = part_path(path)
    enc = Encoder(part, fps=fps, width=width, height=height, crf=crf, preset=preset,
                  ffmpeg=ffmpeg_exe(), container=None if path.suffix else "mp4")
    frames = _frames(record, fps=fps, width=width, height=height, camera=camera,
                     shadows=shadows, reflections=reflections, trail=trail, caption=caption)
    n = len(cameras.frame_times(float(record.t[-1]), fps)) if len(record.t) else 0
    try:
        # the scene and the GL context are made before ffmpeg starts: their errors leave no file
        first = next(frames)
        enc.start()
        enc.put(first)
        done = 1
        if progress is not None:
            progress(done, n)
        for frame in frames:
            enc.put(frame)  # a new array per frame: the encoder thread may hold it
            done += 1
            if progress is not None:
                progress(done, n)
        enc.finish()
        os.replace(part, path)
    except BaseException as exc:
        discard(enc, part, exc)  # abort() of an encoder not started does nothing
        raise
    finally:
        frames.close()
    return path
