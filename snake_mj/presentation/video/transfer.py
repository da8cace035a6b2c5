"""The transfer video: one scenario on both plants in one picture, the MuJoCo run's snakes
solid, the simplified run's as translucent ghosts over them, frames in lock-step on simulated
time (:class:`TransferScene`, :func:`render_transfer_frames`, :func:`write_transfer_video`).

Both are posed from their records (:func:`~snake_mj.simulation.derived.link_poses`: recorded
on MuJoCo, placed from the reduced state with :mod:`snake_mj.core.kinematics` on the
simplified plant). When one run stops early its snakes stay where they stopped and the video
goes on to the other's end; the caption's banner says which run stopped, at what time and why.
The caption's panel gives both plants' numbers per robot; the faults drawn (patches, joint
markers, push arrows, the fault line) are the solid (MuJoCo) run's.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np

from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.caption import (Captioner, caption_spec, plant_label,
                                                 record_values)
from snake_mj.presentation.video.encode import (Encoder, check_size, check_target, discard,
                                                ffmpeg_exe, part_path)
from snake_mj.presentation.video.fault_overlay import fault_marks
from snake_mj.presentation.video.render import FrameRenderer
from snake_mj.presentation.video.scene import SceneModel, TrailPoints, floor_levels
from snake_mj.simulation.derived import link_poses
from snake_mj.simulation.record import RunRecord

__all__ = ["TransferScene", "render_transfer_frames", "write_transfer_video", "GHOST_NOTE"]

GHOST_NOTE = "pale: simplified"
"""What the caption's panel says of the ghosts."""
PAIR = ("mj", "sim")
"""How the caption's panel names the solid and the ghost run's numbers."""


class TransferScene:
    """The frames of a transfer video: times (K,) [s] to the later run's end, the solid
    (MuJoCo) and ghost (simplified) link poses (K, R, N, 3) at the samples nearest each
    time (a stopped run's last sample after its end), one camera over both, the solid run's
    trail and faults, both runs' caption values (``values`` (K, R, 8): solid, then ghost).

    Args:
      solid, ghost: the two runs of one scenario (``"mujoco"`` and ``"simplified"``).
      fps, width, height, camera, trail, reflections: as in
        :func:`~snake_mj.presentation.video.write_video`.
      show_ghosts: draw the ghosts (False: the solid run alone, for comparisons).
    """

    def __init__(self, solid: RunRecord, ghost: RunRecord, *, fps: float = 30,
                 width: int = 640, height: int = 480, camera: str = "track",
                 trail: bool = True, reflections: bool = False, show_ghosts: bool = True):
        cameras.check_camera(camera)
        if len(solid.t) == 0 or len(ghost.t) == 0:
            raise ValueError("the record has no samples")
        if solid.scenario.n_robots != ghost.scenario.n_robots or \
                solid.scenario.robot.n_links != ghost.scenario.robot.n_links:
            raise ValueError("the two runs have different robots: not one scenario")
        self.solid, self.ghost = solid, ghost
        t_end = max(float(solid.t[-1]), float(ghost.t[-1]))
        aspect = int(width) / int(height)
        self.times = cameras.frame_times(t_end, fps)
        i_s = cameras.nearest(np.asarray(solid.t, float), self.times)
        i_g = cameras.nearest(np.asarray(ghost.t, float), self.times)
        self.poses = np.asarray(link_poses(solid), float)[i_s]
        self.ghost_poses = np.asarray(link_poses(ghost), float)[i_g]
        self.values = np.concatenate([record_values(solid, i_s), record_values(ghost, i_g)], -1)
        self.faults = fault_marks(solid, i_s, self.times)
        cm_s = np.stack([np.asarray(solid["px"], float), np.asarray(solid["py"], float)], -1)
        cm_g = np.stack([np.asarray(ghost["px"], float), np.asarray(ghost["py"], float)], -1)
        both = np.concatenate([self.poses, self.ghost_poses], axis=1)  # the camera frames both
        centres = [cameras.frame_centre(np.concatenate([cm_s[a], cm_g[b]]), p)
                   for a, b, p in zip(i_s, i_g, both)]
        self.camera = cameras.camera_path(camera, both, centres, fps, aspect=aspect)
        self.trail = TrailPoints()
        if trail:
            ts = cameras.trail_times(t_end)
            for tp, p in zip(ts, cm_s[cameras.nearest(np.asarray(solid.t, float), ts)]):
                self.trail.add(tp, p)
        fixed = {"view": (self.camera.lookat[0], float(self.camera.distance[0]))} \
            if camera == "top" else {"levels": floor_levels(self.camera, aspect)}
        self.scene = SceneModel(solid.scenario, width=width, height=height, camera=camera,
                                t_end=t_end, trail=trail, reflections=reflections,
                                ghosts=show_ghosts, faults=self.faults, **fixed)
        self.model = self.scene.model

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def pose(self, k: int) -> mujoco.MjvCamera:
        """Pose the model at frame ``k``; return the camera for it."""
        return self.scene.apply(float(self.times[k]), self.poses[k], self.camera.lookat[k],
                                float(self.camera.distance[k]), self.trail,
                                ghost_poses=self.ghost_poses[k],
                                faults_on=self.faults.frame(k) if self.faults is not None else None)

    def fault_line(self, k: int) -> str | None:
        """The caption's fault line at frame ``k`` (None: no faults)."""
        return self.faults.lines[k] if self.faults is not None else None

    def captioner(self, width: int, height: int) -> Captioner:
        """The caption naming both plants; a stopped run's banner from its stop to the end."""
        sc = self.solid.scenario
        title = (f"{sc.name} | solid: {plant_label(sc, self.solid.plant)} | "
                 f"ghost: {plant_label(sc, self.ghost.plant)}")
        stopped = next((r for r in (self.solid, self.ghost)
                        if not r.meta.get("completed", True)), self.solid)
        spec = caption_spec(sc, stopped.plant, meta=stopped.meta, t_last=float(stopped.t[-1]),
                            title=title, banner_to_end=True, faults=self.faults is not None)
        return Captioner(spec, width, height, t_end=float(self.times[-1]), ghost=GHOST_NOTE,
                         pair=PAIR)


