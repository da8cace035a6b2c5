"""Benchmark: the paper controller's cost per control period, at R = 1, 3 and 8 robots.

    python experiments/bench_controller.py [--rounds 15] [--steps 400] [--robots 1,3,8]
                                           [--baseline MODULE:CLASS [--baseline-path DIR]]
                                           [--wall] [--compile]

The reduced states come from a run of the simplified plant (the same states for every
controller); each round resets the controller and steps it through them, and the rounds of
the controllers measured alternate (the machine is shared: compare the columns of one run,
not runs). Times are this process's CPU time (``--wall``: wall-clock time), which the other
processes on a shared machine change less. Printed per R, in µs per period (min and median
over the rounds):

- ``step``: ``PaperController.step`` as the runner calls it (command, signals, state update);
- ``kernel``: the compiled ``paper_step`` alone on preallocated outputs (dispatch and arithmetic);
- ``dispatch``: a compiled function that does nothing, called with the same 23 arguments.

``--baseline`` adds the ``step`` column of another controller class (e.g. a copy of an older
``snake_mj/control`` put on ``--baseline-path``). ``--compile`` measures, in fresh processes,
the first step with an empty numba cache (compilation) and with the cache it left (loading).
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from snake_mj.control import paper
from snake_mj.core import compiled, config
from snake_mj.core.compiled import njit
from snake_mj.simulation.runner import simulate
from snake_mj.core.interface import ReducedState

HERE = Path(__file__).resolve().parent


def scenario(n_robots: int) -> config.Scenario:
    """The paper's triangle (R = 3), its single robot (R = 1), or R robots on parallel paths
    1 m apart, every other one 1 m ahead, all linked."""
    if n_robots == 1:
        return config.load(HERE / "paper_single.toml")
    sc = config.load(HERE / "paper_formation.toml")
    if n_robots == 3:
        return sc
    robots = [{"id": j + 1, "y_path": (n_robots - 1) / 2 - j, "offset_x": float(j % 2)}
              for j in range(n_robots)]
    return sc.replace(**{"formation.robots": robots})


def states(sc: config.Scenario, n: int) -> list[ReducedState]:
    """The first ``n`` reduced states of the scenario's run on the simplified plant."""
    rec = simulate(sc, plant="simplified", duration=n * sc.simulation.dt)
    names = [f.name for f in fields(ReducedState)]
    return [ReducedState(*(rec[name][k] for name in names)) for k in range(n)]


@njit
def _nothing(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16, a17,
             a18, a19, a20, a21, a22):
    pass


CLOCK = time.process_time


def _step_loop(ctl, sts):
    def run():
        ctl.reset(sts[0])
        t0 = CLOCK()
        for k, st in enumerate(sts):
            ctl.step(k * 0.01, st)
        return (CLOCK() - t0) / len(sts)
    return run


def _kernel_args(ctl, st):
    n, k = st.phi.shape
    return [False, ctl._filter_mode, ctl._p, ctl._A_Dbar, ctl._laplacian, ctl._offsets,
            ctl._y_path, ctl._phases_c, st.phi, st.v_phi, st.theta, st.v_theta, st.px, st.py,
            st.vt, st.vn, st.pt, ctl._none, ctl._none, ctl._x.copy(),
            np.empty((len(paper.SIGNALS), n)), np.empty((len(paper.FLAGS), n), dtype=bool),
            np.empty((4, n, k))]


def _call_loop(fn, ctl, sts):
    arg_lists = [_kernel_args(ctl, st) for st in sts]

    def run():
        t0 = CLOCK()
        for args in arg_lists:
            fn(*args)
        return (CLOCK() - t0) / len(arg_lists)
    return run


def bench(n_robots: int, n_steps: int, rounds: int, baseline) -> dict[str, list[float]]:
    sc = scenario(n_robots)
    sts = states(sc, n_steps)
    ctl = paper.PaperController(sc)
    runs = {"step": _step_loop(ctl, sts),
            "kernel": _call_loop(paper.paper_step, ctl, sts),
            "dispatch": _call_loop(_nothing, ctl, sts)}
    if baseline is not None:
        runs = {"baseline step": _step_loop(baseline(sc), sts), **runs}
    for run in runs.values():      # compile, warm caches
        run()
    out: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(rounds):
        for name, run in runs.items():
            out[name].append(run() * 1e6)
    return out


def first_step_seconds(cache_dir: str) -> float:
    """Seconds of the first ``PaperController`` reset and step (triangle, the simplified
    plant's initial state) in a fresh interpreter whose numba cache is ``cache_dir``."""
    code = ("import time; from snake_mj.core import config; from snake_mj.plants import make_plant;"
            "from snake_mj.control.paper import PaperController;"
            f"sc = config.load({str(HERE / 'paper_formation.toml')!r});"
            "st = make_plant(sc, 'simplified').reset(); c = PaperController(sc);"
            "t0 = time.perf_counter(); c.reset(st); c.step(0.0, st);"
            "print(time.perf_counter() - t0)")
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir,
               PYTHONPATH=os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=HERE.parent)
    return float(out.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--robots", default="1,3,8")
    ap.add_argument("--baseline", default=None, help="MODULE:CLASS of a controller to compare")
    ap.add_argument("--baseline-path", default=None, help="directory put first on sys.path")
    ap.add_argument("--compile", action="store_true", help="also time compilation and cache load")
    ap.add_argument("--wall", action="store_true", help="wall-clock instead of CPU time")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if args.wall else time.process_time
    baseline = None
    if args.baseline:
        if args.baseline_path:
            sys.path.insert(0, args.baseline_path)
        mod, _, cls = args.baseline.partition(":")
        baseline = getattr(importlib.import_module(mod), cls)
    print(compiled.status())
    print(f"µs per control period ({'wall-clock' if args.wall else 'CPU'} time), min / median "
          f"of {args.rounds} rounds of {args.steps} periods")
    for n_robots in (int(r) for r in args.robots.split(",")):
        res = bench(n_robots, args.steps, args.rounds, baseline)
        cells = "   ".join(f"{name} {min(v):6.2f} / {statistics.median(v):6.2f}"
                           for name, v in res.items())
        print(f"R = {n_robots}:   {cells}")
    if args.compile:
        with tempfile.TemporaryDirectory(prefix="snake_mj_numba_") as cache:
            fresh, cached = first_step_seconds(cache), first_step_seconds(cache)
        print(f"first step: {fresh:.2f} s with an empty numba cache (compiling), "
              f"{cached:.2f} s with that cache (loading)")


if __name__ == "__main__":
    main()
