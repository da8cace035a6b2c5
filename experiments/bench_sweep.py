"""Benchmark the sweep engine against bare mj_step: simulated robot-seconds per wall-second.

    python experiments/bench_sweep.py                    # 6 points of 60 s, triangle and single
    python experiments/bench_sweep.py --points 4 --duration 20 --rounds 1 --no-scenes

Prints, with the load average before and after (the machine is shared: only ratios taken
side by side in one run mean much):

1. Throughput. A sweep of ``--points`` MuJoCo points (``formation.v_d`` from 0.19 to 0.21 m/s,
   10 links, viscous, computed torque, ``--duration`` s each) of the paper's triangle
   (experiments/paper_formation.toml) and of one robot (paper_single.toml), run by
   ``run_sweep`` into a temporary directory with 2 and with 1 local worker(s); and bare
   ``mujoco.mj_step`` on the model the plant builds (``MujocoPlant(sc).model``, its state
   after ``reset``) for the same simulated robot-seconds, in 2 and in 1 processes (each its own
   copy, started beforehand, stepping in parallel), and in one ``mujoco.batch.Batch`` of
   ``points`` simulations on 2 threads. Each: the wall time (best of ``--rounds`` interleaved
   rounds), simulated robot-seconds per wall-second (points x robots x duration / wall) and
   the ratio to bare mj_step on 2 processes (the issue's goal: engine, 2 workers >= 0.5);
   then the CPU seconds (the engine: its worker processes' and this process's user + system
   time; bare: the stepping loops' thread time; Batch: this process's), robot-seconds per
   CPU-second and its ratio to bare's. When other work keeps the cores busy, 2 processes get
   less than 2 cores and the wall ratios drift; the CPU ratio is what the wall ratio of
   "engine, 2 workers" to "bare, 2 processes" tends to on two free cores.
   "engine, 2 workers, marginal" is the rate of the extra points of a sweep of twice as
   many points (``points`` / (wall(2 points) - wall(points))): the engine without its
   per-sweep costs (worker start, tables), what a long sweep approaches.
2. Where one point's time goes (the triangle, ``--duration`` s, in this process with the
   kernels loaded; perf_counter around the pieces run_task and the engine run): per worker
   the start (interpreter, imports, numba cache load, measured in fresh processes); per point
   the task (TOML text and key), the scenario parse, the plant build (MjSpec and compile,
   kernel tables), the controller build, inside the loop the compiled kernel, the plant's
   Python around it, the controller's step and the rest (recorder, checks), after the loop
   the record (stacking, derived signals), the metrics, the row and its Parquet file; per
   sweep the tables and the report. Bare mj_step for the same simulated time beside it.
3. Batching estimate (unless ``--no-scenes``): R = 3, 6, 9, 12 robots in one scene as 1-4
   copies of the triangle, ``--spacing`` m apart (each its own paths and start, the copies
   linked only by a 1e-9 coupling since Γ must be connected): CPU time (thread time) per
   physics step per robot of bare mj_step and of the closed loop, min over ``--rounds``,
   and each relative to R = 3.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from benchlib import load_average  # noqa: E402
from snake_mj.analysis.metrics import compute_metrics  # noqa: E402
from snake_mj.core import compiled  # noqa: E402
from snake_mj.core import config as cfg  # noqa: E402
from snake_mj.core.output_dir import write_json  # noqa: E402
from snake_mj.plants.mujoco import MujocoPlant, kernel  # noqa: E402
from snake_mj.plants.mujoco.mjcf import scene_spec  # noqa: E402
from snake_mj.simulation.runner import make_controller, simulate  # noqa: E402
from snake_mj.studies.sweep import spec as sweep_spec  # noqa: E402
from snake_mj.studies.sweep.engine import run_sweep  # noqa: E402
from snake_mj.studies.sweep.report import write_report  # noqa: E402
from snake_mj.studies.sweep.table import RowStore, write_tables  # noqa: E402
from snake_mj.studies.sweep.task import Task, _scenario, base_row, metrics_columns  # noqa: E402

SCENARIOS = {"triangle": ROOT / "experiments" / "paper_formation.toml",
             "single": ROOT / "experiments" / "paper_single.toml"}


def sweep_of(name: str, points: int, duration: float) -> sweep_spec.SweepSpec:
    """``points`` MuJoCo points of the scenario ``name``, v_d from 0.19 to 0.21 m/s."""
    values = [round(float(v), 6) for v in np.linspace(0.19, 0.21, points)]
    return sweep_spec.from_dict({"scenario": str(SCENARIOS[name]), "plants": ["mujoco"],
                                 "duration": duration,
                                 "axis": [{"key": "formation.v_d", "values": values}]},
                                name=f"bench_{name}")


def _cpu(who: int) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def engine_wall(spec: sweep_spec.SweepSpec, workers: int) -> tuple[float, float]:
    """(wall, CPU) seconds of run_sweep (worker start to the last file; CPU: the workers' for
    their tasks, the ``cpu_s`` column, and this process's; the workers' start-up, in
    processes forked by a fork server, is not in it); every point must complete."""
    with tempfile.TemporaryDirectory() as tmp:
        c0 = _cpu(resource.RUSAGE_SELF)
        t0 = time.perf_counter()
        res = run_sweep(spec, out=Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
        cpu = _cpu(resource.RUSAGE_SELF) - c0 + sum(r["cpu_s"] for r in res.rows)
    bad = [r for r in res.rows if r["status"] != "completed"]
    if bad:
        raise RuntimeError(f"{spec.name}: point {bad[0]['point']} {bad[0]['status']}: {bad[0]['failure']}")
    return wall, cpu


# -- bare mj_step in worker processes ---------------------------------------------------------

def _bare_worker(conn) -> None:
    """Serve ("load", toml) -> build the plant's model and state; ("go", n) -> step n times
    and answer the loop's seconds; None -> exit."""
    m = d = q0 = v0 = None
    while (msg := conn.recv()) is not None:
        if msg[0] == "load":
            plant = MujocoPlant(cfg.from_dict(__import__("tomllib").loads(msg[1])))
            m, d = plant.model, mujoco.MjData(plant.model)
            q0, v0 = plant.data.qpos.copy(), plant.data.qvel.copy()
            conn.send("ready")
        else:
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = q0, v0
            step = mujoco.mj_step
            t0 = time.thread_time()
            for _ in range(msg[1]):
                step(m, d)
            conn.send(time.thread_time() - t0)


