"""Offscreen MP4 of a run, rendered from its record (post-processing: no re-simulation).

:func:`write_video` builds a visual-only MuJoCo scene from the run's scenario with ``MjSpec``
and poses it from :func:`snake_mj.kinematics.link_poses`, so it works for both plants (true
link poses on MuJoCo runs, links reconstructed from the simplified coordinates otherwise) and
re-renders a saved ``timeseries.npz`` at any size, rate or camera.

Scene
  A checkered floor (1 m squares centred on whole metres), each robot's N links as capsules
  (radius ``mujoco.link_radius``, at least :data:`MIN_RADIUS_PX` pixels so that the ``top``
  view of a long run still shows them; end to end over ``robot.link_length``) in the robot's colour
  (the palette of the figures and the rerun recording: robot 1 blue, 2 orange, 3 green, ...)
  with the head, link N, in a darker shade; each robot's path y = y_j as a pale stripe of its
  colour; and, with ``trail=True``, each robot's centre-of-mass trail up to the frame's time.
  Nothing collides (``contype = conaffinity = 0``) and nothing is stepped: every link is a
  mocap body whose pose is written each frame, followed by one ``mj_kinematics``.

Frames
  One frame per ``1/fps`` of simulated time: t_k = k / fps for k = 0 .. floor(t_end fps), i.e.
  ``floor(t_end * fps) + 1`` frames (the first at t = 0, the last at or just before the end of
  the run), each showing the record sample nearest to t_k (:func:`frame_times`).

Cameras (``camera=``, one of :data:`CAMERAS`)
  ``"track"``: looks at the formation centre (mean centre of mass), 70 degrees down, zoomed so
  that every link plus a 0.4 m margin is in view; centre and distance are smoothed over +-1 s
  (the distance as a moving mean of a moving maximum, so smoothing never crops a robot).
  ``"top"``: fixed, straight down, covering the whole run's extent. Both show +x to the right
  and +y up.

Headless rendering
  MuJoCo's ``MUJOCO_GL`` picks the OpenGL backend *when mujoco is first imported in the
  process*. Importing this module before anything imports mujoco sets ``MUJOCO_GL`` when it
  is unset: ``"egl"`` when an EGL device display can be initialised (a GPU driver or Mesa's
  software EGL; probed with ctypes, nothing gets bound), else ``"osmesa"`` when libOSMesa is
  installed, else ``"egl"``. So set ``MUJOCO_GL`` yourself, or import this module first, to
  choose. When mujoco was imported earlier with ``MUJOCO_GL`` unset (its GLFW default, which
  needs a display) and there is no display, the EGL or OSMesa context is created directly
  (PyOpenGL binds one platform per process, so after EGL was tried OSMesa cannot be, and
  the other way round). When no backend works, :class:`RuntimeError` names the libraries
  that are missing. A ``MUJOCO_GL`` set by the user is never changed.

Speed
  Software OpenGL (Mesa llvmpipe) is fill- and vertex-bound and pays per geom, so the scene
  avoids what costs: no multisampling, no floor texture (the light and the dark squares are
  two flat meshes), capsules tessellated for their size on screen, the trail merged into
  meshes as it grows, shadows and reflections off (``shadows=True`` / ``reflections=True``
  turn them on; reflections use a textured reflective floor and are several times slower).
  Rendering (main thread) and encoding (ffmpeg, fed by a thread) overlap. On a 2-core machine
  with llvmpipe a 60 s run at 640x480 and 30 fps (1801 frames) takes about 12 s.

Encoding
  Frames are streamed to ffmpeg (``mediapy.VideoWriter``; H.264, yuv420p, ``+faststart``).
  No system ffmpeg is needed: the binary bundled with ``imageio-ffmpeg`` is used unless the
  environment variable ``SNAKE_MJ_FFMPEG`` names another ffmpeg (``IMAGEIO_FFMPEG_EXE`` is
  honoured too, through imageio-ffmpeg). The video is written to ``<stem>.part<suffix>`` next
  to the target and renamed to the target only when complete; on any error or
  KeyboardInterrupt the partial file is removed and a file already under the target name is
  left untouched.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys


# --------------------------------------------------------------------------------------------
# OpenGL backend: must be decided before the first `import mujoco` in the process.
# --------------------------------------------------------------------------------------------

_EGL_PLATFORM_DEVICE_EXT = 0x313F


def _egl_device_display_works() -> bool:
    """Whether an EGL device display can be initialised (what mujoco.egl needs), probed with
    ctypes so that neither mujoco nor PyOpenGL is imported with a backend fixed."""
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        gpa = lib.eglGetProcAddress
        gpa.restype, gpa.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        query_ptr, display_ptr = gpa(b"eglQueryDevicesEXT"), gpa(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return False
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                 ctypes.POINTER(ctypes.c_int))(query_ptr)
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                       ctypes.c_void_p)(display_ptr)
        lib.eglInitialize.restype = ctypes.c_uint
        lib.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.eglTerminate.argtypes = [ctypes.c_void_p]
        n = ctypes.c_int(0)
        if not query(0, None, ctypes.byref(n)) or n.value < 1:
            return False
        devices = (ctypes.c_void_p * n.value)()
        if not query(n.value, devices, ctypes.byref(n)):
            return False
        for dev in devices[:n.value]:
            display = get_display(_EGL_PLATFORM_DEVICE_EXT, dev, None)
            major, minor = ctypes.c_int(), ctypes.c_int()
            if display and lib.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
                lib.eglTerminate(display)
                return True
    except (OSError, AttributeError, TypeError, ValueError):
        return False
    return False


def _osmesa_present() -> bool:
    return ctypes.util.find_library("OSMesa") is not None


def _choose_gl_backend() -> str:
    """Set ``MUJOCO_GL`` (when unset and mujoco is not imported yet); return how the backend
    was chosen, for error messages."""
    if "MUJOCO_GL" in os.environ:
        return f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} was set by the environment"
    if "mujoco" in sys.modules:
        return ("mujoco was imported before snake_mj.sinks.video with MUJOCO_GL unset, so it "
                "uses its default backend (GLFW, which needs a display)")
    if _egl_device_display_works():
        os.environ["MUJOCO_GL"] = "egl"
        return "MUJOCO_GL='egl' was chosen (an EGL device display initialised)"
    if _osmesa_present():
        os.environ["MUJOCO_GL"] = "osmesa"
        return "MUJOCO_GL='osmesa' was chosen (no EGL device display, libOSMesa found)"
    os.environ["MUJOCO_GL"] = "egl"
    return ("MUJOCO_GL='egl' was chosen although no EGL device display initialised and no "
            "libOSMesa was found")


_GL_NOTE = _choose_gl_backend()

# pylint: disable=wrong-import-position
import functools  # noqa: E402
import importlib  # noqa: E402
import math  # noqa: E402
import queue  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ..kinematics import link_poses  # noqa: E402
from ..record import RunRecord  # noqa: E402

__all__ = ["CAMERAS", "VideoScene", "Offscreen", "frame_times", "render_frames", "write_video",
           "ffmpeg_exe", "part_path"]

CAMERAS: tuple[str, ...] = ("track", "top")
"""The camera names :func:`write_video` accepts."""

ROBOT_COLORS: tuple[tuple[float, float, float], ...] = tuple(
    (r / 255, g / 255, b / 255) for r, g, b in (
        (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
        (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)))
"""Robot j's colour (RGB in [0, 1]): matplotlib's tab10, as in the figures and rerun."""

TRACK_ELEVATION_DEG = -70.0
"""Elevation of the ``"track"`` camera [deg] (-90 is straight down)."""
TRACK_MARGIN = 0.4
"""Margin kept around the robots by the ``"track"`` camera [m]."""
TRACK_SMOOTH_S = 1.0
"""Half-window of the ``"track"`` camera's smoothing [s]."""
TOP_MARGIN = 0.5
"""Margin around the run's extent kept by the ``"top"`` camera [m]."""
MIN_HALF_VIEW = 1.0
"""Smallest half-extent of ground either camera frames [m]."""
TRAIL_DT = 0.5
"""Time spacing of the centre-of-mass trail's segments [s]."""
TRAIL_CHUNK = 10
"""Trail segments merged into one mesh once all of them are drawn."""
FLOOR_SQUARE = 1.0
"""Side of the floor's checker squares [m]."""
FOVY_DEG = 45.0
"""Vertical field of view of both cameras [deg]."""
MIN_RADIUS_PX = 2.0
"""Smallest drawn link radius [px] at the camera's typical distance; links are drawn at
``mujoco.link_radius`` unless that is thinner."""

