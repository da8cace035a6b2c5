"""Child processes that die with their parent (Linux's parent-death signal).

:func:`die_with_parent` is the one place snake_mj asks for ``PR_SET_PDEATHSIG``: the video
worker and its ffmpeg (snake_mj.presentation.video), the sweep's fork server and its workers
(snake_mj.studies.sweep.executors). Two things to know about the signal: Linux sends it when
the *thread* that forked the process exits, not the whole parent process (so fork from a
thread that lives as long as the children should); and a parent that dies before the child
asks for it sends nothing, so a child that knows its parent's pid checks it afterwards
(``parent=``).
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int, parent: int | None = None) -> bool:
    """Ask Linux to send ``sig`` to this process when its parent dies (elsewhere nothing).

    Returns False when ``parent`` (the pid this process was started by) is given and is no
    longer this process's parent: it died before the request, and no signal will come; the
    caller should exit. True otherwise.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    return parent is None or os.getppid() == parent
