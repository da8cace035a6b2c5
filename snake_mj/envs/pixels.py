"""Pixels of a :class:`~snake_mj.envs.physics.SnakePhysics`: its current state drawn by the
video's scene and renderer (:mod:`snake_mj.presentation.video`), as ``Physics.render`` does
for dm_control's MuJoCo physics; :meth:`SnakePhysics.render` is the entry point.

A :class:`LiveView` is one frame size and camera: the video's visual-only scene
(:class:`~snake_mj.presentation.video.scene.SceneModel`, built once) and its OpenGL context
(:class:`~snake_mj.presentation.video.render.FrameRenderer`), posed from the plant's links at
each call: MuJoCo's links as its estimator reads them (what a MuJoCo run's video draws), the
simplified plant's chain rebuilt from its reduced state (what a simplified run's video draws).
Both cameras follow the formation's centre of mass, at the video's elevations (``track``
-70 deg, ``top`` straight down); the distance frames every link with the video's margins and
never shrinks within an episode (no zooming with the gait's undulation). Unlike a video's
``top`` camera, fixed over a whole run, an episode's extent is not known when its first frame
is drawn, hence a following top camera; no centre-of-mass trails for the same reason.
Optional captions are the video's (:class:`~snake_mj.presentation.video.caption.Captioner`):
scenario, plant, time, each robot's cross-track and synchronisation error and v_t (no v_t,ref:
the env has no controller), and, once the plant diverged, a red banner saying why.
"""

from __future__ import annotations

import math

import numpy as np

from snake_mj.core.config import ConfigError
from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.caption import Captioner, caption_spec, state_values
from snake_mj.presentation.video.render import FrameRenderer
from snake_mj.presentation.video.scene import SceneModel
from snake_mj.simulation.derived import chain_link_poses

CAMERA_IDS = {0: "track", 1: "top"}
"""``camera_id`` of :meth:`SnakePhysics.render`: an index (-1, dm_control's default, is 0) or
a name of :data:`~snake_mj.presentation.video.cameras.CAMERAS`."""
MIN_SIZE, MAX_SIZE = 16, 8192
"""Frame height and width bounds [px]."""


def check_render_args(height, width, camera_id) -> tuple[int, int, str]:
    """(height, width, camera name) of :meth:`SnakePhysics.render`'s arguments; a ConfigError
    naming the argument and its allowed values otherwise."""
    for name, v in (("height", height), ("width", width)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) \
                or not MIN_SIZE <= v <= MAX_SIZE:
            raise ConfigError(f"render: {name} = {v!r}: must be an integer in "
                              f"[{MIN_SIZE}, {MAX_SIZE}] (pixels)")
    camera = CAMERA_IDS.get(0 if camera_id == -1 else camera_id) \
        if isinstance(camera_id, (int, np.integer)) and not isinstance(camera_id, bool) \
        else camera_id if camera_id in cameras.CAMERAS else None
    if camera is None:
        allowed = ", ".join(f"{i} or {n!r}" for i, n in CAMERA_IDS.items())
        raise ConfigError(f"render: camera_id = {camera_id!r}: allowed values are {allowed} "
                          "(-1, dm_control's default camera, is 0)")
    return int(height), int(width), camera


def link_poses(physics) -> np.ndarray:
    """(R, N, 3) link poses (x [m], y [m], angle [rad]) of the physics' current state."""
    plant = physics.plant
    if plant.name == "mujoco":
        return plant.link_poses()
    s = physics.state()
    return chain_link_poses(physics.scenario, s.theta, s.px, s.py, s.phi)


class LiveView:
    """Frames (height, width, 3) uint8 of one camera, drawn from a physics' current state.

    Args:
      physics: the :class:`~snake_mj.envs.physics.SnakePhysics` (its scenario sizes the scene).
      height, width: frame size [px]; camera: ``"track"`` or ``"top"``.
      caption: draw the video's captions.
    """

    def __init__(self, physics, height: int, width: int, camera: str, *, caption: bool):
        sc = physics.scenario
        self.height, self.width, self.camera = height, width, camera
        self.aspect = width / height
        self.elevation = cameras.elevation(camera)
        self.margin = cameras.TRACK_MARGIN if camera == "track" else cameras.TOP_MARGIN
        self.scene = SceneModel(sc, width=width, height=height, camera=camera, t_end=0.0,
                                trail=False)
        self.renderer = FrameRenderer(self.scene.model, width, height)
        self.caption = bool(caption)
        self._captioner: tuple[str | None, Captioner] | None = None
        self._episode, self._distance = None, 0.0

    def draw(self, physics) -> np.ndarray:
        """The frame of ``physics`` now: a new array, top row first."""
        poses = link_poses(physics)
        s = physics.state()
        centre = cameras.frame_centre(np.stack([s.px, s.py], -1), poses)
        dx, dy = cameras.box_corners(poses[..., 0].ravel(), poses[..., 1].ravel(),
                                     centre[0], centre[1], self.margin)
        need = float(cameras.fit_distance(dx, dy, self.elevation, cameras.FOVY_DEG, self.aspect))
        if self._episode != physics.episode:          # a new episode: the camera starts afresh
            self._episode, self._distance = physics.episode, need
        self._distance = max(self._distance, need)
        t = physics.time()
        cam = self.scene.apply(t, poses, np.array([centre[0], centre[1], 0.0]),
                               self._distance, None)
        frame = self.renderer.draw(self.scene, cam)
        if self.caption:
            self._caption_for(physics).draw(frame, t, state_values(physics.scenario, s))
        return frame

    def _caption_for(self, physics) -> Captioner:
        """The captioner, made again when the plant's divergence changes (its banner)."""
        why = None if physics.diverged is None else str(physics.diverged)
        if self._captioner is None or self._captioner[0] != why:
            meta = {} if why is None else {"completed": False, "failure": why,
                                           "failure_time_s": physics.time()}
            spec = caption_spec(physics.scenario, physics.plant.name, meta=meta,
                                banner_to_end=True)
            self._captioner = (why, Captioner(spec, self.width, self.height, t_end=math.inf))
        return self._captioner[1]

    def close(self) -> None:
        """Free the OpenGL and render contexts (more than once is harmless)."""
        self.renderer.close()
