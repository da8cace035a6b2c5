"""Video while the run goes: :class:`VideoStream`, a simulation observer that sends each
frame's link poses to a worker process (:mod:`snake_mj.presentation.video.worker`), which
draws and encodes them, the same frames as :func:`~snake_mj.presentation.video.write_video`
of the finished record. The design (pacing, the worker's process and lifetime) is in
docs/video.md, *Streaming*."""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import snake_mj
from snake_mj.core.joint_map import JointMap
from snake_mj.core.kinematics import chain_poses
from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.cameras import TRAIL_DT
from snake_mj.presentation.video.caption import caption_spec, sample_values
from snake_mj.presentation.video.encode import check_size, check_target, ffmpeg_exe, part_path
from snake_mj.presentation.video.gl import choose_gl_backend
from snake_mj.presentation.video.protocol import PARENT_ENV, WORKER_CODE, Reader, message

__all__ = ["VideoStream"]


class VideoStream:
    """Render a run's MP4 while it runs, in a worker process; the same video as
    :func:`write_video` of the finished record.

    Hand it to the simulation as an observer and close it after a completed run::

        with VideoStream(scenario, "video.mp4") as video:
            record = simulate(scenario, plant="mujoco", observers=[video])
            video.close()  # waits for the last frames; the file is then complete

    (leaving the block normally closes it too; leaving it by an exception, e.g. a
    :class:`~snake_mj.simulation.runner.RunFailed`, aborts it). The worker starts on ``start()`` /
    ``__enter__``; a sample that makes no frame costs the run about 0.15 us (docs/video.md), and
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
      caption: draw the captions (as :func:`write_video`); ``plant``: the plant the run uses
        (``"simplified"`` or ``"mujoco"``), which they name.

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
                 max_lag: float | None = 1.0, nice: int = 0, caption: bool = True,
                 plant: str = "simplified"):
        cameras.check_camera(camera)
        check_size(fps, width, height)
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
            "caption": caption_spec(scenario, plant) if caption else None,
        }
        self.caption = bool(caption)
        self.nice = int(nice)
        # frames the worker may be behind before the run waits (the look-ahead it needs
        # plus max_lag); the "top" camera draws nothing before the end: never wait for it
        self._max_behind = (None if max_lag is None or camera != "track" else
                            cameras.lookahead_frames(fps) + 2
                            + int(math.ceil(float(max_lag) * fps)))
        self._init["progress"] = self._max_behind is not None
        self._drawn = 0           # frames the worker reported drawn
        self._early = None        # a reply that came before close() (a failed worker)
        self.waited_s = 0.0
        """Wall time the run spent waiting for the worker [s]."""
        self._link_length = scenario.robot.link_length
        self._joint_map = JointMap.from_scenario(scenario)
        self._proc: subprocess.Popen | None = None
        self._state = "new"
        self._out = bytearray()   # messages not yet taken by the pipe
        self._dead = False        # the worker stopped reading
        self._prev = None         # the last sample seen
        self._frames = cameras.Picker(lambda k: k / fps)
        self._trail = cameras.Picker(lambda s: s * TRAIL_DT) if self.trail else None
        self._next = 0.0          # the next grid time (frame or trail point) to decide
        self.frames_sent = 0
        """Frame messages sent so far (for tests and progress)."""
        self.stats: dict = {}
        """After ``close()``: the worker's timings [s, since ``start()``] and counts:
        ``init_s`` (its interpreter up), ``first_frame_s``, ``end_s`` (the run's end
        reached it; ``drawn_at_end`` frames were drawn then), ``drawn_s``, ``done_s`` (file
        complete), ``draw_s`` (posing and drawing frames), ``queue_wait_s`` (waiting for the
        encoder), ``cpu_s`` and ``ffmpeg_cpu_s`` (CPU time of the worker and of its
        ffmpeg), ``renderer`` (the OpenGL renderer that drew: ``FrameRenderer.gl_renderer``)."""

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> "VideoStream":
        """Start the worker (a fresh interpreter: docs/video.md, *Streaming*)."""
        if self._state != "new":
            raise RuntimeError(f"the video stream is {self._state}")
        check_target(self.path)
        env = dict(os.environ)
        env.setdefault("LP_NUM_THREADS", "0")
        if "MUJOCO_GL" not in env:  # the worker imports mujoco headless
            env["MUJOCO_GL"] = choose_gl_backend()
        root = str(Path(snake_mj.__file__).resolve().parents[1])  # the directory holding it
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env[PARENT_ENV] = str(os.getpid())
        self._log = tempfile.TemporaryFile()  # the worker's stderr: the tail goes in errors
        self._proc = subprocess.Popen([sys.executable, "-c", WORKER_CODE], env=env,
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
        self._reader = Reader(self._proc.stdout.fileno())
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
        """(link poses (R, N, 3), centres of mass (R, 2), caption values (R, 4) or None) of
        a sample."""
        got = cache.get(id(sample))
        if got is None:
            st = sample.state
            poses = sample.extra.get("link_pose")
            if poses is None:
                poses = chain_poses(st.theta, st.px, st.py, self._joint_map.to_q(st.phi),
                                    self._link_length)
            cm = np.stack([np.asarray(st.px, float), np.asarray(st.py, float)], -1)
            values = sample_values(self.scenario, sample) if self.caption else None
            got = cache[id(sample)] = (np.asarray(poses, float), cm, values)
        return got

    # -- the pipe ----------------------------------------------------------------------------------

    def _send(self, obj) -> None:
        self._out += message(obj)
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
                n = len(cameras.frame_times(t_end, self.fps))
                data = self._data(last, {})
                for k in range(self._frames.i, n):
                    self._send(("f", k, *data))
                    self.frames_sent += 1
                if self._trail is not None:
                    ts = cameras.trail_times(t_end)
                    for i in range(self._trail.i, len(ts)):
                        self._send(("t", i, float(ts[i]), data[1]))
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
