"""Offscreen MP4 of a run: rendered from its record after the run (:func:`write_video`), or
while the run goes, in a worker process fed with the link poses (:class:`VideoStream`).

Both build the same visual-only MuJoCo scene from the run's scenario with ``MjSpec`` and pose
it from the link poses (:func:`snake_mj.core.kinematics.link_poses`: true link poses on MuJoCo
runs, links reconstructed from the simplified coordinates otherwise), with the same frames,
cameras and encoder, so a streamed video and one rendered afterwards from the record are the
same frames. :func:`write_video` re-renders a saved ``timeseries.npz`` at any size, rate or
camera.

Scene
  A checkered floor (1 m squares centred on whole metres), each robot's N links as capsules
  (radius ``mujoco.link_radius``, at least :data:`MIN_RADIUS_PX` pixels at the frame's camera
  distance so that a zoomed-out view still shows them; end to end over ``robot.link_length``)
  in the robot's colour (the palette of the figures and the rerun recording: robot 1 blue,
  2 orange, 3 green, ...) with the head, link N, in a darker shade; each robot's path
  y = y_j as a pale stripe of its colour; and, with ``trail=True``, each robot's
  centre-of-mass trail up to the frame's time (one segment per :data:`TRAIL_DT`). Nothing
  collides (``contype = conaffinity = 0``) and nothing is stepped: the links, the floor, the
  stripes and the light are mocap bodies whose poses are written each frame, the trails are
  meshes whose vertices are rewritten (and re-uploaded) as they grow, followed by one
  ``mj_kinematics``.

  Every frame is posed from what is known at its time plus the camera's look-ahead, never
  from the whole run, which is what lets a worker render during the run: the floor is a
  square patch under the view, snapped to a 2 m grid (the checker stays in place), the
  smallest of :data:`FLOOR_LEVELS` that covers the frame's view (the ``"top"`` camera's one
  view gets a patch of its own size); the drawn widths of links, stripes and trails follow
  the frame's camera distance (in pixels they stay the same); the clipping planes follow it too.

Frames
  One frame per ``1/fps`` of simulated time: t_k = k / fps for k = 0 .. floor(t_end fps), i.e.
  ``floor(t_end * fps) + 1`` frames (the first at t = 0, the last at or just before the end of
  the run), each showing the record sample nearest to t_k (:func:`frame_times`; ties go to
  the earlier sample).

Cameras (``camera=``, one of :data:`CAMERAS`)
  ``"track"``: looks at the formation centre (mean centre of mass), 70 degrees down, zoomed so
  that every link plus a 0.4 m margin is in view; centre and distance are smoothed over +-1 s
  (the distance as a moving mean of a moving maximum, so smoothing never crops a robot): a
  frame's camera depends on the frames up to 3 s later (centre +-1 s, the maximum of the
  needed distance over +-1 s around each of those, their mean over +-1 s).
  ``"top"``: fixed, straight down, covering the whole run's extent (so it is known only at
  the end of the run). Both show +x to the right and +y up.

Streaming (:class:`VideoStream`)
  The simulation loop hands every recorded sample to the stream (``simulate(...,
  observers=[stream])``); the stream picks the samples the frames and the trail need (the
  nearest one to each frame time, as above) and sends their link poses and centres of mass
  (about 1 KB per frame) to a worker process, which draws every frame once the 3 s of
  look-ahead of the ``"track"`` camera are in and encodes it. ``close()`` after a completed
  run sends the end, waits for the worker to draw the rest and finish the file, and renames
  ``<stem>.part.mp4`` to the target; ``abort()`` (or leaving the ``with`` block by an
  exception) stops the worker and its ffmpeg and removes the partial file. With the
  ``"top"`` camera nothing can be drawn before the end (the view covers the whole run), so
  the worker draws everything at ``close()``.

  Sending never blocks the run (what the pipe does not take is kept and sent with the next
  message; the worker drains the pipe between frames). Drawing and encoding a frame costs
  more CPU than simulating it, so on a machine with fewer free cores than the three busy
  processes the worker falls behind; by default the run then waits for it once it is more
  than ``max_lag`` (1 s of simulated time) behind the look-ahead it needs, which keeps both
  cores busy to the end instead of leaving a long backlog for one core after the run
  (``max_lag=None``: never wait, e.g. when other work follows the run that the backlog can
  overlap, as the CLI's recording and figures do).

  The worker is a fresh interpreter (``subprocess`` running ``sys.executable``, i.e. the
  "spawn" semantics): mujoco's OpenGL backend is picked when mujoco is first imported, and a
  process holding a GL context, EGL state or threads must not be forked. It is not a
  ``multiprocessing`` process because that re-imports the parent's ``__main__`` in the child,
  starts a resource-tracker helper process and cannot give the child its own environment or
  session; with ``subprocess`` the worker runs in its own session (a terminal's Ctrl-C reaches
  only the parent, which then stops the worker: on SIGTERM it kills and reaps its ffmpeg and
  removes the partial file; a worker stuck for 5 s is killed with its process group) with
  its own environment (``MUJOCO_GL`` as the parent's or chosen as above; ``LP_NUM_THREADS=0``
  unless set: llvmpipe rasterizes in the worker's own thread, which costs a tenth less CPU
  per frame than one rasterizer thread and a quarter less than two, CPU the simulation
  needs). Its messages come on its stdin, its progress and result go out on its stdout; a
  worker whose parent disappears (end of its stdin) stops the same way.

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
  that are missing. A ``MUJOCO_GL`` set by the user is never changed. The streaming worker
  gets the parent's ``MUJOCO_GL``, or the same choice made for it.

Speed
  Software OpenGL (Mesa llvmpipe) is fill- and vertex-bound and pays per geom, so the scene
  avoids what costs: no multisampling, no floor texture (the light and the dark squares are
  two flat meshes), capsules tessellated for their size on screen, one trail mesh per robot,
  shadows and reflections off (``shadows=True`` / ``reflections=True`` turn them on;
  reflections use a textured reflective floor and are several times slower). Frames are read
  as BGR (ffmpeg's fast path to yuv420p); drawing and encoding (ffmpeg, fed by a thread,
  x264 on :data:`ENCODER_THREADS` thread) overlap. On a 2-core machine with llvmpipe a
  640x480 frame costs about 5 ms to draw and 3 ms to encode: the 1801 frames of a 60 s run
  at 30 fps take 10-12 s after the run with :func:`write_video`; streamed during the MuJoCo
  run (5.5-9 s alone, as the machine goes) they add 6.5-8 s (``experiments/bench_outputs.py``).

Encoding
  Frames are piped to an ffmpeg process as raw BGR (H.264, yuv420p, ``+faststart``).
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
        return ("mujoco was imported before snake_mj.presentation.video with MUJOCO_GL unset, so it "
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
import bisect  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import math  # noqa: E402
import pickle  # noqa: E402
import queue  # noqa: E402
import select  # noqa: E402
import signal  # noqa: E402
import struct  # noqa: E402
import subprocess  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections import deque  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from snake_mj.core.kinematics import chain_poses  # noqa: E402
from snake_mj.simulation.derived import link_poses  # noqa: E402
from snake_mj.simulation.record import RunRecord  # noqa: E402

__all__ = ["CAMERAS", "VideoScene", "VideoStream", "Offscreen", "frame_times", "trail_times",
           "render_frames", "write_video", "ffmpeg_exe", "part_path"]

CAMERAS: tuple[str, ...] = ("track", "top")
"""The camera names :func:`write_video` and :class:`VideoStream` accept."""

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
"""Half-window of the ``"track"`` camera's smoothing [s]; a frame's camera depends on the
frames up to 3 half-windows later."""
TOP_MARGIN = 0.5
"""Margin around the run's extent kept by the ``"top"`` camera [m]."""
MIN_HALF_VIEW = 1.0
"""Smallest half-extent of ground either camera frames [m]."""
TRAIL_DT = 0.5
"""Time spacing of the centre-of-mass trail's segments [s]."""
FLOOR_SQUARE = 1.0
"""Side of the floor's checker squares [m]."""
FLOOR_LEVELS: tuple[float, ...] = (4.0, 8.0, 16.0, 32.0, 64.0)
"""Half-sides [m] of the floor patches a moving camera picks from, frame by frame: the
smallest that covers the view (a view wider than the largest shows the background beyond)."""
FLOOR_PAD = 0.5
"""Floor kept beyond the edges of the view [m]."""
FOVY_DEG = 45.0
"""Vertical field of view of both cameras [deg]."""
MIN_RADIUS_PX = 2.0
"""Smallest drawn link radius [px] at the frame's camera distance; links are drawn at
``mujoco.link_radius`` unless that is thinner."""
ENCODER_THREADS = 1
"""x264 threads. One is the fastest per frame on a 2-core machine where the renderer (and,
streaming, the simulation) have the other core (``experiments/bench_outputs.py``)."""

