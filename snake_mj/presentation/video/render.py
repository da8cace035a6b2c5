"""Offscreen drawing of a posed :class:`~snake_mj.presentation.video.scene.SceneModel` with
``mujoco.Renderer`` (its own OpenGL context, the backend ``MUJOCO_GL`` chose when mujoco was
imported: see :mod:`snake_mj.presentation.video.gl`)."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from snake_mj.presentation.video.gl import gl_note
from snake_mj.presentation.video.scene import SceneModel

__all__ = ["FrameRenderer"]

_HEADLESS_HELP = (
    "Headless rendering needs EGL (libEGL with the EGL_EXT_platform_device extension: a GPU "
    "driver, or Mesa's libegl1, libegl-mesa0 and libgl1-mesa-dri for software rendering) or "
    "OSMesa (libosmesa6); MUJOCO_GL=egl or MUJOCO_GL=osmesa selects one and must be set before "
    "mujoco is first imported (snake_mj.presentation.video.select_gl_backend() does it)")


def _backend() -> str:
    """The OpenGL backend mujoco took at its import: egl, osmesa, glfw, ..."""
    cls = getattr(mujoco, "GLContext", None)
    return (getattr(cls, "__module__", "") or "none").rsplit(".", 1)[-1]


class FrameRenderer:
    """Frames of one scene model, drawn offscreen by a ``mujoco.Renderer``.

    ``mujoco.Renderer`` owns the OpenGL context, the MuJoCo render context, the ``MjvScene``
    (its ``scene``, sized here for the model's geoms) and reads the pixels top row first
    (``render(out=)``). Two things of the video have no public ``Renderer`` API and go
    through its render context (``_mjr_context``) and its OpenGL context (``_gl_context``):
    re-uploading the trail meshes whose vertices changed (``mjr_uploadMesh``) and the shadow
    map's clipping, which follows the camera distance (``shadowClip``).

    Args:
      model: the scene model's ``MjModel``.
      width, height: frame size [px].
      shadows, reflections: MuJoCo's shadow and reflection passes (scene flags).

    Raises:
      RuntimeError: no OpenGL context could be made; the message says which backend mujoco
        uses, how it was chosen and what headless rendering needs.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, *,
                 shadows: bool = False, reflections: bool = False):
        self.model = model
        self.width, self.height = int(width), int(height)
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width,
                                             max_geom=model.ngeom + 16,
                                             font_scale=mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as exc:  # noqa: BLE001 - EGL/OSMesa/GLFW raise many kinds
            backend, wanted = _backend(), os.environ.get("MUJOCO_GL", "")
            late = (f" mujoco was imported before MUJOCO_GL={wanted!r} was set, so it uses "
                    f"{backend!r}." if wanted and backend != wanted else "")
            raise RuntimeError(
                f"cannot create an offscreen OpenGL context for the video (mujoco backend "
                f"{backend!r}: {type(exc).__name__}: {exc}). {gl_note()}.{late} "
                f"{_HEADLESS_HELP}.") from exc
        self._con = self._renderer._mjr_context  # pylint: disable=protected-access
        self._gl = self._renderer._gl_context  # pylint: disable=protected-access
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        self.shadows = bool(shadows)
        self.option = mujoco.MjvOption()
        self._name: str | None = None

    @property
    def backend(self) -> str:
        """The OpenGL backend drawing the frames (egl, osmesa, glfw, ...)."""
        return _backend()

    @property
    def gl_renderer(self) -> str:
        """Who draws: ``"<GL_VENDOR>: <GL_RENDERER>"`` of this context (e.g. ``"Mesa:
        llvmpipe (LLVM 15.0.7, 256 bits)"`` for software rendering, ``"NVIDIA Corporation:
        NVIDIA H100 ..."`` on a GPU), or ``"unknown"`` when PyOpenGL cannot say."""
        if self._name is None:
            try:
                if self._gl is not None:
                    self._gl.make_current()
                from OpenGL import GL

                vendor, name = (GL.glGetString(k) for k in (GL.GL_VENDOR, GL.GL_RENDERER))
                self._name = f"{vendor.decode()}: {name.decode()}"
            except Exception:  # noqa: BLE001 - informational only
                self._name = "unknown"
        return self._name

    def draw(self, scene: SceneModel, cam: mujoco.MjvCamera) -> np.ndarray:
        """Upload the scene's changed meshes and draw its posed frame with camera ``cam``:
        (height, width, 3) uint8 RGB, top row first, a new array (the caller may keep it)."""
        self._prepare(scene)
        self._renderer.update_scene(scene.data, cam, self.option)
        return self._renderer.render()

    def _prepare(self, scene: SceneModel) -> None:
        """Upload the scene's changed meshes; the shadow map's clipping."""
        if scene.dirty_meshes:
            if self._gl is not None:
                self._gl.make_current()
            for mesh_id in scene.dirty_meshes:
                mujoco.mjr_uploadMesh(self.model, self._con, mesh_id)
            scene.dirty_meshes.clear()
        if self.shadows:
            # the shadow map covers what the extent says: it follows the camera distance
            self._con.shadowClip = self.model.stat.extent * self.model.vis.map.shadowclip

    def draw_overlay(self, scene: SceneModel, cam: mujoco.MjvCamera,
                     overlays: list[tuple[int, str, str]]) -> np.ndarray:
        """:meth:`draw` with MuJoCo's own overlay text drawn into the frame before it is read
        back: ``overlays`` are ``(mjtGridPos, left column, right column)``
        (``mujoco.mjr_overlay``). The alternative to
        :class:`~snake_mj.presentation.video.caption.Captioner` that
        experiments/bench_video.py measures; the videos use the captioner."""
        r = self._renderer
        self._prepare(scene)
        if self._gl is not None:
            self._gl.make_current()
        r.update_scene(scene.data, cam, self.option)
        rect = mujoco.MjrRect(0, 0, self.width, self.height)
        mujoco.mjr_render(rect, r.scene, self._con)
        for gridpos, left, right in overlays:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, gridpos, rect, left, right,
                               self._con)
        out = np.empty((self.height, self.width, 3), np.uint8)
        mujoco.mjr_readPixels(out, None, rect, self._con)
        return np.ascontiguousarray(out[::-1])

    def close(self) -> None:
        """Free the OpenGL and render contexts (more than once is harmless)."""
        self._renderer.close()

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
