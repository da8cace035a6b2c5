"""H.264 encoding of the video's frames by an ffmpeg process (imageio-ffmpeg's bundled binary
unless ``$SNAKE_MJ_FFMPEG`` names another), into ``<stem>.part<suffix>`` beside the target,
and the checks of what the encoder accepts (frame size and rate, target directory).

The ffmpeg process is fed from a thread (drawing and encoding overlap) and, on Linux, dies
with the process that started it (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from snake_mj.core.lifetime import die_with_parent

__all__ = ["ffmpeg_exe", "part_path", "Encoder", "EncoderError", "ENCODER_THREADS"]

ENCODER_THREADS = 1
"""x264 threads: the renderer (and, streaming, the simulation) need the other cores
(docs/video.md, *Speed*)."""

_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux)


def check_size(fps: float, width: int, height: int) -> None:
    """Raise ValueError unless ``fps`` is a positive number and ``width``, ``height`` are even
    integers >= 16 (H.264 in yuv420p)."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (
            math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps = {fps!r}: must be a positive number")
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 16 or v % 2:
            raise ValueError(f"{name} = {v!r}: must be an even integer >= 16 (H.264, yuv420p)")


def check_target(path: str | Path) -> Path:
    """``path`` as a Path; FileNotFoundError when its directory does not exist."""
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: the directory {path.parent} does not exist")
    return path


def _ffmpeg_child() -> None:
    """preexec_fn of the encoder: ffmpeg is killed with the process that started it."""
    die_with_parent(signal.SIGKILL)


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


def discard(enc: "Encoder | None", part: Path, exc: BaseException) -> None:
    """After a failed encode: stop ffmpeg, remove the partial file, and when ffmpeg itself
    failed raise the error with what it said (otherwise the caller re-raises ``exc``)."""
    said = enc.abort() if enc is not None else ""
    part.unlink(missing_ok=True)
    if isinstance(exc, EncoderError) and said:
        raise EncoderError(f"{exc}; {enc.ffmpeg} said: {said}") from exc


class EncoderError(RuntimeError):
    """ffmpeg stopped taking frames."""


class Encoder:
    """H.264 encoding of frames into ``part`` by an ffmpeg process, fed from a thread.

    Frames are (height, width, 3) uint8 RGB, top row first (what
    :class:`~snake_mj.presentation.video.render.FrameRenderer` draws).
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
                    "-pix_fmt", "rgb24", "-s", f"{int(width)}x{int(height)}", "-r", f"{fps}",
                    "-i", "-", "-an", "-vcodec", "h264", "-pix_fmt", "yuv420p",
                    "-crf", str(crf), "-preset", str(preset),
                    "-threads", str(ENCODER_THREADS), "-movflags", "+faststart"]
        if container:
            self.cmd += ["-f", container]
        self.cmd += ["-y", str(part)]
        self.proc = self.thread = self.log = None
        self.pending: queue.Queue = queue.Queue(maxsize=8)
        self.failure: list = []

    def start(self) -> "Encoder":
        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=self.log, close_fds=True,
                                     preexec_fn=_ffmpeg_child if threading.current_thread()
                                     is threading.main_thread() else None)
        try:  # fewer, larger pipe transfers (a 640x480 frame is 0.9 MB): less switching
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
                raise EncoderError(f"encoding failed: {self.failure[0]}") from self.failure[0]
            try:
                self.pending.put(item, timeout=0.1)
                return
            except queue.Full:
                if not self.thread.is_alive():
                    raise EncoderError("encoding failed: the encoder thread stopped") from None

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
            raise EncoderError(f"encoding failed: {self.failure[0]}") from self.failure[0]
        try:
            self.proc.stdin.close()
        except BrokenPipeError as exc:
            raise EncoderError(f"encoding failed: {exc}") from exc
        code = self.proc.wait()
        if code:
            said = self._said()
            raise EncoderError(f"encoding failed: ffmpeg exited with code {code}"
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