_AZIMUTH = 90.0  # looking along +y: +x right, +y up in the image
_HEAD_SHADE = 0.55  # head colour = robot colour scaled by this
_FLOOR_LIGHT = (0.87, 0.87, 0.85)
_FLOOR_DARK = (0.76, 0.77, 0.76)
_TRAIL_Z = 0.003
_PATH_Z = 0.002


def _check_camera(camera: str) -> None:
    if camera not in CAMERAS:
        raise ValueError(f"camera = {camera!r}: allowed values are {', '.join(map(repr, CAMERAS))}")


# --------------------------------------------------------------------------------------------
# Frame and trail times; picking the samples (numpy only)
# --------------------------------------------------------------------------------------------


def frame_times(t_end: float, fps: float) -> np.ndarray:
    """Video frame times [s]: k / fps for k = 0 .. floor(t_end fps), i.e.
    ``floor(t_end * fps) + 1`` frames."""
    n = int(math.floor(t_end * fps + 1e-6)) + 1
    return np.arange(n) / fps


def trail_times(t_end: float) -> np.ndarray:
    """Times [s] of the trail's points: every :data:`TRAIL_DT` from 0, and ``t_end`` when it
    is not one of them. Segment s, from point s to point s + 1, is drawn from the time of
    point s + 1 on."""
    ts = np.arange(0.0, t_end + 1e-9, TRAIL_DT)
    if ts[-1] < t_end - 1e-9:
        ts = np.append(ts, t_end)
    return ts


def _nearest(t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Indices of the samples of sorted ``t`` nearest to ``tq`` (ties: the earlier)."""
    if len(t) == 1:
        return np.zeros(len(tq), dtype=int)
    i = np.clip(np.searchsorted(t, tq), 1, len(t) - 1)
    return np.where((tq - t[i - 1]) <= (t[i] - tq), i - 1, i)


class _Picker:
    """:func:`_nearest` for samples that come one at a time, for the grid of times
    ``time_of(0), time_of(1), ...``: grid time g is decided by the first sample at or after
    it, as the nearer of that sample and the one before (ties: the one before)."""

    __slots__ = ("time_of", "i", "next")

    def __init__(self, time_of: Callable[[int], float]):
        self.time_of = time_of
        self.i = 0
        self.next = time_of(0)

    def pick(self, t: float, prev_t: float, prev, cur, out: list) -> None:
        """Append (grid index, prev or cur) for every grid time decided by sample ``t``."""
        while self.next <= t:
            g = self.next
            out.append((self.i, prev if prev is not None and g - prev_t <= t - g else cur))
            self.i += 1
            self.next = self.time_of(self.i)


def _finite_mean(p: np.ndarray):
    ok = np.isfinite(p).all(-1)
    return p[ok].mean(0) if ok.any() else None


def _frame_centre(cm: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """The formation centre (2,) of one frame: the mean finite centre of mass of (R, 2)
    ``cm``, else the mean finite link position of (R, N, 3) ``poses``."""
    c = _finite_mean(np.asarray(cm, float).reshape(-1, 2))
    if c is None:
        c = _finite_mean(np.asarray(poses, float)[..., :2].reshape(-1, 2))
    if c is None:
        raise ValueError("the record has frames with no finite robot position")
    return c


# --------------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------------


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


def _view_rays(elevation: float, azimuth: float, fovy_deg: float, aspect: float):
    """The camera's forward vector (3,) and its 4 corner rays (4, 3)."""
    e, a = math.radians(elevation), math.radians(azimuth)
    fwd = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    right = np.cross(fwd, up)
    th = math.tan(math.radians(fovy_deg) / 2)
    rays = np.array([fwd + v * th * up + h * th * aspect * right
                     for v in (-1, 1) for h in (-1, 1)])
    return fwd, rays


def _footprint(fwd: np.ndarray, rays: np.ndarray, lookat: np.ndarray, distance: np.ndarray):
    """(xmin, xmax, ymin, ymax) [m] of the ground seen from look-at points (K, 3) at
    distances (K,); a ray at or above the horizon is cut at 10 view distances."""
    pos = lookat - distance[:, None] * fwd  # (K, 3)
    down = np.minimum(rays[:, 2], -1e-3)
    s = np.minimum(-pos[:, 2:3] / down[None, :], 10 * distance[:, None])  # (K, 4)
    hx = pos[:, :1] + s * rays[None, :, 0]
    hy = pos[:, 1:2] + s * rays[None, :, 1]
    return float(hx.min()), float(hx.max()), float(hy.min()), float(hy.max())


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
        fwd, rays = _view_rays(self.elevation, self.azimuth, fovy_deg, aspect)
        return _footprint(fwd, rays, np.asarray(self.lookat, float),
                          np.asarray(self.distance, float))


class _Smooth:
    """Centred moving mean or max over 2h + 1 values of a sequence of floats that grows
    (``x``), the window clipped to the sequence at both ends (the end values repeated).
    Output j (``y``) is made once x[j + h] is in, or the sequence has ended. Means are
    exactly rounded (``math.fsum``), so an output does not depend on when or how it is made:
    a streamed sequence and a whole one give the same outputs."""

    def __init__(self, h: int, op: str):
        self.h, self.op = h, op
        self.x: list[float] = []
        self.y: list[float] = []
        self.ended = False

    def advance(self) -> None:
        x, n, h = self.x, len(self.x), self.h
        for j in range(len(self.y), n if self.ended else n - h):
            lo, hi = j - h, j + h + 1
            win = x[lo:hi] if lo >= 0 and hi <= n else (
                [x[0]] * max(0, -lo) + x[max(lo, 0):min(hi, n)] + [x[-1]] * max(0, hi - n))
            self.y.append(math.fsum(win) / len(win) if self.op == "mean" else max(win))

    @property
    def complete(self) -> bool:
        return self.ended and len(self.y) == len(self.x)


class _TrackPlanner:
    """The ``"track"`` camera, frame by frame: push each frame's link poses and centre, take
    the frames whose camera is decided (3 smoothing half-windows later, or at the end)."""

    elevation = TRACK_ELEVATION_DEG

    def __init__(self, fps: float, aspect: float, fovy_deg: float = FOVY_DEG):
        h = int(round(TRACK_SMOOTH_S * fps))
        self.aspect, self.fovy = aspect, fovy_deg
        self.poses: list[np.ndarray] = []
        self.cx = _Smooth(h, "mean")        # smoothed look-at
        self.cy = _Smooth(h, "mean")
        self.need = _Smooth(h, "max")       # moving max of the distance each frame needs
        self.dist = _Smooth(h, "mean")      # its moving mean: the distance
        self.done = 0

    def push(self, poses: np.ndarray, centre: np.ndarray) -> None:
        self.poses.append(poses)
        self.cx.x.append(float(centre[0]))
        self.cy.x.append(float(centre[1]))

    def end(self) -> None:
        self.cx.ended = self.cy.ended = True

    def ready(self) -> list[tuple[int, np.ndarray, float]]:
        """The frames decided since the last call: (k, look-at (3,), distance)."""
        cx, cy, need, dist = self.cx, self.cy, self.need, self.dist
        cx.advance()
        cy.advance()
        for j in range(len(need.x), len(cx.y)):
            p = self.poses[j]
            dx, dy = _box_corners(p[..., 0].ravel(), p[..., 1].ravel(), cx.y[j], cy.y[j],
                                  TRACK_MARGIN)
            need.x.append(float(_fit_distance(dx, dy, self.elevation, self.fovy, self.aspect)))
        need.ended = cx.complete
        need.advance()
        dist.x.extend(need.y[len(dist.x):])
        dist.ended = need.complete
        dist.advance()
        out = [(k, np.array([cx.y[k], cy.y[k], 0.0]), dist.y[k])
               for k in range(self.done, len(dist.y))]
        self.done = len(dist.y)
        return out


class _TopPlanner:
    """The ``"top"`` camera: one view over the whole run, decided at the end."""

    elevation = -90.0

    def __init__(self, fps: float, aspect: float, fovy_deg: float = FOVY_DEG):
        self.aspect, self.fovy = aspect, fovy_deg
        self.poses: list[np.ndarray] = []
        self.ended = False
        self.done = 0

    def push(self, poses: np.ndarray, centre: np.ndarray) -> None:
        self.poses.append(poses)

    def end(self) -> None:
        self.ended = True

    def ready(self) -> list[tuple[int, np.ndarray, float]]:
        if not self.ended or self.done == len(self.poses):
            return []
        p = np.stack(self.poses)
        x, y = p[..., 0], p[..., 1]
        xa, ya = x[np.isfinite(x)], y[np.isfinite(y)]
        if not len(xa) or not len(ya):
            raise ValueError("the record has no finite link position")
        c = np.array([(xa.min() + xa.max()) / 2, (ya.min() + ya.max()) / 2])
        dx, dy = _box_corners(xa, ya, c[0], c[1], TOP_MARGIN)
        d = float(_fit_distance(dx, dy, self.elevation, self.fovy, self.aspect))
        lookat = np.array([c[0], c[1], 0.0])
        out = [(k, lookat, d) for k in range(self.done, len(self.poses))]
        self.done = len(self.poses)
        return out


def _planner(camera: str, fps: float, aspect: float, fovy_deg: float = FOVY_DEG):
    _check_camera(camera)
    return (_TrackPlanner if camera == "track" else _TopPlanner)(fps, aspect, fovy_deg)


def camera_path(name: str, poses: np.ndarray, centres: np.ndarray, fps: float, *,
                aspect: float, fovy_deg: float = FOVY_DEG) -> CameraPath:
    """Camera ``name`` over frames with link poses ``poses`` (K, R, N, 3) and formation
    centres ``centres`` (K, 2) [m]."""
    planner = _planner(name, fps, aspect, fovy_deg)
    for p, c in zip(poses, centres):
        planner.push(p, c)
    planner.end()
    plans = planner.ready()
    return CameraPath(np.array([p[1] for p in plans]).reshape(-1, 3),
                      np.array([p[2] for p in plans], float), planner.elevation)


def _floor_patch(fwd, rays, lookat, distance) -> tuple[float, float, float, tuple]:
    """Where the floor patch goes for one view: (centre x, centre y, half-side it needs,
    the view's footprint). The centre is the footprint's, snapped to a 2-square grid so that
    the checker stays in place."""
    fp = _footprint(fwd, rays, np.asarray(lookat, float)[None], np.array([float(distance)]))
    x0, x1, y0, y1 = fp
    grid = 2 * FLOOR_SQUARE
    cx = grid * round((x0 + x1) / 2 / grid)
    cy = grid * round((y0 + y1) / 2 / grid)
    need = max(cx - x0, x1 - cx, cy - y0, y1 - cy) + FLOOR_PAD
    return cx, cy, need, fp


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


def _ribbon_quads(a: np.ndarray, b: np.ndarray, half_width: float) -> np.ndarray:
    """Corners (S, 4, 2) of flat quads along the segments a -> b (S, 2), ``half_width``
    either side and extended by it past both ends (no gaps at the joints), counter-clockwise
    seen from above."""
    v = b - a
    length = np.hypot(v[:, 0], v[:, 1])
    u = v / np.where(length > 0, length, 1.0)[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], -1) * half_width
    a, b = a - u * half_width, b + u * half_width
    return np.stack([a - n, b - n, b + n, a + n], 1)


