"""Where sweep tasks run: local worker processes, or a Ray cluster. The same task either way.

Both executors take an iterable of jobs (a :class:`~.task.Task`, or a calibration:
studies.sweep.calibrated.CalibrationJob; a worker calls ``job.run()``) and call
``on_row(row)`` in the calling thread as each finishes, in completion order. A worker that dies mid-task (a
segfault, the OOM killer) or a task that raises gives an ``error`` row naming what happened;
the sweep goes on. Ctrl-C / SIGTERM in the caller stop every worker at once (the tasks in
flight are lost and run again by ``--resume``); on Linux a caller killed outright (SIGKILL)
takes its local workers with it (studies.sweep.forkserver).

:class:`LocalExecutor` keeps ``workers`` processes, each running one task at a time (a
process loads the compiled kernels once, then serves many tasks).
:class:`RayExecutor` submits :func:`~.task.execute` as a Ray task (one CPU, no retries),
at most twice the cluster's CPUs in flight; :meth:`RayExecutor.connect` joins the cluster
first, waiting at most ``timeout`` seconds, and before the first task each node runs the
kernels' warm-up once (snake_mj.simulation.warmup), so that a new node compiles them in one
process rather than in every worker at once. Ray is optional (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import wait
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.studies.sweep.task import Task, code_version, execute

log = logging.getLogger(__name__)

OnRow = Callable[[dict[str, Any]], None]


def _serve(conn) -> None:
    """A worker process: run the tasks the parent sends until it sends None or goes away."""
    from snake_mj.studies.sweep.forkserver import worker_dies_with_server
    worker_dies_with_server()   # a killed sweep takes its workers with it
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent decides when to stop
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(execute(task))


_PRELOAD = ["snake_mj.studies.sweep.forkserver", "snake_mj.studies.sweep.task", "snake_mj.simulation.runner", "snake_mj.plants.mujoco",
            "snake_mj.control.paper"]
"""Modules the fork server imports once, so that each worker forked from it starts at once
(the first makes it die with the sweep: studies.sweep.forkserver)."""


class LocalExecutor:
    """``workers`` local processes, forked from a fresh fork server (nothing of the calling
    process's state is inherited; the server imports snake_mj once, see ``_PRELOAD``). On
    Linux the fork server dies with the thread that started it (the first :meth:`run` of the
    process; a later one starts a new server if it has gone) and the workers with the fork
    server, so a sweep killed with SIGKILL leaves no process behind."""

    def __init__(self, workers: int | None = None):
        n = workers if workers is not None else (os.cpu_count() or 1)
        if not isinstance(n, int) or n < 1 or n > 1024:
            raise cfg.ConfigError(f"--workers = {workers!r}: allowed range is [1, 1024]")
        self.workers = n
        self.description = f"{n} local worker process{'es' if n > 1 else ''}"

    def connect(self) -> None:
        """Nothing to join (the workers start in :meth:`run`)."""

    def close(self) -> None:
        """Nothing left open (:meth:`run` stops its workers)."""

    def run(self, tasks: Iterable[Task], on_row: OnRow) -> None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        queue: Iterator[Task] = iter(tasks)
        busy: dict[Any, tuple[Any, Any, Task]] = {}   # conn -> (process, conn, task)
        idle: list[tuple[Any, Any]] = []

        def start():
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(child,), daemon=True, name="snake_mj-sweep")
            proc.start()
            child.close()
            return proc, parent

        def feed(worker) -> bool:
            task = next(queue, None)
            if task is None:
                idle.append(worker)
                return False
            worker[1].send(task)
            busy[worker[1]] = (*worker, task)
            return True

        from snake_mj.studies.sweep.forkserver import PARENT_ENV
        try:
            os.environ[PARENT_ENV] = str(os.getpid())   # for a fork server started now
            try:
                for _ in range(self.workers):
                    if not feed(start()):
                        break
            finally:
                os.environ.pop(PARENT_ENV, None)
            while busy:
                sentinels = {proc.sentinel: conn for proc, conn, _ in busy.values()}
                for ready in wait([*busy, *sentinels]):
                    conn = sentinels.get(ready, ready)
                    if conn not in busy:
                        continue  # its result and its exit came together: handled already
                    proc, _, task = busy.pop(conn)
                    try:
                        row = conn.recv() if conn.poll() else None
                    except (EOFError, OSError):
                        row = None
                    if row is None:   # it died without an answer
                        proc.join(1.0)
                        on_row(task.crash_result(f"worker process died (exit code {proc.exitcode}) "
                                                "while running this point"))
                        conn.close()
                        feed(start())
                    else:
                        on_row(row)
                        feed((proc, conn))
        finally:
            for proc, conn, _ in busy.values():
                proc.terminate()
            for proc, conn in idle:
                try:
                    conn.send(None)
                except (OSError, ValueError):
                    proc.terminate()
            for proc, conn, _ in busy.values():
                proc.join(5.0)
            for proc, conn in idle:
                proc.join(5.0)
                if proc.is_alive():
                    proc.terminate()


RAY_TIMEOUT_S = 30.0
"""How long ``--ray ADDRESS`` waits for the cluster to accept a connection [s] (``--ray-timeout``)."""


class RayExecutor:
    """Ray tasks on the cluster at ``address`` (``"auto"``: the one ``ray start`` runs here or
    ``RAY_ADDRESS`` names; ``"local"``: a fresh local instance with ``num_cpus`` CPUs).

    :meth:`connect` joins (or starts) Ray; the sweep calls it before it creates anything, so
    an address where no cluster answers within ``timeout`` seconds is a ConfigError naming it.
    The caller's handlers of SIGINT, SIGTERM and SIGHUP are put back after ``ray.init`` (Ray
    installs its own, which dump a C++ stack and abort): a signal stops the sweep as it does
    with local workers."""

    def __init__(self, address: str, *, num_cpus: int | None = None,
                 timeout: float = RAY_TIMEOUT_S, plants=("simplified", "mujoco")):
        try:
            import ray  # noqa: F401 - only: is it there?
        except ImportError:
            raise cfg.ConfigError('--ray: Ray is not installed; pip install -e ".[ray]"') from None
        if not (isinstance(timeout, (int, float)) and 0 < timeout <= 3600):
            raise cfg.ConfigError(f"--ray-timeout = {timeout!r}: allowed range is (0, 3600] s")
        self.address, self.num_cpus, self.timeout = address, num_cpus, float(timeout)
        self.description = f"Ray at {address}"
        self.started = False
        self.plants = tuple(plants)
        self.warmed: list[str] = []
        """One line per node of the warm-up before the first task (:meth:`warm_nodes`)."""
        self._warm_done = False

    def connect(self) -> None:
        """Join the cluster (or start the local instance) unless Ray is running already."""
        import ray
        if ray.is_initialized():
            return
        if self.address != "local":
            _wait_for_cluster(self.address, self.timeout)
        saved = _handlers()
        try:
            if self.address == "local":
                ray.init(num_cpus=self.num_cpus, include_dashboard=False, log_to_driver=False,
                         logging_level=logging.WARNING)
            else:
                ray.init(address=self.address, log_to_driver=False, logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            if self.address == "local":
                raise
            raise cfg.ConfigError(f"--ray {self.address}: cannot connect to a Ray cluster there "
                                  f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                                  ) from None
        finally:
            _restore(saved)
        self.started = True

    def close(self) -> None:
        """Shut Ray down if :meth:`connect` started it."""
        if self.started:
            import ray
            self.started = False
            saved = _handlers()
            try:
                ray.shutdown()
            finally:
                _restore(saved)

    def run(self, tasks: Iterable[Task], on_row: OnRow) -> None:
        import ray
        opened = not ray.is_initialized()
        if opened:
            self.connect()
        pending: dict = {}
        try:
            with _SafePoints() as caught:
                if not self._warm_done:
                    self._warm_done = True
                    self.warm_nodes(caught)
                remote = ray.remote(num_cpus=1, max_retries=0)(execute)
                limit = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))
                queue = iter(tasks)
                version = code_version()

                def submit() -> None:
                    while len(pending) < limit:
                        task = next(queue, None)
                        if task is None:
                            return
                        pending[remote.remote(task)] = task

                submit()
                while pending:
                    caught.check()
                    done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                    for ref in done:
                        task = pending.pop(ref)
                        try:
                            row = ray.get(ref)
                        except Exception as exc:  # noqa: BLE001 - a crashed worker, a lost node
                            row = task.crash_result(f"Ray task failed: {type(exc).__name__}: "
                                                   f"{str(exc).splitlines()[0] if str(exc) else ''}")
                        if row.get("code_version") not in (None, version):
                            row = task.crash_result(f"the Ray worker runs snake_mj {row['code_version']}, "
                                                   f"this sweep {version}: install the same code on "
                                                   "every node")
                        on_row(row)
                        caught.check()
                    submit()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            # Let the cancelled tasks' replies arrive before ray.shutdown() (below): one that
            # arrives during the shutdown can make Ray's core worker abort the driver.
            _settle(list(pending))
            raise
        finally:
            if opened:
                self.close()


    def warm_nodes(self, caught: "_SafePoints") -> None:
        """Run the kernels' warm-up (:func:`snake_mj.simulation.warmup.warm_up` of the sweep's
        plants) once on every live node with a CPU, each pinned to its node, and wait for all:
        a new node compiles its kernels in one process (about 100 s, once: numba caches them on
        the node) instead of in each of its workers at once, and the tasks' ``cpu_s`` is their
        runs'. A node where it fails is named in :attr:`warmed`; its tasks compile what they
        need. Nodes that join later are not warmed."""
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from snake_mj.simulation.warmup import warm_up
        nodes = [n for n in ray.nodes()
                 if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) >= 1]
        remote = ray.remote(num_cpus=1, max_retries=0)(warm_up)
        pending = {remote.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["NodeID"], soft=False)).remote(plants=self.plants): n for n in nodes}
        try:
            while pending:
                caught.check()
                done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                for ref in done:
                    where = pending.pop(ref).get("NodeManagerAddress", "?")
                    try:
                        line = f"kernels on Ray node {where}: {ray.get(ref).summary()}"
                    except Exception as exc:  # noqa: BLE001 - the tasks compile what they need
                        line = (f"kernels on Ray node {where}: the warm-up failed "
                                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                                "its tasks compile what they need")
                    log.info("%s", line)
                    self.warmed.append(line)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            _settle(list(pending))
            raise


POLL_S = 0.25
"""How often the Ray loop looks for a deferred signal [s]."""


class _SafePoints:
    """SIGINT, SIGTERM and SIGHUP, while the Ray loop runs, are noted and raised as
    :class:`~snake_mj.simulation.runner.Interrupted` (named by the signal) at the loop's safe
    points (:meth:`check`), never inside a Ray call: a KeyboardInterrupt raised within Ray's
    task submission or reply handling left its core worker inconsistent, and Ray 2.61 then
    aborted the driver ("Tried to complete task that was not pending") before the CLI's
    one-line message. Off the main thread, nothing is changed."""

    def __enter__(self) -> "_SafePoints":
        self.saved, self.signals = _handlers(), []
        for sig in self.saved:
            signal.signal(sig, lambda signum, frame: self.signals.append(signum))
        return self

    def check(self) -> None:
        if self.signals:
            from snake_mj.simulation.runner import Interrupted
            raise Interrupted(signal.Signals(self.signals[0]).name)

    def __exit__(self, *exc) -> None:
        _restore(self.saved)


SETTLE_S = 10.0
"""How long an interrupted Ray sweep waits for its cancelled tasks to end [s]."""


def _settle(refs: list) -> None:
    """Wait, at most :data:`SETTLE_S`, until ``refs`` are resolved, whatever their result (a
    second interrupt ends the wait)."""
    import ray
    if refs:
        try:
            ray.wait(refs, num_returns=len(refs), timeout=SETTLE_S)
        except Exception:   # noqa: BLE001 - a lost cluster: nothing left to wait for
            pass


_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _handlers() -> dict[int, Any]:
    """The Python handlers of SIGINT, SIGTERM, SIGHUP (none off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {getattr(signal, n): signal.getsignal(getattr(signal, n)) for n in _SIGNALS}


def _restore(saved: dict[int, Any]) -> None:
    for sig, handler in saved.items():
        if handler is not None:
            signal.signal(sig, handler)


def _wait_for_cluster(address: str, timeout: float) -> None:
    """Wait until something accepts a TCP connection at the cluster's address (``host:port``,
    ``ray://host:port``, or ``auto``: the address Ray finds), at most ``timeout`` seconds;
    ConfigError naming it otherwise (Ray itself retries for minutes)."""
    target = address
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address
            target = canonicalize_bootstrap_address(address) or ""
        except Exception:  # noqa: BLE001 - Ray found none
            target = ""
        if not target:
            raise cfg.ConfigError("--ray auto: no running Ray cluster found (start one with "
                                  "`ray start --head`, or set RAY_ADDRESS)")
    hostport = target.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise cfg.ConfigError(f"--ray {address}: expected HOST:PORT, 'auto' or 'local'")
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=max(0.1, min(left, 5.0))):
                return
        except OSError as exc:
            if time.monotonic() + 0.5 >= deadline:
                raise cfg.ConfigError(
                    f"--ray {address}: no Ray cluster answers at {hostport} within "
                    f"{timeout:g} s ({exc.strerror or exc}); start one there with "
                    "`ray start --head`, or pass another address (--ray-timeout: how long "
                    "to wait)") from None
            time.sleep(0.5)
