"""The video's time grids and cameras, numpy only: frame and trail times, picking the record's
samples for them (whole or one sample at a time), and the ``"track"`` and ``"top"`` camera
planners, which decide each frame's look-at point and distance as the frames come.

Geometry: the ground is z = 0, the cameras look along +y (azimuth 90 deg), so +x is to the
right and +y up in the image. Lengths in metres, times in seconds, angles in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["CAMERAS", "frame_times", "trail_times", "nearest", "Picker", "frame_centre",
           "fit_distance", "CameraPath", "TrackPlanner", "TopPlanner", "planner", "camera_path"]

CAMERAS: tuple[str, ...] = ("track", "top")
"""The camera names :func:`~snake_mj.presentation.video.write_video` and
:class:`~snake_mj.presentation.video.VideoStream` accept."""

TRACK_ELEVATION_DEG = -70.0
"""Elevation of the ``"track"`` camera [deg] (-90 is straight down)."""
TOP_ELEVATION_DEG = -90.0
"""Elevation of the ``"top"`` camera [deg]: straight down."""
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
"""Time spacing of the centre-of-mass trail's points [s]."""
FOVY_DEG = 45.0
"""Vertical field of view of both cameras [deg]."""
AZIMUTH_DEG = 90.0
"""Azimuth of both cameras [deg]: looking along +y, so +x is right and +y up in the image."""


def check_camera(camera: str) -> None:
    """Raise ValueError unless ``camera`` is one of :data:`CAMERAS`."""
    if camera not in CAMERAS:
        raise ValueError(f"camera = {camera!r}: allowed values are {', '.join(map(repr, CAMERAS))}")


def elevation(camera: str) -> float:
    """The elevation [deg] of camera ``camera``."""
    check_camera(camera)
    return TRACK_ELEVATION_DEG if camera == "track" else TOP_ELEVATION_DEG


def lookahead_frames(fps: float) -> int:
    """Frames of look-ahead the ``"track"`` camera needs: 3 smoothing half-windows."""
    return 3 * int(round(TRACK_SMOOTH_S * fps))


# -- time grids and samples ------------------------------------------------------------------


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