def _add_flat_mesh(spec: mujoco.MjSpec, name: str, v: np.ndarray, f: np.ndarray) -> None:
    """A mesh of upward-facing triangles at z = 0, plus one vertex 1 cm below used by no
    face (the compiler's convex hull needs a volume)."""
    v = np.concatenate([v, [[v[0, 0], v[0, 1], -0.01]]])
    mesh = spec.add_mesh(name=name)
    mesh.uservert = v.ravel().tolist()
    mesh.userface = np.asarray(f).ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL


class _TrailPoints:
    """The trail's points as they come: times (increasing) and centres of mass (R, 2)."""

    def __init__(self):
        self.t: list[float] = []
        self.p: list[np.ndarray] = []

    def add(self, t: float, p: np.ndarray) -> None:
        self.t.append(float(t))
        self.p.append(np.asarray(p, float))


class SceneModel:
    """The visual-only MuJoCo model of a scenario's robots and its per-frame posing.

    Built from the scenario and the video settings only (nothing of the run but its planned
    end ``t_end``, which sizes the trail meshes, and, for a fixed camera, its one ``view``),
    so a streaming worker builds it before the run's end; :meth:`apply` poses one frame from
    that frame's link poses, camera and the trail points so far.

    Args:
      scenario: the run's scenario (robots, links, paths).
      width, height, camera, trail, reflections: as in :func:`write_video`.
      t_end: the run's end [s] (trail capacity: segments past it are not drawn).
      view: (look-at, distance) of a fixed camera; None for a moving one.
      levels: the floor patches' half-sides for a moving camera (default
        :data:`FLOOR_LEVELS`; a prefix of it gives the same frames where no larger is needed).
      show_robots: draw the snakes (False gives the empty scene, for comparisons).
    """

    def __init__(self, scenario, *, width: int, height: int, camera: str, t_end: float,
                 trail: bool = True, reflections: bool = False, show_robots: bool = True,
                 view: tuple[np.ndarray, float] | None = None,
                 levels: tuple[float, ...] = FLOOR_LEVELS):
        _check_camera(camera)
        sc = scenario
        self.width, self.height = int(width), int(height)
        self.aspect = self.width / self.height
        self.n_robots, self.n_links = sc.n_robots, sc.robot.n_links
        self.elevation = _TrackPlanner.elevation if camera == "track" else _TopPlanner.elevation
        self._fwd, self._rays = _view_rays(self.elevation, _AZIMUTH, FOVY_DEG, self.aspect)
        self._tan_half = math.tan(math.radians(FOVY_DEG) / 2)
        self.l_link, self.r_link = sc.robot.link_length, sc.mujoco.link_radius
        self.reflections = bool(reflections)
        if view is not None:
            d_low = float(view[1])
            levels = (_floor_patch(self._fwd, self._rays, view[0], view[1])[2],)
        else:
            # the closest a moving camera comes: the +-MIN_HALF_VIEW box
            dx, dy = _box_corners(np.zeros(1), np.zeros(1), 0.0, 0.0, 0.0)
            d_low = float(_fit_distance(dx, dy, self.elevation, FOVY_DEG, self.aspect))
        self.levels = tuple(float(h) for h in levels)
        self.n_trail = max(len(trail_times(float(t_end))) - 1, 1) if trail else 0
        self.model = self._build(sc, d_low, show_robots)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)  # lights, static geoms (the trails' frames)
        self._trail_frames = [(self.data.geom_xpos[g].copy(),
                               self.data.geom_xmat[g].reshape(3, 3).copy())
                              for g in self._trail_geoms]
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation = self.elevation
        self.cam.azimuth = _AZIMUTH
        self._level = None
        self._link_r = None
        self._trail_key = None
        self.dirty_meshes: list[int] = []
        """Meshes whose vertices changed since the last render (to upload)."""

    # -- model -----------------------------------------------------------------------------------

    def _build(self, sc, d_low: float, show_robots: bool) -> mujoco.MjModel:
        spec = mujoco.MjSpec()
        spec.modelname = "snake_mj_video"
        vis = spec.visual
        vis.global_.offwidth = max(self.width, 640)
        vis.global_.offheight = max(self.height, 480)
        vis.global_.fovy = FOVY_DEG
        # llvmpipe is vertex- and fill-bound: no multisampling (its resolve alone costs more
        # than the scene), capsules tessellated just enough for their size on screen at the
        # closest the camera comes, box faces and planes as single quads
        q = vis.quality
        q.offsamples, q.numquads = 0, 1
        mpp_near = 2 * d_low * self._tan_half / self.height
        r_px = self._link_radius(mpp_near) / mpp_near  # largest link radius on screen [px]
        q.numslices, q.numstacks = (8, 2) if r_px < 6 else (12, 4) if r_px < 12 else (16, 6)
        vis.headlight.ambient = [0.32, 0.32, 0.32]
        vis.headlight.diffuse = [0.36, 0.36, 0.36]
        vis.headlight.specular = [0.05, 0.05, 0.05]
        # near clipping plane at 0.01 extents; the extent and the far plane follow the camera
        # distance frame by frame (apply)
        spec.stat.extent = max(0.5, d_low / 2)
        vis.map.znear = 0.01

        wb = spec.worldbody
        sun = wb.add_body(name="sun", mocap=True, pos=[0.0, 0.0, 20.0])
        light = sun.add_light(name="sun", pos=[0.0, 0.0, 0.0], dir=[0.25, 0.4, -1.0])
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.diffuse = [0.4, 0.4, 0.4]
        light.ambient = [0.0, 0.0, 0.0]
        light.specular = [0.15, 0.15, 0.15]
        light.castshadow = True  # drawn only when the scene's shadow flag is on

        spec.add_material(name="flat", specular=0.0, shininess=0.0, reflectance=0.0)
        spec.add_material(name="body", specular=0.35, shininess=0.4, reflectance=0.0)
        free = dict(contype=0, conaffinity=0)

        # floor: square patches centred on the floor body (moved under the view each frame,
        # on a 2 m grid), one of them shown
        floor = wb.add_body(name="floor", mocap=True, pos=[0.0, 0.0, 0.0])
        level_geoms = []
        if self.reflections:
            tex = spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                   builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64,
                                   height=64, rgb1=list(_FLOOR_LIGHT), rgb2=list(_FLOOR_DARK))
            mat = spec.add_material(name="floor", texrepeat=[1 / FLOOR_SQUARE] * 2,
                                    texuniform=True, reflectance=0.15, specular=0.0,
                                    shininess=0.0)
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
            # one plane, resized to the patch each frame; the texture's square edges lie
            # half a square from the plane's centre, which sits on the grid
            h = self.levels[0]
            floor.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[h, h, 1.0],
                           material="floor", rgba=[1, 1, 1, 1], **free)
            level_geoms.append(["floor"])
        else:
            # the light and the dark squares as two meshes per patch (no texture sampling, no
            # full-screen plane under them: two draw calls and one layer of pixels); the light
            # squares are grown by 5 mm under the dark ones so that no crack shows
            for i, h in enumerate(self.levels):
                names = []
                for name, parity, grow, z, col in (("floor", 0, 0.005, 0.0, _FLOOR_LIGHT),
                                                   ("checker", 1, 0.0, 0.001, _FLOOR_DARK)):
                    v, f = _checker_squares(-h, h, -h, h, FLOOR_SQUARE, parity, grow)
                    _add_flat_mesh(spec, f"{name}{i}", v, f)
                    floor.add_geom(name=f"{name}{i}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                   meshname=f"{name}{i}", pos=[0.0, 0.0, z], material="flat",
                                   rgba=[*col, 0.0], **free)
                    names.append(f"{name}{i}")
                level_geoms.append(names)

        # paths y = y_j: pale stripes across the floor patch
        path_bodies = []
        for j, rb in enumerate(sc.formation.robots):
            col = np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)])
            pale = col + (1 - col) * 0.35
            body = wb.add_body(name=f"path{rb.id}", mocap=True, pos=[0.0, rb.y_path, _PATH_Z])
            body.add_geom(name=f"path{rb.id}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[1.0, 0.01, 0.0003], material="flat", rgba=[*pale, 1.0], **free)
            path_bodies.append(body.name)
        self._path_y = np.array([rb.y_path for rb in sc.formation.robots], float)

        # centre-of-mass trails: one mesh per robot, one quad per segment; the vertices of the
        # segments not drawn yet are collapsed onto one point, the others rewritten when the
        # trail grows (or the camera zooms: the width is in pixels) and re-uploaded
        trail_names = []
        for j in range(self.n_robots if self.n_trail else 0):
            col = [*(np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)]) * 0.85), 1.0]
            s = np.arange(self.n_trail, dtype=float)[:, None]
            quads = np.stack([np.concatenate([2 * s + dx, 0 * s + dy], -1)
                              for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))], 1)  # (S, 4, 2)
            v = np.concatenate([quads.reshape(-1, 2), np.zeros((4 * self.n_trail, 1))], -1)
            base = 4 * np.arange(self.n_trail)[:, None]
            f = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=0)
            name = f"trail{j + 1}"
            _add_flat_mesh(spec, name, v, f)
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                        pos=[0.0, 0.0, 0.0], material="flat", rgba=col, **free)
            trail_names.append(name)

        # links: mocap bodies, each holding a capsule along the body's x axis
        link_names = []
        for j in range(self.n_robots):
            col = np.array(ROBOT_COLORS[j % len(ROBOT_COLORS)])
            for i in range(self.n_links):
                body = wb.add_body(name=f"r{j + 1}_link{i + 1}", mocap=True, pos=[0, 0, -1.0])
                shade = col * _HEAD_SHADE if i == self.n_links - 1 else col
                body.add_geom(name=f"r{j + 1}_link{i + 1}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              size=[self.r_link, self.l_link / 4, 0.0],
                              quat=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0], material="body",
                              rgba=[*shade, 1.0 if show_robots else 0.0], **free)
                link_names.append(body.name)
        model = spec.compile()

        def ids(kind, names):
            return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=int)

        geom, body, mesh = (mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY,
                            mujoco.mjtObj.mjOBJ_MESH)
        self._level_geoms = [ids(geom, names) for names in level_geoms]
        self._floor_mocap = int(model.body_mocapid[ids(body, ["floor"])[0]])
        self._sun_mocap = int(model.body_mocapid[ids(body, ["sun"])[0]])
        self._path_geoms = ids(geom, path_bodies)
        self._path_mocap = model.body_mocapid[ids(body, path_bodies)]
        self._trail_geoms = ids(geom, trail_names)
        self._trail_meshes = ids(mesh, trail_names)
        for m_id in self._trail_meshes:
            if model.mesh_vertnum[m_id] != 4 * self.n_trail + 1:
                raise AssertionError("the trail mesh's vertices were changed by the compiler")
        self._link_geoms = ids(geom, link_names)
        self._link_mocap = model.body_mocapid[ids(body, link_names)]
        return model

    def _link_radius(self, mpp: float) -> float:
        """Drawn link radius [m]: at least MIN_RADIUS_PX pixels, at most 0.45 link lengths."""
        return min(max(self.r_link, MIN_RADIUS_PX * mpp), 0.45 * self.l_link)

    # -- per frame -------------------------------------------------------------------------------

    def apply(self, t: float, poses: np.ndarray, lookat: np.ndarray, distance: float,
              trail: _TrailPoints | None) -> mujoco.MjvCamera:
        """Pose the model for the frame at time ``t`` [s] with link poses ``poses`` (R, N, 3),
        camera look-at (3,) and distance [m], and the trail points in ``trail`` (those after
        ``t`` are ignored); return the camera. Meshes to upload are in :attr:`dirty_meshes`."""
        m, d = self.model, self.data
        distance = float(distance)
        mpp = 2 * distance * self._tan_half / self.height  # metres per pixel at the look-at

        # links
        r = self._link_radius(mpp)
        if r != self._link_r:
            m.geom_size[self._link_geoms, 0] = r
            m.geom_size[self._link_geoms, 1] = max(self.l_link / 2 - r, 1e-4)
            self._link_r = r
        p = np.asarray(poses, float).reshape(-1, 3)
        ok = np.isfinite(p).all(-1)
        pos = np.empty((len(p), 3))
        pos[:, 0] = np.where(ok, p[:, 0], 0.0)
        pos[:, 1] = np.where(ok, p[:, 1], 0.0)
        pos[:, 2] = np.where(ok, r, -1.0)  # a non-finite link is hidden under the floor
        d.mocap_pos[self._link_mocap] = pos
        d.mocap_quat[self._link_mocap] = _quat_z(np.where(ok, p[:, 2], 0.0))

        # floor patch, stripes, light, clipping planes
        cx, cy, need, (x0, x1, y0, y1) = _floor_patch(self._fwd, self._rays, lookat, distance)
        level = next((i for i, h in enumerate(self.levels) if h >= need), len(self.levels) - 1)
        half = self.levels[level]
        if self.reflections:
            m.geom_size[self._level_geoms[0], :2] = half
        elif level != self._level:
            for i, g in enumerate(self._level_geoms):
                m.geom_rgba[g, 3] = 1.0 if i == level else 0.0
            self._level = level
        d.mocap_pos[self._floor_mocap] = [cx, cy, 0.0]
        d.mocap_pos[self._sun_mocap] = [cx, cy, 20.0]
        d.mocap_pos[self._path_mocap, 0] = cx
        d.mocap_pos[self._path_mocap, 1] = self._path_y
        m.geom_size[self._path_geoms, 0] = half
        m.geom_size[self._path_geoms, 1] = max(0.01, 1.0 * mpp)
        m.stat.extent = max(0.5, distance / 2)
        m.vis.map.zfar = 4 * (distance + max(x1 - x0, y1 - y0)) / m.stat.extent

        if self.n_trail:
            self._pose_trail(t, trail, max(0.006, 0.6 * mpp))
        mujoco.mj_kinematics(m, d)
        self.cam.lookat[:] = lookat
        self.cam.distance = distance
        return self.cam

    def _pose_trail(self, t: float, trail: _TrailPoints | None, width: float) -> None:
        n_pts = bisect.bisect_right(trail.t, t + 1e-9) if trail is not None else 0
        n_seg = min(max(n_pts - 1, 0), self.n_trail)
        key = (n_seg, width)
        if key == self._trail_key:
            return
        self._trail_key = key
        pts = np.array(trail.p[:n_seg + 1]) if n_seg else np.zeros((0, self.n_robots, 2))
        for j, (g_pos, g_mat) in enumerate(self._trail_frames):
            m_id = self._trail_meshes[j]
            adr = self.model.mesh_vertadr[m_id]
            verts = self.model.mesh_vert[adr:adr + 4 * self.n_trail + 1]
            hidden = verts[-1].copy()  # the spare vertex below the floor: quads collapse onto it
            local = np.tile(hidden, (4 * self.n_trail, 1))
            if n_seg:
                a, b = pts[:-1, j], pts[1:, j]
                ok = (np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
                      & (np.hypot(*(b - a).T) > 1e-6))
                if ok.any():
                    q = _ribbon_quads(a[ok], b[ok], width).reshape(-1, 2)
                    world = np.concatenate([q, np.full((len(q), 1), _TRAIL_Z)], -1)
                    sel = np.repeat(np.nonzero(ok)[0] * 4, 4) + np.tile(np.arange(4), ok.sum())
                    local[sel] = (world - g_pos) @ g_mat
            verts[:-1] = local
            self.dirty_meshes.append(int(m_id))