class BarePool:
    """``n`` spawned processes stepping bare mj_step in parallel."""

    def __init__(self, n: int):
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for _ in range(n):
            a, b = ctx.Pipe()
            p = ctx.Process(target=_bare_worker, args=(b,), daemon=True)
            p.start()
            self.conns.append(a)
            self.procs.append(p)

    def load(self, sc: cfg.Scenario) -> None:
        text = cfg.dumps_toml(sc)
        for c in self.conns:
            c.send(("load", text))
        for c in self.conns:
            assert c.recv() == "ready"

    def wall(self, steps_each: int) -> tuple[float, float]:
        """(wall seconds until every process has stepped ``steps_each`` times, their CPU s)."""
        t0 = time.perf_counter()
        for c in self.conns:
            c.send(("go", steps_each))
        cpu = sum(c.recv() for c in self.conns)
        return time.perf_counter() - t0, cpu

    def close(self) -> None:
        for c in self.conns:
            c.send(None)
        for p in self.procs:
            p.join(5.0)


def batch_wall(sc: cfg.Scenario, nsim: int, steps: int, nthread: int = 2) -> tuple[float, float]:
    """(wall, CPU) seconds of ``mujoco.batch.Batch.step`` of ``nsim`` copies of the plant's model and
    reset state, ``steps`` physics steps each (in chunks of 1000 steps)."""
    plant = MujocoPlant(sc)
    b = mujoco.batch.Batch(plant.model, nsim=nsim, nthread=nthread)
    b.reset()
    b.bind("qpos")[:] = plant.data.qpos
    b.bind("qvel")[:] = plant.data.qvel
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(0, steps, 1000):
        b.step(nstep=min(1000, steps - k))
    return time.perf_counter() - t0, time.process_time() - c0


# -- where one point's time goes --------------------------------------------------------------

class Timers(dict):
    def wrap(self, name, fn):
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self[name] = self.get(name, 0.0) + time.perf_counter() - t0
        return timed


def worker_start() -> tuple[float, float, float]:
    """(interpreter, imports, numba cache load) seconds of a fresh worker-like process."""
    code = ("import time; t0 = time.perf_counter();"
            "import snake_mj.studies.sweep.executors, snake_mj.simulation.runner;"
            "from snake_mj.core.config import load; from snake_mj.plants.mujoco import MujocoPlant;"
            "t1 = time.perf_counter(); sc = load(%r); t2 = time.perf_counter(); MujocoPlant(sc);"
            "t3 = time.perf_counter(); MujocoPlant(sc); t4 = time.perf_counter();"
            "print(t0, t1 - t0, (t3 - t2) - (t4 - t3))") % str(SCENARIOS["triangle"])
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    best = None
    for _ in range(2):
        s = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
        t = (float(out[0]) - s, float(out[1]), float(out[2]))
        best = t if best is None else tuple(map(min, best, t))
    return best


