"""The sweep's fork server dies with the sweep process that started it, and its workers die
with the fork server (Linux's parent-death signal, :func:`snake_mj.core.lifetime.die_with_parent`).

Without this, a sweep killed with SIGKILL leaves its workers running their tasks until they
fail to send their rows (and, as each holds multiprocessing's "alive" pipe, the fork server
and the resource tracker with them). :class:`~.executors.LocalExecutor` names itself in
``$SNAKE_MJ_SWEEP_PARENT`` while it starts its processes; the fork server imports this module
first of its preloads (so the variable is read there and removed), and each worker, forked
from it, calls :func:`worker_dies_with_server`. Imported anywhere else it does nothing.
"""

from __future__ import annotations

import os
import signal

from snake_mj.core.lifetime import die_with_parent

PARENT_ENV = "SNAKE_MJ_SWEEP_PARENT"

SERVER_PID: int | None = None
"""The fork server's pid, in the fork server and in the workers forked from it; else None."""


def _as_server() -> None:
    global SERVER_PID
    parent = os.environ.pop(PARENT_ENV, "")
    if not parent.isdigit() or int(parent) == os.getpid():
        return
    SERVER_PID = os.getpid()
    # the fork server is started by the thread that runs LocalExecutor.run, which outlives it
    if not die_with_parent(signal.SIGKILL, int(parent)):
        os._exit(0)   # the sweep died before the line above: nothing will ask for workers


def worker_dies_with_server() -> None:
    """In a worker forked from the fork server: die (SIGKILL) when the fork server does, or
    exit at once if it already has."""
    if SERVER_PID is not None and not die_with_parent(signal.SIGKILL, SERVER_PID):
        os._exit(0)


_as_server()