class VideoScene:
    """The frames of a recorded run: their link poses, the camera path and the posed model.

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
        t = np.asarray(record.t, float)
        t_end = float(t[-1])
        self.times = frame_times(t_end, fps)
        idx = _nearest(t, self.times)
        self.poses = np.asarray(link_poses(record), float)[idx]  # (K, R, N, 3)
        cm = np.stack([np.asarray(record["px"], float), np.asarray(record["py"], float)], -1)
        planner = _planner(camera, fps, int(width) / int(height))
        for k, i in enumerate(idx):
            planner.push(self.poses[k], _frame_centre(cm[i], self.poses[k]))
        planner.end()
        plans = planner.ready()
        self.camera = CameraPath(np.array([p[1] for p in plans]),
                                 np.array([p[2] for p in plans], float), planner.elevation)
        self.trail = _TrailPoints()
        if trail:
            ts = trail_times(t_end)
            for tp, p in zip(ts, cm[_nearest(t, ts)]):
                self.trail.add(tp, p)
        view = levels = None
        fwd, rays = _view_rays(planner.elevation, _AZIMUTH, FOVY_DEG, int(width) / int(height))
        if camera == "top":
            view = (self.camera.lookat[0], float(self.camera.distance[0]))
        else:
            # the floor patches this run needs: a prefix of FLOOR_LEVELS (the same frames)
            need = max(_floor_patch(fwd, rays, a, dist)[2]
                       for a, dist in zip(self.camera.lookat, self.camera.distance))
            n = next((i for i, h in enumerate(FLOOR_LEVELS) if h >= need), len(FLOOR_LEVELS) - 1)
            levels = FLOOR_LEVELS[:n + 1]
        self.scene = SceneModel(record.scenario, width=width, height=height, camera=camera,
                                t_end=t_end, trail=trail, reflections=reflections,
                                show_robots=show_robots, view=view,
                                **({"levels": levels} if levels else {}))
        self.model, self.data = self.scene.model, self.scene.data

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def pose(self, k: int) -> mujoco.MjvCamera:
        """Pose the model at frame ``k``; return the camera for it."""
        return self.scene.apply(float(self.times[k]), self.poses[k], self.camera.lookat[k],
                                float(self.camera.distance[k]), self.trail)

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
        self._gl_read = None

    def draw(self, scene: "SceneModel", cam: mujoco.MjvCamera, *,
             bgr: bool = False) -> np.ndarray:
        """Upload the scene's changed meshes and render its posed frame (see :meth:`render`)."""
        for mesh_id in scene.dirty_meshes:
            mujoco.mjr_uploadMesh(self.model, self._con, mesh_id)
        scene.dirty_meshes.clear()
        if self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW]:
            # the shadow map covers what the extent says: it follows the camera distance
            self._con.shadowClip = self.model.stat.extent * self.model.vis.map.shadowclip
        return self.render(scene.data, cam, bgr=bgr)

    def render(self, data: mujoco.MjData, cam: mujoco.MjvCamera, *,
               bgr: bool = False) -> np.ndarray:
        """The frame (height, width, 3) uint8, RGB (``bgr``: BGR, what the encoder takes),
        top row first; a view valid until the next call."""
        mujoco.mjv_updateScene(self.model, data, self.option, None, cam,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self._con)
        if bgr and self._read_bgr():
            return self._buf[::-1]
        mujoco.mjr_readPixels(self._buf, None, self.rect, self._con)
        return self._buf[::-1, :, ::-1] if bgr else self._buf[::-1]

    def _read_bgr(self) -> bool:
        """Read the offscreen buffer as BGR into the frame buffer with glReadPixels (where
        PyOpenGL drives the context: llvmpipe reads BGR as fast as RGB); False when not."""
        if self._gl_read is None:
            try:
                from OpenGL import GL

                def read(buf, w=self.rect.width, h=self.rect.height, fbo=self._con.offFBO):
                    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fbo)
                    GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
                    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
                    GL.glReadPixels(0, 0, w, h, GL.GL_BGR, GL.GL_UNSIGNED_BYTE, buf)

                read(self._buf)
                self._gl_read = read
            except Exception:  # noqa: BLE001 - no PyOpenGL, or it drives another context
                self._gl_read = False
            return bool(self._gl_read)
        if self._gl_read is False:
            return False
        self._gl_read(self._buf)
        return True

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
    return _frames(record, fps=fps, width=width, height=height, camera=camera,
                   shadows=shadows, reflections=reflections, trail=trail,
                   show_robots=show_robots, bgr=False)