def breakdown(spec: sweep_spec.SweepSpec, points: int) -> dict[str, float]:
    """Seconds of each piece of one point (the first of ``spec``), see the module docstring."""
    p = sweep_spec.points(spec)[0]
    T = Timers()
    t0 = time.perf_counter()
    task = Task.make(p.index, "mujoco", p.scenario, p.values)
    T["task"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sc = _scenario(task)
    T["parse"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene_spec(sc).compile()
    T["compile"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    plant = MujocoPlant(sc)
    T["plant"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ctrl = make_controller(sc)
    T["controller build"] = time.perf_counter() - t0
    plant.step = T.wrap("plant step", plant.step)
    ctrl.step = T.wrap("controller", ctrl.step)
    run_period = kernel.run_period
    kernel.run_period = T.wrap("kernel", run_period)
    try:
        t0 = time.perf_counter()
        rec = simulate(sc, plant=plant, controller=ctrl, link_poses=False)
        T["simulate"] = time.perf_counter() - t0
    finally:
        kernel.run_period = run_period
    T["loop"] = rec.meta["wall_s"]
    t0 = time.perf_counter()
    metrics = compute_metrics(rec)
    T["metrics"] = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        row = base_row(task)
        row.update(metrics_columns(metrics))
        T["row"] = time.perf_counter() - t0
        store = RowStore(Path(tmp) / "rows")
        t0 = time.perf_counter()
        store.write(row)
        T["row file"] = time.perf_counter() - t0
        rows = [dict(row, point=i, key=f"{i:020d}") for i in range(points)]
        t0 = time.perf_counter()
        write_tables(rows, Path(tmp) / "sweep.parquet", Path(tmp) / "sweep.csv")
        info = sweep_spec.to_dict(spec)
        write_json(info, Path(tmp) / "sweep.json")
        write_report(rows, info, Path(tmp))
        T["tables"] = time.perf_counter() - t0
    m, d = plant.model, mujoco.MjData(plant.model)
    plant.reset()
    d.qpos[:], d.qvel[:] = plant.data.qpos, plant.data.qvel
    n = int(round(sc.simulation.duration / plant.h))
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    T["bare"] = time.perf_counter() - t0
    return T


# -- several robots in one scene --------------------------------------------------------------

def copies(k: int, spacing: float) -> cfg.Scenario:
    """``k`` copies of the triangle ``spacing`` m apart in y, linked by 1e-9 between copies."""
    sc = cfg.load(SCENARIOS["triangle"])
    base = cfg.to_dict(sc)["formation"]["robots"]
    robots, n = [], 3 * k
    for c in range(k):
        for rb in base:
            robots.append({**rb, "id": len(robots) + 1, "y_path": rb["y_path"] + spacing * c,
                           "y0": rb.get("y0", 0.0) + spacing * c})
    gamma = [[0.0 if i == j else (1.0 if i // 3 == j // 3 else 1e-9) for j in range(n)]
             for i in range(n)]
    return sc.replace(**{"formation.robots": robots, "formation.gamma": gamma})


def scene_costs(sc: cfg.Scenario, duration: float) -> tuple[float, float]:
    """(bare, closed) thread seconds per physics step per robot over ``duration`` s."""
    plant = MujocoPlant(sc)
    R, n = sc.n_robots, int(round(duration / plant.h))
    ctrl = make_controller(sc)
    t0 = time.thread_time()
    rec = simulate(sc, plant=plant, controller=ctrl, duration=duration, link_poses=False)
    closed = time.thread_time() - t0
    if not rec.meta["completed"]:
        raise RuntimeError(f"R = {R}: {rec.meta['failure']}")
    m, d = plant.model, mujoco.MjData(plant.model)
    plant.reset()
    d.qpos[:], d.qvel[:] = plant.data.qpos, plant.data.qvel
    t0 = time.thread_time()
    for _ in range(n):
        mujoco.mj_step(m, d)
    bare = time.thread_time() - t0
    return bare / (n * R), closed / (n * R)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=6, help="points per sweep")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per point")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--scenarios", default="triangle,single")
    ap.add_argument("--no-scenes", action="store_true", help="skip the multi-robot scenes")
    ap.add_argument("--scene-duration", type=float, default=4.0)
    ap.add_argument("--spacing", type=float, default=10.0, help="m between triangle copies")
    args = ap.parse_args(argv)
    print(compiled.status())
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")
    names = args.scenarios.split(",")
    specs = {n: sweep_of(n, args.points, args.duration) for n in names}
    cols = ("engine, 2 workers", "engine, 2 workers, 2x", "engine, 1 worker", "bare, 2 processes",
            "bare, 1 process", "bare Batch, 2 threads")
    doubled = {n: sweep_of(n, 2 * args.points, args.duration) for n in names}
    best = {(n, c): (float("inf"), float("inf")) for n in names for c in cols}
    pools = {2: BarePool(2), 1: BarePool(1)}
    try:
        for _ in range(args.rounds):
            for n, spec in specs.items():
                sc = spec.base
                steps = args.points * int(round(args.duration / sc.mujoco.timestep))
                for c in cols:
                    if c.endswith("2x"):
                        w = engine_wall(doubled[n], 2)
                    elif c.startswith("engine"):
                        w = engine_wall(spec, int(c.split(", ")[1][0]))
                    elif c.startswith("bare,"):
                        pool = pools[int(c.split(", ")[1][0])]
                        pool.load(sc)
                        w = pool.wall(steps // len(pool.conns))
                    else:
                        w = batch_wall(sc, args.points, steps // args.points)
                    best[n, c] = tuple(map(min, best[n, c], w))
    finally:
        for pool in pools.values():
            pool.close()
    print(f"\n1. Throughput: {args.points} MuJoCo points of {args.duration:g} s each "
          f"(10 links, viscous, computed torque), best wall of {args.rounds} rounds")
    print(f"{'scenario':<10}{'run':<29}{'wall s':>8}{'robot-s / s':>13}{'/ bare 2':>10}"
          f"{'CPU s':>8}{'robot-s / CPU-s':>17}{'/ bare':>8}")
    for n, spec in specs.items():
        robot_s = args.points * spec.base.n_robots * args.duration
        ref = [robot_s / v for v in best[n, "bare, 2 processes"]]
        walls = {c: best[n, c] for c in cols if c != "engine, 2 workers, 2x"}
        walls["engine, 2 workers, marginal"] = tuple(
            a - b for a, b in zip(best[n, "engine, 2 workers, 2x"], best[n, cols[0]]))
        for c, (w, cpu) in walls.items():
            rate, crate = robot_s / w, robot_s / cpu
            print(f"{n:<10}{c:<29}{w:8.2f}{rate:13.0f}{rate / ref[0]:10.2f}{cpu:8.2f}{crate:17.0f}"
                  f"{crate / ref[1]:8.2f}")
    ws = worker_start()
    T = breakdown(specs[names[0]], args.points)
    loop_in = T["kernel"] + (T["plant step"] - T["kernel"]) + T["controller"]
    pieces = [
        ("per worker", "interpreter start", ws[0]), ("per worker", "imports", ws[1]),
        ("per worker", "numba cache load", ws[2]),
        ("per point", "task (TOML + key)", T["task"]), ("per point", "scenario parse", T["parse"]),
        ("per point", "plant build", T["plant"]),
        ("  of which", "MjSpec + compile", T["compile"]),
        ("per point", "controller build", T["controller build"]),
        ("loop", "compiled kernel", T["kernel"]),
        ("loop", "plant Python", T["plant step"] - T["kernel"]),
        ("loop", "controller step", T["controller"]),
        ("loop", "recorder, checks", T["loop"] - loop_in),
        ("per point", "record + derived", T["simulate"] - T["loop"]),
        ("per point", "metrics", T["metrics"]), ("per point", "row", T["row"]),
        ("per point", "row file", T["row file"]),
        ("per sweep", f"tables + report ({args.points} rows)", T["tables"])]
    point = sum(v for k, _, v in pieces if k in ("per point", "loop"))
    print(f"\n2. One {names[0]} point of {args.duration:g} s, in this process: "
          f"{point:.3f} s per point (per-point and loop rows)")
    print(f"{'':<12}{'piece':<30}{'ms':>9}{'% point':>9}")
    for kind, label, v in pieces:
        print(f"{kind:<12}{label:<30}{v * 1e3:9.1f}{100 * v / point:9.1f}")
    print(f"{'reference':<12}{'bare mj_step, same time':<30}{T['bare'] * 1e3:9.1f}"
          f"{100 * T['bare'] / point:9.1f}")
    if not args.no_scenes:
        ks = (1, 2, 3, 4)
        cost = {k: (float("inf"), float("inf")) for k in ks}
        scs = {k: copies(k, args.spacing) for k in ks}
        for _ in range(args.rounds):
            for k in ks:
                b, c = scene_costs(scs[k], args.scene_duration)
                cost[k] = (min(cost[k][0], b), min(cost[k][1], c))
        print(f"\n3. R robots in one scene ({len(ks)} triangle copies, {args.scene_duration:g} s): "
              f"thread time per physics step per robot [us], min of {args.rounds}")
        print(f"{'R':>4}{'bare':>9}{'closed':>9}{'closed/bare':>13}{'bare/R=3':>10}"
              f"{'closed/R=3':>12}")
        b3, c3 = cost[1]
        for k in ks:
            b, c = cost[k]
            print(f"{3 * k:>4}{b * 1e6:9.2f}{c * 1e6:9.2f}{c / b:13.2f}{b / b3:10.2f}{c / c3:12.2f}")
    print(f"\nload average after: {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