_AZIMUTH = 90.0  # looking along +y: +x right, +y up in the image
_HEAD_SHADE = 0.55  # head colour = robot colour scaled by this
_FLOOR_LIGHT = (0.87, 0.87, 0.85)
_FLOOR_DARK = (0.76, 0.77, 0.76)


def _check_camera(camera: str) -> None:
    if camera not in CAMERAS:
        raise ValueError(f"camera = {camera!r}: allowed values are {', '.join(map(repr, CAMERAS))}")


# --------------------------------------------------------------------------------------------
# Frame times and cameras (numpy only)
# --------------------------------------------------------------------------------------------


def frame_times(t_end: float, fps: float) -> np.ndarray:
    """Video frame times [s]: k / fps for k = 0 .. floor(t_end fps), i.e.
    ``floor(t_end * fps) + 1`` frames."""
    n = int(math.floor(t_end * fps + 1e-6)) + 1
    return np.arange(n) / fps


def _nearest(t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Indices of the samples of sorted ``t`` nearest to ``tq``."""
    if len(t) == 1:
        return np.zeros(len(tq), dtype=int)
    i = np.clip(np.searchsorted(t, tq), 1, len(t) - 1)
    return np.where((tq - t[i - 1]) <= (t[i] - tq), i - 1, i)


def _moving(a: np.ndarray, half: int, op: str) -> np.ndarray:
    """Centred moving mean or max along axis 0 over 2*half+1 samples, edges padded."""
    if half <= 0 or len(a) < 2:
        return a.copy()
    pad = np.concatenate([np.repeat(a[:1], half, 0), a, np.repeat(a[-1:], half, 0)])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1, axis=0)
    return win.mean(-1) if op == "mean" else win.max(-1)


def _fit_distance(dx: np.ndarray, dy: np.ndarray, elevation_deg: float, fovy_deg: float,
                  aspect: float) -> np.ndarray:
    """Smallest camera distance that keeps the ground points (dx, dy) (..., P), offsets from
    the look-at point [m], in view; returns (...,).

    For a camera at azimuth 90 (looking along +y) and elevation e < 0, a ground point (x, y)
    is at depth d + y cos e, at image height -y sin e and image width x; it is in view when
    both, divided by the depth, fit tan(fovy/2) (times the aspect ratio for the width).
    """
    e = math.radians(elevation_deg)
    tan_half = math.tan(math.radians(fovy_deg) / 2)
    vertical = np.abs(dy) * abs(math.sin(e)) / tan_half - dy * math.cos(e)
    horizontal = np.abs(dx) / (tan_half * aspect) - dy * math.cos(e)
    return np.maximum(vertical, horizontal).max(-1)


def _box_corners(x: np.ndarray, y: np.ndarray, cx, cy, margin: float):
    """Corner offsets (..., 4) from (cx, cy) of the margin-inflated bounding box of the
    points (..., P), each half-extent at least :data:`MIN_HALF_VIEW`. The box is convex and
    the fit constraints of :func:`_fit_distance` are convex, so its corners suffice."""
    x0 = np.minimum(np.nanmin(x, -1) - cx - margin, -MIN_HALF_VIEW)
    x1 = np.maximum(np.nanmax(x, -1) - cx + margin, MIN_HALF_VIEW)
    y0 = np.minimum(np.nanmin(y, -1) - cy - margin, -MIN_HALF_VIEW)
    y1 = np.maximum(np.nanmax(y, -1) - cy + margin, MIN_HALF_VIEW)
    return np.stack([x0, x1, x0, x1], -1), np.stack([y0, y0, y1, y1], -1)


@dataclass
class CameraPath:
    """Per-frame free-camera parameters: look-at (K, 3) [m], distance (K,) [m], elevation and
    azimuth [deg]."""

    lookat: np.ndarray
    distance: np.ndarray
    elevation: float
    azimuth: float = _AZIMUTH

    def footprint(self, fovy_deg: float, aspect: float) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the ground seen over all frames."""
        e, a = math.radians(self.elevation), math.radians(self.azimuth)
        fwd = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
        right = np.cross(fwd, up)
        th = math.tan(math.radians(fovy_deg) / 2)
        rays = np.array([fwd + v * th * up + h * th * aspect * right
                         for v in (-1, 1) for h in (-1, 1)])  # (4, 3)
        pos = self.lookat - self.distance[:, None] * fwd  # (K, 3)
        # ground hits; a ray at or above the horizon is cut at 10 view distances
        down = np.minimum(rays[:, 2], -1e-3)
        s = np.minimum(-pos[:, 2:3] / down[None, :], 10 * self.distance[:, None])  # (K, 4)
        hx = pos[:, :1] + s * rays[None, :, 0]
        hy = pos[:, 1:2] + s * rays[None, :, 1]
        return float(hx.min()), float(hx.max()), float(hy.min()), float(hy.max())


def camera_path(name: str, poses: np.ndarray, centres: np.ndarray, fps: float, *,
                aspect: float, fovy_deg: float = FOVY_DEG) -> CameraPath:
    """Camera ``name`` over frames with link poses ``poses`` (K, R, N, 3) and formation
    centres ``centres`` (K, 2) [m]."""
    _check_camera(name)
    k = len(poses)
    x = poses[..., 0].reshape(k, -1)
    y = poses[..., 1].reshape(k, -1)
    if name == "top":
        xa, ya = x[np.isfinite(x)], y[np.isfinite(y)]
        c = np.array([(xa.min() + xa.max()) / 2, (ya.min() + ya.max()) / 2])
        dx, dy = _box_corners(xa, ya, c[0], c[1], TOP_MARGIN)
        d = float(_fit_distance(dx, dy, -90.0, fovy_deg, aspect))
        return CameraPath(np.tile([c[0], c[1], 0.0], (k, 1)), np.full(k, d), -90.0)
    half = int(round(TRACK_SMOOTH_S * fps))
    c = _moving(centres, half, "mean")
    dx, dy = _box_corners(x, y, c[:, 0], c[:, 1], TRACK_MARGIN)  # (K, 4)
    d = _fit_distance(dx, dy, TRACK_ELEVATION_DEG, fovy_deg, aspect)
    # a moving mean of a moving max over the same window is >= the raw need at every frame
    d = _moving(_moving(d, half, "max"), half, "mean")
    return CameraPath(np.concatenate([c, np.zeros((k, 1))], axis=1), d, TRACK_ELEVATION_DEG)


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


def _quat_z(angle: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of rotations by ``angle`` [rad] about z."""
    h = 0.5 * np.asarray(angle, float)
    z = np.zeros_like(h)
    return np.stack([np.cos(h), z, z, np.sin(h)], -1)


def _checker_squares(x0: float, x1: float, y0: float, y1: float, side: float, parity: int,
                     grow: float = 0.0):
    """Vertices (V, 3) and triangles (F, 3) of the squares with (i + j) % 2 == parity of a
    checkerboard of squares centred on (i side, j side), covering [x0, x1] x [y0, y1], at
    z = 0, each grown by ``grow`` [m] on every side."""
    i0, i1 = math.floor(x0 / side - 0.5), math.ceil(x1 / side + 0.5)
    j0, j1 = math.floor(y0 / side - 0.5), math.ceil(y1 / side + 0.5)
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    sel = (ii + jj) % 2 == parity
    cx, cy = ii[sel] * side, jj[sel] * side
    h = side / 2 + grow
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    v = np.zeros((len(cx), 4, 3))
    v[..., 0] = cx[:, None] + corners[:, 0]
    v[..., 1] = cy[:, None] + corners[:, 1]
    base = 4 * np.arange(len(cx))[:, None]
    f = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=0)
    return v.reshape(-1, 3), f


def _ribbon(segments, half_width: float):
    """Vertices and triangles of flat quads along the segments [(a, b), ...] (2D points),
    ``half_width`` either side and extended by it past both ends (no gaps at the joints)."""
    v, f = [], []
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        u = (b - a) / np.hypot(*(b - a))
        n = np.array([-u[1], u[0]]) * half_width
        a, b = a - u * half_width, b + u * half_width
        base = len(v)
        v += [[*(a - n), 0.0], [*(b - n), 0.0], [*(b + n), 0.0], [*(a + n), 0.0]]
        f += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return np.array(v), np.array(f)


def _add_flat_mesh(spec: mujoco.MjSpec, name: str, v: np.ndarray, f: np.ndarray) -> None:
    """A mesh of upward-facing triangles at z = 0, plus one vertex 1 cm below used by no
    face (the compiler's convex hull needs a volume)."""
    v = np.concatenate([v, [[v[0, 0], v[0, 1], -0.01]]])
    mesh = spec.add_mesh(name=name)
    mesh.uservert = v.ravel().tolist()
    mesh.userface = np.asarray(f).ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL


class VideoScene:
    """The visual-only MuJoCo model of a run, the frames' poses and the camera path.

    Args:
      record: the run.
      fps, width, height, camera, trail, reflections: as in :func:`write_video`.
      show_robots: draw the snakes (False gives the empty scene, for comparisons).
    """

    def __init__(self, record: RunRecord, *, fps: float = 30, width: int = 640,
                 height: int = 480, camera: str = "track", trail: bool = True,
                 reflections: bool = False, show_robots: bool = True):
        _check_camera(camera)
        if len(record.t) == 0:
            raise ValueError("the record has no samples")
        sc = record.scenario
        self.width, self.height = int(width), int(height)
        self.n_robots, self.n_links = sc.n_robots, sc.robot.n_links
        t = np.asarray(record.t, float)
        self.times = frame_times(float(t[-1]), fps)
        idx = _nearest(t, self.times)
        self.poses = np.asarray(link_poses(record), float)[idx]  # (K, R, N, 3)
        cm = np.stack([np.asarray(record["px"], float), np.asarray(record["py"], float)], -1)
        centres = np.nanmean(cm[idx], axis=1)  # (K, 2)
        fallback = np.nanmean(self.poses[..., :2], axis=(1, 2))
        centres = np.where(np.isfinite(centres), centres, fallback)
        if not np.isfinite(centres).all():
            raise ValueError("the record has frames with no finite robot position")
        aspect = self.width / self.height
        self.camera = camera_path(camera, self.poses, centres, fps, aspect=aspect)
        # metres per pixel at the typical distance: widths of the thin stripes
        mpp = (2 * float(np.median(self.camera.distance)) * math.tan(math.radians(FOVY_DEG) / 2)
               / self.height)
        self.model = self._build(sc, record, cm, mpp, aspect, trail, reflections, show_robots)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)  # lights and static geoms
        self._trail_alpha = self.model.geom_rgba[self._trail_ids, 3].copy()
        # mocap order is robot-major, link-minor: the bodies were added in that order
        mocap = self.model.body_mocapid[self._link_body_ids]
        if not np.array_equal(mocap, np.arange(len(mocap))):
            raise AssertionError("unexpected mocap body order")
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation = self.camera.elevation
        self.cam.azimuth = self.camera.azimuth

    @property
    def n_frames(self) -> int:
        return len(self.times)

    # -- model -----------------------------------------------------------------------------------

    def _build(self, sc, record, cm, mpp, aspect, trail, reflections, show_robots):
        # a link is drawn at least MIN_RADIUS_PX pixels in radius (the "top" view of a long
        # run would show 2 cm links about one pixel wide), at most 0.45 link lengths
        l_link = sc.robot.link_length
        r_link = min(max(sc.mujoco.link_radius, MIN_RADIUS_PX * mpp), 0.45 * l_link)
        spec = mujoco.MjSpec()
        spec.modelname = "snake_mj_video"
        vis = spec.visual
        vis.global_.offwidth = max(self.width, 640)
        vis.global_.offheight = max(self.height, 480)
        vis.global_.fovy = FOVY_DEG
        # llvmpipe is vertex- and fill-bound: no multisampling (its resolve alone costs more
        # than the scene), capsules tessellated just enough for their size on screen, box
        # faces and planes as single quads
        q = vis.quality
        q.offsamples, q.numquads = 0, 1
        mpp_near = mpp * float(np.min(self.camera.distance) / np.median(self.camera.distance))
        r_px = r_link / mpp_near  # largest link radius on screen [px]
        q.numslices, q.numstacks = (8, 2) if r_px < 3 else (12, 4) if r_px < 8 else (16, 6)
        vis.headlight.ambient = [0.32, 0.32, 0.32]
        vis.headlight.diffuse = [0.36, 0.36, 0.36]
        vis.headlight.specular = [0.05, 0.05, 0.05]

        x0, x1, y0, y1 = self.camera.footprint(FOVY_DEG, aspect)
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        d_max = float(np.max(self.camera.distance))
        # clipping planes at 0.01 and zfar times the extent: near ~ 1/200 of the distance
        spec.stat.extent = max(0.5, d_max / 2)
        spec.stat.center = [centre[0], centre[1], 0.0]
        vis.map.znear = 0.01
        vis.map.zfar = 4 * (d_max + max(x1 - x0, y1 - y0)) / spec.stat.extent

        wb = spec.worldbody
        light = wb.add_light(name="sun", pos=[centre[0], centre[1], 20.0], dir=[0.25, 0.4, -1.0])
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.diffuse = [0.4, 0.4, 0.4]
        light.ambient = [0.0, 0.0, 0.0]
        light.specular = [0.15, 0.15, 0.15]
        light.castshadow = True  # drawn only when the scene's shadow flag is on

        spec.add_material(name="flat", specular=0.0, shininess=0.0, reflectance=0.0)
        spec.add_material(name="body", specular=0.35, shininess=0.4, reflectance=0.0)
        free = dict(contype=0, conaffinity=0)

        # floor: covers everything either camera sees, with a margin
        pad = 2.0
        half = [max((x1 - x0) / 2 + pad, 1.0), max((y1 - y0) / 2 + pad, 1.0), 1.0]
        if reflections:
            tex = spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                   builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64,
                                   height=64, rgb1=list(_FLOOR_LIGHT), rgb2=list(_FLOOR_DARK))
            mat = spec.add_material(name="floor", texrepeat=[1 / FLOOR_SQUARE] * 2,
                                    texuniform=True, reflectance=0.15, specular=0.0,
                                    shininess=0.0)
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
            # the texture's square edges lie half a square from the plane's centre: centre it
            # on the grid so that squares are centred on multiples of FLOOR_SQUARE
            grid = [round(c / FLOOR_SQUARE) * FLOOR_SQUARE for c in centre]
            wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                        pos=[grid[0], grid[1], 0.0], size=[h + 1.0 for h in half[:2]] + [1.0],
                        material="floor", rgba=[1, 1, 1, 1], **free)
        else:
            # the light and the dark squares as two meshes (no texture sampling, no full-screen
            # plane under them: two draw calls and one layer of pixels); the light squares are
            # grown by 5 mm under the dark ones so that no crack shows between them
            box = (x0 - pad, x1 + pad, y0 - pad, y1 + pad)
            for name, parity, grow, z, col in (("floor", 0, 0.005, 0.0, _FLOOR_LIGHT),
                                               ("checker", 1, 0.0, 0.001, _FLOOR_DARK)):
                v, f = _checker_squares(*box, FLOOR_SQUARE, parity, grow)
                _add_flat_mesh(spec, name, v, f)
                wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                            pos=[0.0, 0.0, z], material="flat", rgba=[*col, 1.0], **free)

        # paths y = y_j: pale stripes across the floor
        path_w = max(0.01, 1.0 * mpp)
        for j, rb in enumerate(sc.formation.robots):
            col = np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)])
            pale = col + (1 - col) * 0.35
            wb.add_geom(name=f"path{rb.id}", type=mujoco.mjtGeom.mjGEOM_BOX,
                        pos=[centre[0], rb.y_path, 0.002],
                        size=[half[0], path_w, 0.0003], material="flat", rgba=[*pale, 1.0], **free)

        # centre-of-mass trails: one thin box per TRAIL_DT segment, and the segments of every
        # TRAIL_CHUNK as one mesh; a frame shows the meshes of the finished chunks and the
        # boxes of the finished segments of the current chunk (few geoms: llvmpipe pays per
        # geom), everything else is hidden with alpha 0
        trail_names, trail_show_from, trail_hide_from = [], [], []
        if trail:
            t = np.asarray(record.t, float)
            ts = np.arange(0.0, t[-1] + 1e-9, TRAIL_DT)
            if ts[-1] < t[-1] - 1e-9:
                ts = np.append(ts, t[-1])
            pts = cm[_nearest(t, ts)]  # (S+1, R, 2)
            trail_w = max(0.006, 0.6 * mpp)
            for j in range(self.n_robots):
                col = [*(np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)]) * 0.85), 1.0]
                segs = [(s_, pts[s_, j], pts[s_ + 1, j]) for s_ in range(len(ts) - 1)
                        if np.isfinite(pts[s_:s_ + 2, j]).all()
                        and np.hypot(*(pts[s_ + 1, j] - pts[s_, j])) > 1e-6]
                for c0 in range(0, len(segs), TRAIL_CHUNK):
                    chunk = segs[c0:c0 + TRAIL_CHUNK]
                    chunk_end = ts[chunk[-1][0] + 1]
                    for s_, a_, b_ in chunk:
                        name = f"trail{j + 1}_{s_}"
                        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                                    fromto=[a_[0], a_[1], 0.003, b_[0], b_[1], 0.003],
                                    size=[trail_w, 0.0003, 0.0], material="flat", rgba=col,
                                    **free)
                        trail_names.append(name)
                        trail_show_from.append(ts[s_ + 1])
                        trail_hide_from.append(chunk_end)
                    name = f"trail{j + 1}_chunk{c0 // TRAIL_CHUNK}"
                    v, f = _ribbon([(a_, b_) for _, a_, b_ in chunk], trail_w)
                    _add_flat_mesh(spec, name, v, f)
                    wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                pos=[0.0, 0.0, 0.003], material="flat", rgba=col, **free)
                    trail_names.append(name)
                    trail_show_from.append(chunk_end)
                    trail_hide_from.append(np.inf)
        self._trail_show = np.array(trail_show_from, float)
        self._trail_hide = np.array(trail_hide_from, float)

        # links: mocap bodies, each holding a capsule along the body's x axis
        half_len = max(l_link / 2 - r_link, 1e-4)
        link_names = []
        for j in range(self.n_robots):
            col = np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)])
            for i in range(self.n_links):
                body = wb.add_body(name=f"r{j + 1}_link{i + 1}", mocap=True, pos=[0, 0, -1.0])
                shade = col * _HEAD_SHADE if i == self.n_links - 1 else col
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r_link, half_len, 0.0],
                              quat=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0], material="body",
                              rgba=[*shade, 1.0 if show_robots else 0.0], **free)
                link_names.append(body.name)
        model = spec.compile()
        self._trail_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)
                                    for n in trail_names], dtype=int)
        self._link_body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
                                        for n in link_names], dtype=int)
        self._link_z = r_link
        return model

    # -- per frame -------------------------------------------------------------------------------

    def pose(self, k: int) -> mujoco.MjvCamera:
        """Pose the model at frame ``k``; return the camera for it."""
        p = self.poses[k].reshape(-1, 3)
        ok = np.isfinite(p).all(-1)
        pos = self.data.mocap_pos
        pos[:, 0] = np.where(ok, p[:, 0], 0.0)
        pos[:, 1] = np.where(ok, p[:, 1], 0.0)
        pos[:, 2] = np.where(ok, self._link_z, -1.0)  # a non-finite link is hidden under the floor
        self.data.mocap_quat[:] = _quat_z(np.where(ok, p[:, 2], 0.0))
        if len(self._trail_ids):
            t = self.times[k] + 1e-9
            shown = (self._trail_show <= t) & (t < self._trail_hide)
            self.model.geom_rgba[self._trail_ids, 3] = np.where(shown, self._trail_alpha, 0.0)
        mujoco.mj_kinematics(self.model, self.data)
        self.cam.lookat[:] = self.camera.lookat[k]
        self.cam.distance = float(self.camera.distance[k])
        return self.cam


