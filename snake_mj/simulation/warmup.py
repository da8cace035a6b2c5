"""Compiling the kernels ahead of the runs: a few control periods of each configuration whose
compiled code differs, so that numba compiles them now (a machine's first time) or loads
them from its cache.

:data:`WARMUPS` lists those configurations (the plants' integrators and actuations, faults that
change what the controller reads, MuJoCo's link poses); :func:`warm_up` runs those of the
given plants in this process and returns a :class:`Warmup`: each run's wall time and the part
of it numba spent compiling, and the kernels now ready. ``snake-mj warmup`` prints it; a Ray
sweep runs it once on each node before it hands out tasks (studies.sweep.executors); the test
session runs it before the first test (tests/conftest.py).
"""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass
from typing import Any

from snake_mj.core import compiled
from snake_mj.core import config as cfg
from snake_mj.plants import PLANTS

DURATION_S = 0.03
"""Simulated time of each warm-up run [s] (three control periods of the default scenario)."""

ONE = ({"id": 1, "y_path": 1.0},)
THREE = ({"id": 1, "y_path": 1.0}, {"id": 2, "y_path": 0.0}, {"id": 3, "y_path": -1.0})
BIAS = [{"kind": "bias", "field": "theta", "value": 0.05}]
WARMUPS: tuple[tuple[str, str, dict[str, Any], bool], ...] = (
    ("simplified", "rk4, one robot", {"formation.robots": ONE}, False),
    ("simplified", "rk4, three robots", {"formation.robots": THREE}, False),
    ("simplified", "three robots, a heading bias", {"formation.robots": THREE, "faults": BIAS},
     False),
    ("simplified", "euler", {"formation.robots": ONE, "simulation.integrator": "euler"}, False),
    ("mujoco", "one robot, link poses", {"formation.robots": ONE}, True),
)
"""(plant, what, scenario settings, link poses) of each warm-up run: the configurations whose
kernels or kernel signatures differ. The controller's kernel takes the plant's state arrays as
they come: one robot's are contiguous, several robots' rows of the simplified plant's state are
not, and a measurement fault copies the fields it changes (a fault on a field other than θ
compiles one more signature of ``control.paper.paper_step`` on first use). MuJoCo's actuations
and frictions, faults on the plant and the number of robots are flags and values of the same
kernels (a servo or a gain-fault run after these compiles nothing)."""


@dataclass(frozen=True)
class WarmRun:
    """One warm-up run: ``seconds`` of wall time, ``compiled_s`` of them in numba's compiler."""

    plant: str
    what: str
    seconds: float
    compiled_s: float


@dataclass(frozen=True)
class Warmup:
    """What :func:`warm_up` did: its runs, every kernel ready now (``module.name``, signatures,
    loaded from the cache, compiled: :func:`snake_mj.core.compiled.kernels`), the cache
    directory, the kernels' :func:`~snake_mj.core.compiled.status` and where it ran
    (``host:pid``)."""

    runs: tuple[WarmRun, ...]
    kernels: tuple[tuple[str, int, int, int], ...]
    cache: str | None
    status: str
    where: str

    @property
    def seconds(self) -> float:
        return sum(r.seconds for r in self.runs)

    @property
    def compiled_s(self) -> float:
        return sum(r.compiled_s for r in self.runs)

    def summary(self) -> str:
        """One line: how long, how much of it compiling, how many kernels from where."""
        if not compiled.enabled():
            return f"{len(self.runs)} runs in {self.seconds:.1f} s; {self.status}: nothing to compile"
        done = sum(1 for k in self.kernels if k[3])
        loaded = sum(1 for k in self.kernels if k[2] and not k[3])
        return (f"{len(self.runs)} runs in {self.seconds:.1f} s, {self.compiled_s:.1f} s of it "
                f"compiling: {len(self.kernels)} kernels ready, {loaded} loaded from the cache, "
                f"{done} compiled now")

    def lines(self) -> list[str]:
        """The report ``snake-mj warmup`` prints."""
        out = [f"{self.status}; cache: {self.cache or 'none'}"]
        width = max(len(r.what) for r in self.runs) if self.runs else 0
        for r in self.runs:
            how = f"compiled {r.compiled_s:.1f} s" if r.compiled_s else "no compiling"
            if not compiled.enabled():
                how = "interpreted"
            out.append(f"  {r.plant:<10} {r.what:<{width}}  {r.seconds:6.2f} s  {how}")
        for name, sigs, hits, misses in self.kernels:
            if misses:
                out.append(f"  compiled: {name} ({misses} signature{'s' if misses > 1 else ''})")
        out.append(self.summary())
        return out


def warm_up(*, plants=PLANTS) -> Warmup:
    """Run :data:`WARMUPS` of ``plants`` in this process (each :data:`DURATION_S` long): every
    kernel they use is compiled (and cached) or loaded from numba's cache. A warm-up run that
    fails (diverges) still compiled what it ran; nothing is written."""
    from snake_mj.simulation.runner import RunFailed, simulate
    unknown = sorted(set(plants) - set(PLANTS))
    if unknown:
        raise cfg.ConfigError(f"warm-up plants: {unknown}; allowed are {list(PLANTS)}")
    base = cfg.Scenario()
    runs = []
    for plant, what, settings, poses in WARMUPS:
        if plant not in plants:
            continue
        t0, c0 = time.perf_counter(), compiled.compile_seconds()
        try:
            simulate(base.replace(**settings), plant=plant, duration=DURATION_S, link_poses=poses)
        except RunFailed:
            pass
        runs.append(WarmRun(plant, what, time.perf_counter() - t0, compiled.compile_seconds() - c0))
    return Warmup(tuple(runs), tuple(compiled.kernels()), compiled.cache_dir(), compiled.status(),
                  f"{socket.gethostname()}:{os.getpid()}")
