"""Offscreen MP4 of a run: rendered from its record afterwards (:func:`write_video`) or while
it runs, by a worker process (:class:`VideoStream`); the same frames either way.

Modules: ``gl`` (headless OpenGL choice), ``cameras`` (time grids, camera planners; numpy
only), ``scene`` (the MjSpec scene), ``render`` (``mujoco.Renderer``), ``caption`` (the text
drawn into the frames), ``encode`` (ffmpeg), ``write``, ``transfer`` (both plants in one
video), ``sheet`` (a sweep's contact sheet), ``stream`` / ``worker`` / ``protocol``. Design notes: docs/video.md. The names
below load their module on first use, so importing this package imports no mujoco and lets
:func:`select_gl_backend` run before mujoco is first imported.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

_EXPORTS = {
    "select_gl_backend": "gl", "choose_gl_backend": "gl",
    "CAMERAS": "cameras", "frame_times": "cameras", "trail_times": "cameras",
    "CameraPath": "cameras", "camera_path": "cameras",
    "SceneModel": "scene", "FrameRenderer": "render",
    "ffmpeg_exe": "encode", "part_path": "encode",
    "VideoScene": "write", "render_frames": "write", "write_video": "write",
    "VideoStream": "stream", "Captioner": "caption", "caption_spec": "caption",
    "TransferScene": "transfer", "render_transfer_frames": "transfer",
    "write_transfer_video": "transfer", "still": "sheet", "stills": "sheet",
    "contact_sheet": "sheet",
}
__all__ = ["select_gl_backend", "choose_gl_backend", "CAMERAS", "frame_times", "trail_times",
           "CameraPath", "camera_path", "SceneModel", "FrameRenderer", "ffmpeg_exe",
           "part_path", "VideoScene", "render_frames", "write_video", "VideoStream",
           "Captioner", "caption_spec", "TransferScene", "render_transfer_frames",
           "write_transfer_video", "still", "stills", "contact_sheet"]

if TYPE_CHECKING:
    from snake_mj.presentation.video.caption import Captioner, caption_spec
    from snake_mj.presentation.video.cameras import (CAMERAS, CameraPath, camera_path,
                                                     frame_times, trail_times)
    from snake_mj.presentation.video.encode import ffmpeg_exe, part_path
    from snake_mj.presentation.video.gl import choose_gl_backend, select_gl_backend
    from snake_mj.presentation.video.render import FrameRenderer
    from snake_mj.presentation.video.scene import SceneModel
    from snake_mj.presentation.video.sheet import contact_sheet, still, stills
    from snake_mj.presentation.video.stream import VideoStream
    from snake_mj.presentation.video.transfer import (TransferScene, render_transfer_frames,
                                                      write_transfer_video)
    from snake_mj.presentation.video.write import VideoScene, render_frames, write_video


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