# --------------------------------------------------------------------------------------------
# Offscreen rendering
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _egl_ok() -> bool:
    return _egl_device_display_works()


def _context_candidates() -> list[tuple[str, Callable[[], type]]]:
    """The OpenGL context classes to try, in order, as (name, loader).

    ``mujoco.GLContext`` is the backend MUJOCO_GL chose when mujoco was imported. When that
    is GLFW (MUJOCO_GL was unset) and there is no display, the headless backends are loaded
    directly: MjrContext only needs *a* current context. PyOpenGL binds its platform once, at
    its first import, so EGL and OSMesa are only tried while PyOpenGL is unbound or bound to
    them.
    """
    configured = getattr(mujoco, "GLContext", None)
    module = getattr(configured, "__module__", "") or ""
    out: list[tuple[str, Callable[[], type]]] = []
    if module in ("mujoco.egl", "mujoco.osmesa"):
        return [(module.rsplit(".", 1)[-1], lambda: configured)]
    if configured is not None and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        out.append((module.rsplit(".", 1)[-1] or "configured", lambda: configured))
    bound = os.environ.get("PYOPENGL_PLATFORM", "").lower() if "OpenGL" in sys.modules else ""
    if bound in ("", "egl") and (bound == "egl" or _egl_ok()):
        out.append(("egl", lambda: importlib.import_module("mujoco.egl").GLContext))
    if bound in ("", "osmesa") and _osmesa_present():
        out.append(("osmesa", lambda: importlib.import_module("mujoco.osmesa").GLContext))
    if not out and configured is not None:
        out.append((module.rsplit(".", 1)[-1] or "configured", lambda: configured))
    return out