def nearest(t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Indices (Q,) of the samples of sorted ``t`` (T,) nearest to ``tq`` (Q,) (ties: the
    earlier)."""
    if len(t) == 1:
        return np.zeros(len(tq), dtype=int)
    i = np.clip(np.searchsorted(t, tq), 1, len(t) - 1)
    return np.where((tq - t[i - 1]) <= (t[i] - tq), i - 1, i)


class Picker:
    """:func:`nearest` for samples that come one at a time, for the grid of times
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


def frame_centre(cm: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """The formation centre (2,) of one frame: the mean finite centre of mass of (R, 2)
    ``cm``, else the mean finite link position of (R, N, 3) ``poses``."""
    c = _finite_mean(np.asarray(cm, float).reshape(-1, 2))
    if c is None:
        c = _finite_mean(np.asarray(poses, float)[..., :2].reshape(-1, 2))
    if c is None:
        raise ValueError("the record has frames with no finite robot position")
    return c


# -- view geometry -----------------------------------------------------------------------------


def fit_distance(dx: np.ndarray, dy: np.ndarray, elevation_deg: float, fovy_deg: float,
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


def box_corners(x: np.ndarray, y: np.ndarray, cx, cy, margin: float):
    """Corner offsets (..., 4) from (cx, cy) of the margin-inflated bounding box of the
    points (..., P), each half-extent at least :data:`MIN_HALF_VIEW`. The box is convex and
    the fit constraints of :func:`fit_distance` are convex, so its corners suffice."""
    x0 = np.minimum(np.nanmin(x, -1) - cx - margin, -MIN_HALF_VIEW)
    x1 = np.maximum(np.nanmax(x, -1) - cx + margin, MIN_HALF_VIEW)
    y0 = np.minimum(np.nanmin(y, -1) - cy - margin, -MIN_HALF_VIEW)
    y1 = np.maximum(np.nanmax(y, -1) - cy + margin, MIN_HALF_VIEW)
    return np.stack([x0, x1, x0, x1], -1), np.stack([y0, y0, y1, y1], -1)


def closest_distance(elevation_deg: float, aspect: float) -> float:
    """The closest a moving camera comes [m]: the distance that frames the
    +-:data:`MIN_HALF_VIEW` box."""
    dx, dy = box_corners(np.zeros(1), np.zeros(1), 0.0, 0.0, 0.0)
    return float(fit_distance(dx, dy, elevation_deg, FOVY_DEG, aspect))


def view_rays(elevation_deg: float, azimuth_deg: float, fovy_deg: float, aspect: float):
    """The camera's forward vector (3,) and its 4 corner rays (4, 3)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    fwd = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    right = np.cross(fwd, up)
    th = math.tan(math.radians(fovy_deg) / 2)
    rays = np.array([fwd + v * th * up + h * th * aspect * right
                     for v in (-1, 1) for h in (-1, 1)])
    return fwd, rays


def footprint(fwd: np.ndarray, rays: np.ndarray, lookat: np.ndarray, distance: np.ndarray):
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
    azimuth: float = AZIMUTH_DEG

    def footprint(self, fovy_deg: float, aspect: float) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the ground seen over all frames."""
        fwd, rays = view_rays(self.elevation, self.azimuth, fovy_deg, aspect)
        return footprint(fwd, rays, np.asarray(self.lookat, float),
                         np.asarray(self.distance, float))


# -- planners ----------------------------------------------------------------------------------


class Smooth:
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


class TrackPlanner:
    """The ``"track"`` camera, frame by frame: push each frame's link poses (R, N, 3) and
    centre (2,), take the frames whose camera is decided (:func:`lookahead_frames` later, or
    at the end)."""

    elevation = TRACK_ELEVATION_DEG

    def __init__(self, fps: float, aspect: float, fovy_deg: float = FOVY_DEG):
        h = int(round(TRACK_SMOOTH_S * fps))
        self.aspect, self.fovy = aspect, fovy_deg
        self.poses: list[np.ndarray] = []
        self.cx = Smooth(h, "mean")        # smoothed look-at
        self.cy = Smooth(h, "mean")
        self.need = Smooth(h, "max")       # moving max of the distance each frame needs
        self.dist = Smooth(h, "mean")      # its moving mean: the distance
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
            dx, dy = box_corners(p[..., 0].ravel(), p[..., 1].ravel(), cx.y[j], cy.y[j],
                                 TRACK_MARGIN)
            need.x.append(float(fit_distance(dx, dy, self.elevation, self.fovy, self.aspect)))
        need.ended = cx.complete
        need.advance()
        dist.x.extend(need.y[len(dist.x):])
        dist.ended = need.complete
        dist.advance()
        out = [(k, np.array([cx.y[k], cy.y[k], 0.0]), dist.y[k])
               for k in range(self.done, len(dist.y))]
        self.done = len(dist.y)
        return out


class TopPlanner:
    """The ``"top"`` camera: one view over the whole run, decided at the end (same interface
    as :class:`TrackPlanner`)."""

    elevation = TOP_ELEVATION_DEG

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
        dx, dy = box_corners(xa, ya, c[0], c[1], TOP_MARGIN)
        d = float(fit_distance(dx, dy, self.elevation, self.fovy, self.aspect))
        lookat = np.array([c[0], c[1], 0.0])
        out = [(k, lookat, d) for k in range(self.done, len(self.poses))]
        self.done = len(self.poses)
        return out


def planner(camera: str, fps: float, aspect: float,
            fovy_deg: float = FOVY_DEG) -> TrackPlanner | TopPlanner:
    """A planner for camera ``camera`` at ``fps`` frames per second and image ``aspect``
    (width / height)."""
    check_camera(camera)
    return (TrackPlanner if camera == "track" else TopPlanner)(fps, aspect, fovy_deg)


def camera_path(camera: str, poses: np.ndarray, centres: np.ndarray, fps: float, *,
                aspect: float, fovy_deg: float = FOVY_DEG) -> CameraPath:
    """Camera ``camera`` over all the frames of a run, from their link poses (K, R, N, 3)
    and formation centres (K, 2) [m]."""
    plan = planner(camera, fps, aspect, fovy_deg)
    for p, c in zip(poses, centres):
        plan.push(p, c)
    plan.end()
    plans = plan.ready()
    return CameraPath(np.array([p[1] for p in plans]).reshape(-1, 3),
                      np.array([p[2] for p in plans], float), plan.elevation)
