"""The :class:`~snake_mj.presentation.video.stream.VideoStream` worker process: it takes the
frames' link poses and the trail points from its stdin as the run goes
(:mod:`~snake_mj.presentation.video.protocol`), draws every frame once its camera is decided
and encodes it; it stops, killing its ffmpeg and removing the partial file, on SIGTERM or
when its parent goes away.

Run as ``python -c`` :data:`~snake_mj.presentation.video.protocol.WORKER_CODE` with
``MUJOCO_GL`` in its environment (the parent sees to it).
"""

from __future__ import annotations

import os
import resource
import signal
import time
from collections import deque
from pathlib import Path

from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.cameras import TRAIL_DT
from snake_mj.presentation.video.caption import Captioner
from snake_mj.core.lifetime import die_with_parent
from snake_mj.presentation.video.encode import Encoder, discard
from snake_mj.presentation.video.protocol import PARENT_ENV, Reader, message
from snake_mj.presentation.video.render import FrameRenderer
from snake_mj.presentation.video.scene import SceneModel, TrailPoints

__all__ = ["main"]


class _Stop(BaseException):
    """The worker was told to stop (SIGTERM) or its parent went away."""


def _on_sigterm(signum, frame):
    raise _Stop("terminated")


def main() -> None:
    """Entry point of the worker: messages on stdin, progress and one reply on stdout
    (anything else printing to stdout goes to stderr)."""
    reply_fd = os.dup(1)
    os.dup2(2, 1)
    signal.signal(signal.SIGTERM, _on_sigterm)
    parent = os.environ.get(PARENT_ENV)
    # the parent killed: clean up like terminate(); it died before we asked: stop now
    if not die_with_parent(signal.SIGTERM, int(parent) if parent else None):
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides
    os.environ.setdefault("LP_NUM_THREADS", "0")
    reader = Reader(0)
    try:
        msgs = []
        while not msgs and not reader.eof:
            msgs = reader.read(timeout=None)
        if not msgs or msgs[0][0] != "init":
            raise _Stop("no init message")
        cfg = msgs[0][1]
        report = (lambda done: os.write(reply_fd, message(("p", done)))) \
            if cfg.get("progress") else None
        drawer = _Drawer(cfg, report)
        n = drawer.run(reader, msgs[1:])
        reply = ("done", n, drawer.stats)
    except _Stop:
        return
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        reply = ("error", type(exc).__name__, str(exc) or type(exc).__name__)
    try:
        os.write(reply_fd, message(reply))
    except OSError:
        pass


class _Drawer:
    """Draws and encodes the frames as their messages come. ``stats``: timings [s, since the
    parent started the worker] and counts (see ``VideoStream.stats``)."""

    def __init__(self, cfg: dict, report=None):
        self.cfg, self.report = cfg, report
        self.t0 = cfg["spawned"]
        self.stats = {"init_s": time.time() - self.t0}
        self.fps, self.width, self.height = cfg["fps"], cfg["width"], cfg["height"]
        self.part = Path(cfg["part"])
        self.planner = cameras.planner(cfg["camera"], self.fps, self.width / self.height)
        self.trail = TrailPoints()
        self.ready: deque = deque()
        self.scene = self.renderer = self.enc = self.captioner = None
        self.values: list = []
        self.ended, self.n_frames, self.done = False, None, 0
        self.busy = self.queued = 0.0

    def run(self, reader: Reader, msgs: list) -> int:
        """Until the end message and the last frame; return the number of frames."""
        try:
            while True:
                self._take(msgs)
                if reader.eof and not self.ended:
                    raise _Stop("the parent stopped sending")
                self.ready.extend(self.planner.ready())
                if self._drawable():
                    self._draw_next()
                    msgs = reader.read(timeout=0.0)
                elif self.ended and not self.ready:
                    break
                else:
                    msgs = reader.read(timeout=None)
            return self._finish()
        except BaseException as exc:
            discard(self.enc, self.part, exc)
            raise
        finally:
            if self.renderer is not None:
                self.renderer.close()

    def _take(self, msgs: list) -> None:
        for msg in msgs:
            kind = msg[0]
            if kind == "f":
                _, k, poses, cm, values = msg
                if k != len(self.planner.poses):
                    raise RuntimeError(f"frame {k} came out of order")
                self.values.append(values)
                self.planner.push(poses, cameras.frame_centre(cm, poses))
            elif kind == "t":
                self.trail.add(msg[2], msg[3])
            elif kind == "end":
                self.ended, self.n_frames = True, msg[2]
                self.planner.end()
                self.stats.update(end_s=time.time() - self.t0, drawn_at_end=self.done)

    def _drawable(self) -> bool:
        """A decided frame whose trail points up to its time are in (they come first but can
        lag)."""
        return bool(self.ready) and (self.ended or not self.cfg["trail"] or (
            len(self.trail.t) * TRAIL_DT > self.ready[0][0] / self.fps + 1e-9))

    def _open(self, lookat, distance) -> None:
        """The scene, the renderer and the encoder, at the first frame (the ``"top"``
        camera's one view is known then)."""
        cfg = self.cfg
        view = (lookat, distance) if cfg["camera"] == "top" else None
        self.scene = SceneModel(cfg["scenario"], width=self.width, height=self.height,
                                camera=cfg["camera"], t_end=cfg["t_end"], trail=cfg["trail"],
                                reflections=cfg["reflections"], view=view)
        self.renderer = FrameRenderer(self.scene.model, self.width, self.height,
                                      shadows=cfg["shadows"], reflections=cfg["reflections"])
        enc = Encoder(self.part, fps=self.fps, width=self.width, height=self.height,
                      crf=cfg["crf"], preset=cfg["preset"], ffmpeg=cfg["ffmpeg"],
                      container=cfg["container"])
        if cfg.get("caption") is not None:
            t_end = cameras.frame_times(cfg["t_end"], self.fps)[-1]
            self.captioner = Captioner(cfg["caption"], self.width, self.height, t_end=t_end)
        self.enc = enc  # from here on, a failure kills its ffmpeg (discard)
        enc.start()
        self.stats["first_frame_s"] = time.time() - self.t0
        self.stats["renderer"] = self.renderer.gl_renderer

    def _draw_next(self) -> None:
        k, lookat, distance = self.ready.popleft()
        t1 = time.time()
        if self.scene is None:
            self._open(lookat, distance)
        cam = self.scene.apply(k / self.fps, self.planner.poses[k], lookat, distance,
                               self.trail)
        frame = self.renderer.draw(self.scene, cam)
        if self.captioner is not None:
            self.captioner.draw(frame, k / self.fps, self.values[k])
        t2 = time.time()
        self.enc.put(frame)
        self.done += 1
        self.busy += t2 - t1
        self.queued += time.time() - t2
        if self.report is not None:
            self.report(self.done)

    def _finish(self) -> int:
        if self.done != self.n_frames:
            raise RuntimeError(f"{self.done} frames drawn of {self.n_frames}")
        if self.enc is None:
            raise ValueError("the record has no samples")
        self.stats["drawn_s"] = time.time() - self.t0
        self.enc.finish()
        me = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        self.stats.update(done_s=time.time() - self.t0, draw_s=self.busy,
                          queue_wait_s=self.queued, cpu_s=me.ru_utime + me.ru_stime,
                          ffmpeg_cpu_s=kids.ru_utime + kids.ru_stime)
        return self.done