class Offscreen:
    """An offscreen OpenGL context, MuJoCo render context and scene for one model.

    Frames come out bottom row first, as OpenGL reads them; :meth:`render` returns the
    flipped view (no copy).
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, *,
                 shadows: bool = False, reflections: bool = False):
        self._gl = None
        self._con = None
        errors = []
        for name, load in _context_candidates():
            try:
                self._gl = load()(width, height)
                self._gl.make_current()
                self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
                self.backend = name
                break
            except Exception as exc:  # noqa: BLE001 - EGL/OSMesa/GLFW raise many kinds
                errors.append(f"{name}: {type(exc).__name__}: {exc}")
                self.close()
        if self._con is None:
            tried = "; ".join(errors) or "no OpenGL backend is available"
            raise RuntimeError(
                f"cannot create an offscreen OpenGL context for the video ({tried}). "
                f"{_GL_NOTE}. Headless rendering needs EGL (libEGL with the "
                "EGL_EXT_platform_device extension: a GPU driver, or Mesa's libegl1, "
                "libegl-mesa0 and libgl1-mesa-dri for software rendering) or OSMesa "
                "(libosmesa6); MUJOCO_GL=egl or MUJOCO_GL=osmesa selects one and must be set "
                f"before mujoco is first imported (MUJOCO_GL is now "
                f"{os.environ.get('MUJOCO_GL', '')!r})."
            )
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self.model = model
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 16)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        self.option = mujoco.MjvOption()
        self._buf = np.empty((height, width, 3), np.uint8)

    def render(self, data: mujoco.MjData, cam: mujoco.MjvCamera) -> np.ndarray:
        """The frame (height, width, 3) uint8, a view valid until the next call."""
        mujoco.mjv_updateScene(self.model, data, self.option, None, cam,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self._con)
        mujoco.mjr_readPixels(self._buf, None, self.rect, self._con)
        return self._buf[::-1]

    def close(self) -> None:
        if self._con is not None:
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> "Offscreen":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_size(fps: float, width: int, height: int) -> None:
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (
            math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps = {fps!r}: must be a positive number")
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 16 or v % 2:
            raise ValueError(f"{name} = {v!r}: must be an even integer >= 16 (H.264, yuv420p)")


def render_frames(record: RunRecord, *, fps: float = 30, width: int = 640, height: int = 480,
                  camera: str = "track", shadows: bool = False, reflections: bool = False,
                  trail: bool = True, show_robots: bool = True) -> Iterator[np.ndarray]:
    """Yield the video's frames, (height, width, 3) uint8, one per :func:`frame_times`.

    Each frame is a view into a buffer that the next frame overwrites: copy it to keep it.
    The scene and the GL context are made on the first ``next()``.
    """
    _check_size(fps, width, height)
    scene = VideoScene(record, fps=fps, width=width, height=height, camera=camera, trail=trail,
                       reflections=reflections, show_robots=show_robots)
    with Offscreen(scene.model, width, height, shadows=shadows,
                   reflections=reflections) as off:
        for k in range(scene.n_frames):
            yield off.render(scene.data, scene.pose(k))


# --------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------


def ffmpeg_exe() -> str:
    """The ffmpeg used for encoding: ``$SNAKE_MJ_FFMPEG``, else imageio-ffmpeg's (which
    honours ``$IMAGEIO_FFMPEG_EXE``, else uses its bundled binary)."""
    exe = os.environ.get("SNAKE_MJ_FFMPEG")
    if exe:
        if not (Path(exe).is_file() and os.access(exe, os.X_OK)):
            raise RuntimeError(f"SNAKE_MJ_FFMPEG={exe!r} is not an executable file")
        return exe
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise RuntimeError("no ffmpeg to encode the video: install imageio-ffmpeg or set "
                           "SNAKE_MJ_FFMPEG to an ffmpeg executable") from exc
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:
        raise RuntimeError(f"no ffmpeg to encode the video ({exc}); set SNAKE_MJ_FFMPEG to an "
                           "ffmpeg executable") from exc


def part_path(path: str | Path) -> Path:
    """Where :func:`write_video` writes ``path`` while encoding: ``<stem>.part<suffix>``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.part{path.suffix or '.mp4'}")