def _frames(record: RunRecord, *, fps, width, height, camera, shadows, reflections, trail,
            show_robots=True, bgr=False) -> Iterator[np.ndarray]:
    scene = VideoScene(record, fps=fps, width=width, height=height, camera=camera, trail=trail,
                       reflections=reflections, show_robots=show_robots)
    with Offscreen(scene.model, width, height, shadows=shadows,
                   reflections=reflections) as off:
        for k in range(scene.n_frames):
            cam = scene.pose(k)
            yield off.draw(scene.scene, cam, bgr=bgr)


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


def _discard(enc: "_Encoder | None", part: Path, exc: BaseException) -> None:
    """After a failed encode: stop ffmpeg, remove the partial file, and when ffmpeg itself
    failed raise the error with what it said (otherwise the caller re-raises ``exc``)."""
    said = enc.abort() if enc is not None else ""
    part.unlink(missing_ok=True)
    if isinstance(exc, _EncoderError) and said:
        raise _EncoderError(f"{exc}; {enc.ffmpeg} said: {said}") from exc


class _EncoderError(RuntimeError):
    """ffmpeg stopped taking frames."""


_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux)


class _Encoder:
    """H.264 encoding of frames into ``part`` by an ffmpeg process, fed from a thread.

    Frames are (height, width, 3) uint8 in **BGR** order, top row first: ffmpeg converts
    ``bgr24`` to yuv420p on its fast unscaled path (a third cheaper than from ``rgb24``).
    ``start`` launches ffmpeg, ``put`` queues a frame (it must not change afterwards; pipe
    writes release the GIL, so drawing and encoding overlap), ``finish`` waits for the file
    to be complete, ``abort`` kills ffmpeg (the partial file is the caller's to remove).
    ffmpeg's messages go to a temporary file (a pipe could fill and stall it) and end up in
    the error raised when it fails."""

    def __init__(self, part: Path, *, fps: float, width: int, height: int, crf: int,
                 preset: str, ffmpeg: str, container: str | None = None):
        self.part = part
        self.shape = (int(height), int(width), 3)
        self.ffmpeg = ffmpeg
        self.cmd = [ffmpeg, "-v", "error", "-f", "rawvideo", "-vcodec", "rawvideo",
                    "-pix_fmt", "bgr24", "-s", f"{int(width)}x{int(height)}", "-r", f"{fps}",
                    "-i", "-", "-an", "-vcodec", "h264", "-pix_fmt", "yuv420p",
                    "-crf", str(crf), "-preset", str(preset),
                    "-threads", str(ENCODER_THREADS), "-movflags", "+faststart"]
        if container:
            self.cmd += ["-f", container]
        self.cmd += ["-y", str(part)]
        self.proc = self.thread = self.log = None
        self.pending: queue.Queue = queue.Queue(maxsize=8)
        self.failure: list = []

    def start(self) -> "_Encoder":
        import tempfile

        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=self.log, close_fds=True,
                                     preexec_fn=_ffmpeg_child if threading.current_thread()
                                     is threading.main_thread() else None)
        try:  # fewer, larger pipe transfers (a frame is ~1 MB): less switching
            import fcntl
            fcntl.fcntl(self.proc.stdin.fileno(), _F_SETPIPE_SZ, 1 << 20)
        except (ImportError, OSError):
            pass
        self.thread = threading.Thread(target=self._pump, name="snake_mj-video-encoder",
                                       daemon=True)
        self.thread.start()
        return self

    def _pump(self) -> None:
        """Encoder thread: write queued frames to ffmpeg until the ``None`` sentinel."""
        stdin = self.proc.stdin
        try:
            while (frame := self.pending.get()) is not None:
                stdin.write(memoryview(frame).cast("B"))
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            self.failure.append(exc)

    def put(self, item) -> None:
        """Queue a frame (or the ``None`` sentinel); raise the encoder's error if it stopped."""
        if item is not None and (item.shape != self.shape or item.dtype != np.uint8
                                 or not item.flags.c_contiguous):
            raise ValueError(f"frame {item.shape} {item.dtype}: expected {self.shape} uint8, "
                             "C-contiguous")
        while True:
            if self.failure:
                raise _EncoderError(f"encoding failed: {self.failure[0]}") from self.failure[0]
            try:
                self.pending.put(item, timeout=0.1)
                return
            except queue.Full:
                if not self.thread.is_alive():
                    raise _EncoderError("encoding failed: the encoder thread stopped") from None

    def _said(self) -> str:
        try:
            self.log.seek(0)
            return self.log.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError, AttributeError):
            return ""

    def finish(self) -> None:
        """Wait for ffmpeg to write the whole file; raise if it failed."""
        self.put(None)
        self.thread.join()
        if self.failure:
            raise _EncoderError(f"encoding failed: {self.failure[0]}") from self.failure[0]
        try:
            self.proc.stdin.close()
        except BrokenPipeError as exc:
            raise _EncoderError(f"encoding failed: {exc}") from exc
        code = self.proc.wait()
        if code:
            said = self._said()
            raise _EncoderError(f"encoding failed: ffmpeg exited with code {code}"
                                + (f"; {self.ffmpeg} said: {said}" if said else ""))
        self.log.close()
        self.proc = None

    def abort(self) -> str:
        """Kill ffmpeg at once (no finalising of a partial file; a blocked encoder thread
        then fails and ends) and reap it; return what it wrote to stderr (best effort)."""
        said = ""
        if self.proc is not None:
            try:
                self.proc.kill()
                self.proc.wait()
            except OSError:
                pass
            said = self._said()
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            self.proc = None
        if self.thread is not None:
            try:
                self.pending.put_nowait(None)
            except queue.Full:
                pass
            self.thread.join(timeout=5.0)
        if self.log is not None:
            self.log.close()
        return said


