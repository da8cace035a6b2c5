"""The pipe protocol between a :class:`~snake_mj.presentation.video.stream.VideoStream` and
its worker process: length-prefixed pickles, and the names the two agree on.

Parent to worker, on the worker's stdin: ``("init", settings)``, then ``("f", k, poses
(R, N, 3), centres of mass (R, 2), caption values (R, 4) or None)`` for frame k and ``("t", i, t_i, centres (R, 2))`` for
trail point i, as the run records them, and ``("end", t_end, n_frames)``. Worker to parent,
on its stdout: ``("p", frames_drawn)`` (progress, when asked for) and one reply,
``("done", n_frames, stats)`` or ``("error", exception type name, message)``.
"""

from __future__ import annotations

import os
import pickle
import select
import struct

__all__ = ["WORKER_CODE", "PARENT_ENV", "message", "Reader"]

WORKER_CODE = "from snake_mj.presentation.video.worker import main; main()"
"""What the worker's interpreter runs (``python -c``)."""
PARENT_ENV = "SNAKE_MJ_VIDEO_PARENT"
"""The worker's environment names its parent's PID: it stops when that process is gone."""

_HEADER = struct.Struct("<Q")


def message(obj) -> bytes:
    """``obj`` as one message: its pickle's length (8 bytes, little-endian), then the pickle."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(data)) + data


class Reader:
    """Messages from a file descriptor, read as they come."""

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