def _abort_writer(writer) -> str:
    """Stop ffmpeg at once (no finalising of a partial file), release the writer and return
    what ffmpeg wrote to stderr (best effort).

    ``VideoWriter.close`` would wait for ffmpeg to finish the partial file; killing the
    process first needs the writer's process handle (mediapy private attributes; without
    them the writer is closed normally)."""
    said = ""
    proc = getattr(writer, "_proc", None)
    if proc is not None:
        try:
            proc.kill()
            proc.wait()
        except OSError:
            pass
        try:
            if proc.stderr is not None:
                said = proc.stderr.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError):
            pass
        for stream in (proc.stdin, proc.stderr, proc.stdout):
            try:
                if stream is not None:
                    stream.close()
            except (OSError, ValueError):
                pass
        writer._proc = None
        writer._popen = None
    try:
        writer.close()
    except Exception:  # noqa: BLE001 - the original error is the one to report
        pass
    return said


class _EncoderError(RuntimeError):
    """ffmpeg stopped taking frames."""


def _pump(writer, frames: "queue.Queue", failure: list) -> None:
    """Encoder thread: feed queued frames to ffmpeg until the ``None`` sentinel. Pipe writes
    release the GIL, so rendering (main thread) and encoding (ffmpeg) overlap."""
    try:
        while (frame := frames.get()) is not None:
            writer.add_image(frame)
    except BaseException as exc:  # noqa: BLE001 - handed to the main thread
        failure.append(exc)