def _check_target(path: str | Path) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: the directory {path.parent} does not exist")
    return path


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
    _check_camera(camera)
    _check_size(fps, width, height)
    path = _check_target(path)
    part = part_path(path)
    enc = _Encoder(part, fps=fps, width=width, height=height, crf=crf, preset=preset,
                   ffmpeg=ffmpeg_exe(), container=None if path.suffix else "mp4")
    _check_size(fps, width, height)
    frames = _frames(record, fps=fps, width=width, height=height, camera=camera,
                     shadows=shadows, reflections=reflections, trail=trail, bgr=True)
    n = len(frame_times(float(record.t[-1]), fps)) if len(record.t) else 0
    started = False
    try:
        # the scene and the GL context are made before ffmpeg starts: their errors leave no file
        first = np.ascontiguousarray(next(frames))
        enc.start()
        started = True
        enc.put(first)
        done = 1
        if progress is not None:
            progress(done, n)
        for frame in frames:
            enc.put(np.ascontiguousarray(frame))  # a copy: the buffer is reused
            done += 1
            if progress is not None:
                progress(done, n)
        enc.finish()
        os.replace(part, path)
    except BaseException as exc:
        _discard(enc if started else None, part, exc)
        raise
    finally:
        frames.close()
    return path


# --------------------------------------------------------------------------------------------
# Streaming: render while the run goes, in a worker process
# --------------------------------------------------------------------------------------------

_HEADER = struct.Struct("<Q")
_WORKER_CODE = "from snake_mj.presentation.video import _worker_main; _worker_main()"
_PARENT_ENV = "SNAKE_MJ_VIDEO_PARENT"
"""The worker's environment names its parent's PID: it stops when that process is gone."""