def render_transfer_frames(solid: RunRecord, ghost: RunRecord, *, fps: float = 30,
                           width: int = 640, height: int = 480, camera: str = "track",
                           shadows: bool = False, reflections: bool = False, trail: bool = True,
                           caption: bool = True, show_ghosts: bool = True
                           ) -> Iterator[np.ndarray]:
    """Yield the transfer video's frames, (height, width, 3) uint8 RGB (each a new array);
    arguments as in :func:`write_transfer_video`."""
    check_size(fps, width, height)
    scene = TransferScene(solid, ghost, fps=fps, width=width, height=height, camera=camera,
                          trail=trail, reflections=reflections, show_ghosts=show_ghosts)
    return _frames(scene, width, height, shadows, reflections, caption)


def _frames(scene: TransferScene, width, height, shadows, reflections, caption):
    cap = scene.captioner(width, height) if caption else None
    with FrameRenderer(scene.model, width, height, shadows=shadows,
                       reflections=reflections) as renderer:
        for k in range(scene.n_frames):
            frame = renderer.draw(scene.scene, scene.pose(k))
            if cap is not None:
                cap.draw(frame, float(scene.times[k]), scene.values[k], scene.fault_line(k))
            yield frame


def write_transfer_video(solid: RunRecord, ghost: RunRecord, path: str | Path, *,
                         fps: float = 30, width: int = 640, height: int = 480,
                         camera: str = "track", shadows: bool = False,
                         reflections: bool = False, trail: bool = True, caption: bool = True,
                         crf: int = 23, preset: str = "ultrafast") -> Path:
    """Render the transfer video of ``solid`` (the MuJoCo run) with ``ghost`` (the simplified
    run of the same scenario) over it to an H.264 MP4 at ``path``; return the path.

    Written as :func:`~snake_mj.presentation.video.encode.part_path` and renamed when
    complete, like :func:`~snake_mj.presentation.video.write_video`, whose arguments these
    are; raises what it raises, and ValueError when the runs' robots differ."""
    cameras.check_camera(camera)
    check_size(fps, width, height)
    path = check_target(path)
    part = part_path(path)
    scene = TransferScene(solid, ghost, fps=fps, width=width, height=height, camera=camera,
                          trail=trail, reflections=reflections)
    frames = _frames(scene, width, height, shadows, reflections, caption)
    enc = Encoder(part, fps=fps, width=width, height=height, crf=crf, preset=preset,
                  ffmpeg=ffmpeg_exe(), container=None if path.suffix else "mp4")
    try:
        first = next(frames)
        enc.start()
        enc.put(first)
        for frame in frames:
            enc.put(frame)
        enc.finish()
        os.replace(part, path)
    except BaseException as exc:
        discard(enc, part, exc)
        raise
    finally:
        frames.close()
    return path