def _put(frames: "queue.Queue", item, thread: threading.Thread, failure: list) -> None:
    """Queue ``item`` for the encoder thread; raise the thread's error if it stopped."""
    while True:
        if failure:
            raise _EncoderError(f"encoding failed: {failure[0]}") from failure[0]
        try:
            frames.put(item, timeout=0.1)
            return
        except queue.Full:
            if not thread.is_alive():
                raise _EncoderError("encoding failed: the encoder thread stopped") from None


def write_video(record: RunRecord, path: str | Path, *, fps: float = 30, width: int = 640,
                height: int = 480, camera: str = "track", shadows: bool = False,
                reflections: bool = False, trail: bool = True, crf: int = 23,
                preset: str = "ultrafast",
                progress: Callable[[int, int], None] | None = None) -> Path:
    """Render ``record`` to an H.264 MP4 at ``path``; return the path.

    Args:
      record: the run, either plant (a loaded ``timeseries.npz`` works).
      path: the output file; its directory must exist. Written as ``<stem>.part<suffix>``
        beside it and renamed when complete (:func:`part_path`).
      fps: frame rate [1/s]; one frame per 1/fps of simulated time, ``floor(t_end*fps) + 1``
        frames (:func:`frame_times`).
      width, height: frame size [px], even integers.
      camera: one of :data:`CAMERAS`: ``"track"`` follows the formation, ``"top"`` is fixed
        over the whole run.
      shadows, reflections: MuJoCo's shadow and floor-reflection passes (slower).
      trail: draw the centre-of-mass trails.
      crf, preset: x264 constant rate factor (lower: better and larger) and speed preset
        (``"ultrafast"`` keeps the encoder from being the bottleneck; ``"veryfast"`` gives
        files about a third the size for about twice the encoding time).
      progress: called as ``progress(frames_done, n_frames)`` after every rendered frame.

    Raises:
      ValueError: unknown camera, bad size or frame rate, empty record.
      RuntimeError: no offscreen OpenGL context (EGL/OSMesa missing), no ffmpeg, or ffmpeg
        failed.
    """
    import mediapy

    _check_camera(camera)
    _check_size(fps, width, height)
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: the directory {path.parent} does not exist")
    mediapy.set_ffmpeg(ffmpeg_exe())
    part = part_path(path)
    args = ["-preset", str(preset), "-movflags", "+faststart"]
    if not path.suffix:
        args += ["-f", "mp4"]
    frames = render_frames(record, fps=fps, width=width, height=height, camera=camera,
                           shadows=shadows, reflections=reflections, trail=trail)
    n = len(frame_times(float(record.t[-1]), fps)) if len(record.t) else 0
    writer = thread = None
    pending: queue.Queue = queue.Queue(maxsize=8)
    failure: list = []
    try:
        # the scene and the GL context are made before ffmpeg starts: their errors leave no file
        first = np.ascontiguousarray(next(frames))
        writer = mediapy.VideoWriter(part, (height, width), fps=fps, codec="h264", crf=crf,
                                     ffmpeg_args=args, encoded_format="yuv420p")
        writer.__enter__()
        thread = threading.Thread(target=_pump, args=(writer, pending, failure),
                                  name="snake_mj-video-encoder", daemon=True)
        thread.start()
        _put(pending, first, thread, failure)
        done = 1
        if progress is not None:
            progress(done, n)
        for frame in frames:
            _put(pending, np.ascontiguousarray(frame), thread, failure)  # a copy: the buffer is reused
            done += 1
            if progress is not None:
                progress(done, n)
        _put(pending, None, thread, failure)
        thread.join()
        if failure:
            raise _EncoderError(f"encoding failed: {failure[0]}") from failure[0]
        w, writer = writer, None
        w.close()  # waits for ffmpeg to finish the file
        os.replace(part, path)
    except BaseException as exc:
        said = ""
        if writer is not None:
            said = _abort_writer(writer)  # kills ffmpeg: a blocked encoder thread fails and ends
        if thread is not None:
            try:
                pending.put_nowait(None)
            except queue.Full:
                pass
            thread.join(timeout=5.0)
        part.unlink(missing_ok=True)
        if isinstance(exc, _EncoderError) and said:
            raise _EncoderError(f"{exc}; {ffmpeg_exe()} said: {said}") from exc
        raise
    finally:
        frames.close()
    return path