def _die_with_parent(sig: int) -> None:
    """Ask Linux to send ``sig`` to this process when its parent dies (prctl PR_SET_PDEATHSIG;
    elsewhere nothing: the worker still stops at the end of its input)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def _ffmpeg_child() -> None:
    """preexec_fn of the encoder: ffmpeg is killed with the process that started it."""
    _die_with_parent(signal.SIGKILL)


def _frame_msg(obj) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(data)) + data


class _Reader:
    """Length-prefixed pickles from a file descriptor, read as they come."""

    def __init__(self, fd: int):
        self.fd = fd
        self.buf = bytearray()
        self.eof = False

    def read(self, timeout: float | None = 0.0) -> list:
        """The messages complete after reading what the pipe holds; waits up to ``timeout``
        seconds (None: for ever) for the first bytes when it holds none."""
        wait = timeout
        while not self.eof:
            ready, _, _ = select.select([self.fd], [], [], wait)
            if not ready:
                break
            chunk = os.read(self.fd, 1 << 20)
            if not chunk:
                self.eof = True
            self.buf += chunk
            wait = 0.0
        out, off = [], 0
        while len(self.buf) - off >= _HEADER.size:
            (n,) = _HEADER.unpack_from(self.buf, off)
            if len(self.buf) - off - _HEADER.size < n:
                break
            start = off + _HEADER.size
            out.append(pickle.loads(self.buf[start:start + n]))
            off = start + n
        del self.buf[:off]
        return out


class VideoStream:
    """Render a run's MP4 while it runs, in a worker process; the same video as
    :func:`write_video` of the finished record.

    Hand it to the simulation as an observer and close it after a completed run::

        with VideoStream(scenario, "video.mp4") as video:
            record = simulate(scenario, plant="mujoco", observers=[video])
            video.close()  # waits for the last frames; the file is then complete

    (leaving the block normally closes it too; leaving it by an exception, e.g. a
    :class:`~snake_mj.simulation.runner.RunFailed`, aborts it). The worker starts on ``start()`` /
    ``__enter__``; each sample the run records is checked in well under a microsecond, and
    the samples that make frames (and trail points) are sent as small messages without
    blocking; the run waits only when the worker is too far behind (``max_lag``). The
    ``"track"`` camera lags the run by 3 s of simulated time; the frames of the last 3 s
    (all of them with ``"top"``) are drawn on ``close()``.

    Args:
      scenario: the scenario that will run (robots, links, paths; ``simulation.dt``).
      path: the output file; its directory must exist. Written as :func:`part_path` and
        renamed by ``close()``.
      fps, width, height, camera, shadows, reflections, trail, crf, preset: as in
        :func:`write_video`.
      duration: the run's simulated time [s] (default ``scenario.simulation.duration``):
        sizes the trail meshes, so the frames match :func:`write_video` of the record when
        it is the run's.
      max_lag: with the ``"track"`` camera, how far [s of simulated time] the worker may fall
        behind the run, beyond the 3 s of look-ahead it needs, before the run waits for it;
        None: never wait. On a machine with fewer cores than the run, the worker and ffmpeg
        need, the run would otherwise go ahead and leave the worker a long backlog to draw
        on one core after the run (while ffmpeg's core idles): pacing the run keeps every
        core busy to the end, which gives the shortest total time.
      nice: niceness added to the worker (and its ffmpeg), 0 for none.

    Raises: ValueError for an unknown camera or a bad size or frame rate and RuntimeError
    when there is no ffmpeg (at construction), FileNotFoundError for a missing directory
    (``start()``).
    ``close()`` raises what the worker raised (RuntimeError: no OpenGL context, ffmpeg
    failed; ValueError: no samples, no finite position) after removing the partial file.
    """

    def __init__(self, scenario, path: str | Path, *, fps: float = 30, width: int = 640,
                 height: int = 480, camera: str = "track", shadows: bool = False,
                 reflections: bool = False, trail: bool = True, crf: int = 23,
                 preset: str = "ultrafast", duration: float | None = None,
                 max_lag: float | None = 1.0, nice: int = 0):
        _check_camera(camera)
        _check_size(fps, width, height)
        self.path = Path(path)
        self.part = part_path(self.path)
        self.scenario = scenario
        self.fps = fps
        self.camera = camera
        self.trail = bool(trail)
        dt = scenario.simulation.dt
        duration = scenario.simulation.duration if duration is None else float(duration)
        self._init = {
            "scenario": scenario, "part": str(self.part), "fps": fps, "width": width,
            "height": height, "camera": camera, "shadows": bool(shadows),
            "reflections": bool(reflections), "trail": self.trail, "crf": crf,
            "preset": preset, "ffmpeg": ffmpeg_exe(), "t_end": int(round(duration / dt)) * dt,
            "container": None if self.path.suffix else "mp4",
        }
        self.nice = int(nice)
        # frames the worker may be behind before the run waits (the look-ahead it needs
        # plus max_lag); the "top" camera draws nothing before the end: never wait for it
        self._max_behind = (None if max_lag is None or camera != "track" else
                            3 * int(round(TRACK_SMOOTH_S * fps)) + 2
                            + int(math.ceil(float(max_lag) * fps)))
        self._init["progress"] = self._max_behind is not None
        self._drawn = 0           # frames the worker reported drawn
        self._early = None        # a reply that came before close() (a failed worker)
        self.waited_s = 0.0
        """Wall time the run spent waiting for the worker [s]."""
        self._link_length = scenario.robot.link_length
        from snake_mj.core.joint_map import JointMap
        self._joint_map = JointMap.from_scenario(scenario)
        self._proc: subprocess.Popen | None = None
        self._state = "new"
        self._out = bytearray()   # messages not yet taken by the pipe
        self._dead = False        # the worker stopped reading
        self._prev = None         # the last sample seen
        self._frames = _Picker(lambda k: k / fps)
        self._trail = _Picker(lambda s: s * TRAIL_DT) if self.trail else None
        self._next = 0.0          # the next grid time (frame or trail point) to decide
        self.frames_sent = 0
        """Frame messages sent so far (for tests and progress)."""
        self.stats: dict = {}
        """After ``close()``: the worker's timings [s, since ``start()``] and counts:
        ``init_s`` (its interpreter up), ``first_frame_s``, ``end_s`` (the run's end
        reached it; ``drawn_at_end`` frames were drawn then), ``drawn_s``, ``done_s`` (file
        complete), ``draw_s`` (posing and drawing frames), ``queue_wait_s`` (waiting for the
        encoder), ``cpu_s`` and ``ffmpeg_cpu_s`` (CPU time of the worker and of its ffmpeg)."""

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> "VideoStream":
        """Start the worker (a fresh interpreter: see the module's *Streaming*)."""
        if self._state != "new":
            raise RuntimeError(f"the video stream is {self._state}")
        _check_target(self.path)
        env = dict(os.environ)
        env.setdefault("LP_NUM_THREADS", "0")
        if "MUJOCO_GL" not in env:
            env["MUJOCO_GL"] = ("egl" if _egl_ok() else "osmesa" if _osmesa_present()
                                else "egl")
        root = str(Path(__file__).resolve().parents[2])  # the directory holding snake_mj
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env[_PARENT_ENV] = str(os.getpid())
        import tempfile

        self._log = tempfile.TemporaryFile()  # the worker's stderr: the tail goes in errors
        self._proc = subprocess.Popen([sys.executable, "-c", _WORKER_CODE], env=env,
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._log, start_new_session=True,
                                      close_fds=True)
        self._state = "running"
        if self.nice:
            try:
                os.setpriority(os.PRIO_PROCESS, self._proc.pid, self.nice)
            except OSError:
                pass
        self._fd = self._proc.stdin.fileno()
        os.set_blocking(self._fd, False)
        self._reader = _Reader(self._proc.stdout.fileno())
        self._send(("init", dict(self._init, spawned=time.time())))
        return self

    def __enter__(self) -> "VideoStream":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            if self._state == "running":
                self.close()
        else:
            self.abort()

    def __del__(self):
        if getattr(self, "_state", None) == "running":
            try:
                self.abort()
            except Exception:  # noqa: BLE001 - at interpreter exit, best effort
                pass

    @property
    def pid(self) -> int | None:
        """The worker's process id (also its process group's) while it runs."""
        return self._proc.pid if self._proc is not None else None

    # -- the observer ------------------------------------------------------------------------------

    def __call__(self, sample) -> None:
        """Observe one recorded sample (:class:`snake_mj.simulation.runner.Sample`)."""
        if sample.t < self._next:
            self._prev = sample
            return
        self._due(sample)

    def _due(self, sample) -> None:
        prev, t = self._prev, sample.t
        self._prev = sample
        if self._state != "running" or self._dead:
            self._next = math.inf
            return
        prev_t = prev.t if prev is not None else -math.inf
        frames, points, data = [], [], {}
        self._frames.pick(t, prev_t, prev, sample, frames)
        if self._trail is not None:
            self._trail.pick(t, prev_t, prev, sample, points)
        for k, s in frames:
            self._send(("f", k, *self._data(s, data)))
            self.frames_sent += 1
        for i, s in points:
            self._send(("t", i, i * TRAIL_DT, self._data(s, data)[1]))
        self._next = min(self._frames.next, self._trail.next if self._trail else math.inf)
        if frames and self._max_behind is not None:
            self._pace()

    def _pace(self) -> None:
        """Take the worker's progress reports; wait while it is too far behind."""
        wait, t0 = 0.0, None
        while not self._dead:
            if wait:
                self._flush(block=False)  # what the worker needs to go on may still be here
            for msg in self._reader.read(timeout=wait):
                if msg[0] == "p":
                    self._drawn = msg[1]
                else:  # the worker failed: close() says why
                    self._early, self._dead = msg, True
            if self._reader.eof or self.frames_sent - self._drawn <= self._max_behind:
                break
            if self._proc.poll() is not None:
                self._dead = True
                break
            if t0 is None:
                t0 = time.perf_counter()
            wait = 0.1
        if t0 is not None:
            self.waited_s += time.perf_counter() - t0

    def _data(self, sample, cache: dict):
        """(link poses (R, N, 3), centres of mass (R, 2)) of a sample."""
        got = cache.get(id(sample))
        if got is None:
            st = sample.state
            poses = sample.extra.get("link_pose")
            if poses is None:
                poses = chain_poses(st.theta, st.px, st.py, self._joint_map.to_q(st.phi),
                                    self._link_length)
            cm = np.stack([np.asarray(st.px, float), np.asarray(st.py, float)], -1)
            got = cache[id(sample)] = (np.asarray(poses, float), cm)
        return got

    # -- the pipe ----------------------------------------------------------------------------------

    def _send(self, obj) -> None:
        self._out += _frame_msg(obj)
        self._flush(block=False)

    def _flush(self, block: bool) -> None:
        """Write what the pipe takes; with ``block``, all of it (while the worker lives)."""
        while self._out and not self._dead:
            try:
                n = os.write(self._fd, self._out)
            except BlockingIOError:
                if not block:
                    return
                select.select([], [self._fd], [], 0.2)
                if self._proc.poll() is not None:
                    self._dead = True
                continue
            except (BrokenPipeError, OSError):
                self._dead = True  # the worker is gone: close() reports why
                break
            del self._out[:n]
        if self._dead:
            self._out.clear()

    # -- ending ------------------------------------------------------------------------------------

    def close(self) -> Path:
        """After a completed run: send the last frames, wait for the worker to draw and encode
        them, rename the file; return its path. Raises (after removing the partial file)
        what the worker raised."""
        if self._state == "closed":
            return self.path
        if self._state != "running":
            raise RuntimeError(f"the video stream is {self._state}")
        try:
            last = self._prev
            if last is None:
                raise ValueError("the record has no samples")
            if not self._dead:
                t_end = float(last.t)
                n = len(frame_times(t_end, self.fps))
                poses, cm = self._data(last, {})
                for k in range(self._frames.i, n):
                    self._send(("f", k, poses, cm))
                    self.frames_sent += 1
                if self._trail is not None:
                    ts = trail_times(t_end)
                    for i in range(self._trail.i, len(ts)):
                        self._send(("t", i, float(ts[i]), cm))
                self._send(("end", t_end, n))
                self._flush(block=True)
            self._proc.stdin.close()  # end of messages
            reply = self._reply()
            self._proc.wait()
            self._proc.stdout.close()
            if reply[0] != "done":
                kind, message = reply[1], reply[2]
                raise (ValueError if kind == "ValueError" else RuntimeError)(message)
            os.replace(self.part, self.path)
            self.stats = reply[2]
            self._state = "closed"
            self._log.close()
            return self.path
        except BaseException:
            self.abort()
            raise

    def _reply(self) -> tuple:
        while self._early is None:
            for msg in self._reader.read(timeout=0.5):
                if msg[0] != "p":
                    return msg
            if self._reader.eof or self._proc.poll() is not None:
                msgs = [m for m in self._reader.read(timeout=0.0) if m[0] != "p"]
                if msgs:
                    return msgs[0]
                return ("error", "RuntimeError",
                        f"the video worker exited with code {self._proc.wait()}: "
                        + (self._said() or "no message"))
        return self._early

    def _said(self) -> str:
        """The end of what the worker wrote to stderr."""
        try:
            self._log.seek(0)
            return self._log.read().decode("utf-8", "replace").strip()[-2000:]
        except (OSError, ValueError, AttributeError):
            return ""

    def abort(self) -> None:
        """Stop the worker and its ffmpeg now and remove the partial file (the target is left
        as it was). Safe to call at any time, more than once."""
        if self._state == "closed":
            return
        proc, self._state = self._proc, "aborted"
        self._dead = True
        self._out.clear()
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()  # the worker kills and reaps its ffmpeg, removes the file
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:  # stuck: its whole process group goes
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except (ProcessLookupError, PermissionError):
                        proc.kill()
                    proc.wait()
            for f in (proc.stdin, proc.stdout, getattr(self, "_log", None)):
                try:
                    if f is not None:
                        f.close()
                except OSError:
                    pass
        self.part.unlink(missing_ok=True)


# -- the worker ----------------------------------------------------------------------------------


class _Stop(BaseException):
    """The worker was told to stop (SIGTERM) or its parent went away."""


def _on_sigterm(signum, frame):
    raise _Stop("terminated")


def _worker_main() -> None:
    """Entry point of the :class:`VideoStream` worker: messages on stdin, one reply on
    stdout (anything else printing to stdout goes to stderr)."""
    reply_fd = os.dup(1)
    os.dup2(2, 1)
    signal.signal(signal.SIGTERM, _on_sigterm)
    _die_with_parent(signal.SIGTERM)            # the parent killed: clean up like terminate()
    parent = os.environ.get(_PARENT_ENV)
    if parent and os.getppid() != int(parent):  # it died before the line above
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides
    os.environ.setdefault("LP_NUM_THREADS", "0")
    reader = _Reader(0)
    try:
        msgs = []
        while not msgs and not reader.eof:
            msgs = reader.read(timeout=None)
        if not msgs or msgs[0][0] != "init":
            raise _Stop("no init message")
        stats = {"init_s": time.time() - msgs[0][1]["spawned"]}
        report = None
        if msgs[0][1].get("progress"):
            def report(done):
                os.write(reply_fd, _frame_msg(("p", done)))
        n = _stream(reader, msgs[0][1], msgs[1:], stats, report)
        reply = ("done", n, stats)
    except _Stop:
        return
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        reply = ("error", type(exc).__name__, str(exc) or type(exc).__name__)
    try:
        os.write(reply_fd, _frame_msg(reply))
    except OSError:
        pass


def _stream(reader: _Reader, cfg: dict, msgs: list, stats: dict, report=None) -> int:
    """Draw and encode the frames as their messages come; return the number of frames.
    ``stats`` gets timings [s] (since the parent started the worker) and counts."""
    t0 = cfg["spawned"]
    busy = queued = 0.0
    fps, width, height = cfg["fps"], cfg["width"], cfg["height"]
    part = Path(cfg["part"])
    planner = _planner(cfg["camera"], fps, width / height)
    trail = _TrailPoints()
    ready: deque = deque()
    scene = off = enc = None
    ended, n_frames, done = False, None, 0
    started = False
    try:
        while True:
            for msg in msgs:
                kind = msg[0]
                if kind == "f":
                    _, k, poses, cm = msg
                    if k != len(planner.poses):
                        raise RuntimeError(f"frame {k} came out of order")
                    planner.push(poses, _frame_centre(cm, poses))
                elif kind == "t":
                    trail.add(msg[2], msg[3])
                elif kind == "end":
                    ended, n_frames = True, msg[2]
                    planner.end()
                    stats.update(end_s=time.time() - t0, drawn_at_end=done)
            if reader.eof and not ended:
                raise _Stop("the parent stopped sending")
            ready.extend(planner.ready())
            # a frame needs the trail points up to its time (they come first but can lag)
            drawable = bool(ready) and (ended or not cfg["trail"] or (
                len(trail.t) * TRAIL_DT > ready[0][0] / fps + 1e-9))
            if drawable:
                k, lookat, distance = ready.popleft()
                t1 = time.time()
                if scene is None:
                    view = (lookat, distance) if cfg["camera"] == "top" else None
                    scene = SceneModel(cfg["scenario"], width=width, height=height,
                                       camera=cfg["camera"], t_end=cfg["t_end"],
                                       trail=cfg["trail"], reflections=cfg["reflections"],
                                       view=view)
                    off = Offscreen(scene.model, width, height, shadows=cfg["shadows"],
                                    reflections=cfg["reflections"])
                    enc = _Encoder(part, fps=fps, width=width, height=height, crf=cfg["crf"],
                                   preset=cfg["preset"], ffmpeg=cfg["ffmpeg"],
                                   container=cfg["container"])
                    started = True
                    enc.start()
                    stats["first_frame_s"] = time.time() - t0
                cam = scene.apply(k / fps, planner.poses[k], lookat, distance, trail)
                frame = np.ascontiguousarray(off.draw(scene, cam, bgr=True))
                t2 = time.time()
                enc.put(frame)
                done += 1
                t3 = time.time()
                busy += t2 - t1
                queued += t3 - t2
                if report is not None:
                    report(done)
                msgs = reader.read(timeout=0.0)
            elif ended and not ready:
                break
            else:
                msgs = reader.read(timeout=None)
        if done != n_frames:
            raise RuntimeError(f"{done} frames drawn of {n_frames}")
        if enc is None:
            raise ValueError("the record has no samples")
        stats["drawn_s"] = time.time() - t0
        enc.finish()
        stats.update(done_s=time.time() - t0, draw_s=busy, queue_wait_s=queued)
        try:
            import resource
            me = resource.getrusage(resource.RUSAGE_SELF)
            kids = resource.getrusage(resource.RUSAGE_CHILDREN)
            stats.update(cpu_s=me.ru_utime + me.ru_stime,
                         ffmpeg_cpu_s=kids.ru_utime + kids.ru_stime)
        except (ImportError, OSError):
            pass
        return done
    except BaseException as exc:
        _discard(enc if started else None, part, exc)
        raise
    finally:
        if off is not None:
            off.close()
