"""Benchmark the MuJoCo plant: real-time factor of the closed loop vs the bare mj_step loop.

    python experiments/bench_mujoco.py                       # the 60 s triangle, viscous, PFL
    python experiments/bench_mujoco.py --duration 20 --set mujoco.friction=coulomb

Prints, for the scenario (default experiments/paper_formation.toml, MuJoCo plant):

- closed loop: ``simulate(scenario, plant="mujoco")`` (paper controller, estimator, recorder),
  simulated seconds per wall second;
- plant only: the plant's step loop (friction, joint law, PFL, estimator) under a fixed joint
  command, without the controller and recorder;
- bare mj_step: ``mujoco.mj_step`` on the same compiled model for the same number of physics
  steps, nothing else (the floor for any Python-driven plant).

Single process, single thread (MuJoCo does not thread a model this small).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from snake_mj.core.config import load  # noqa: E402
from snake_mj.control.paper import PaperController  # noqa: E402
from snake_mj.plants.mujoco import MujocoPlant  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402


def _parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected key=value")
        try:
            out[key] = float(value) if any(c in value for c in ".e") or value.lstrip("-").isdigit() else value
        except ValueError:
            out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "experiments" / "paper_formation.toml"))
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds [s]")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario field, e.g. guidance.reference_derivatives=filter")
    args = ap.parse_args(argv)
    sc = load(args.scenario)
    if args.set:
        sc = sc.replace(**_parse_set(args.set))
    mj = sc.mujoco
    print(f"scenario {sc.name}: {sc.n_robots} robots x {sc.robot.n_links} links, "
          f"friction={mj.friction}, actuation={mj.actuation}, timestep={mj.timestep} s, "
          f"control period={sc.simulation.dt} s, {args.duration:g} s simulated")

    # closed loop
    t0 = time.perf_counter()
    rec = simulate(sc, plant="mujoco", duration=args.duration)
    wall_loop = time.perf_counter() - t0
    print(f"closed loop   : {wall_loop:7.2f} s wall  x{args.duration / wall_loop:6.1f} real time "
          f"(completed={rec.meta['completed']})")

    # plant only, fixed command (the controller's first one)
    plant = MujocoPlant(sc)
    state = plant.reset()
    ctrl = PaperController(sc)
    ctrl.reset(state)
    cmd = ctrl.step(0.0, state).command
    n_ctrl = int(round(args.duration / sc.simulation.dt))
    t0 = time.perf_counter()
    for _ in range(n_ctrl):
        plant.step(cmd, sc.simulation.dt)
        plant.state()
    wall_plant = time.perf_counter() - t0
    print(f"plant only    : {wall_plant:7.2f} s wall  x{args.duration / wall_plant:6.1f} real time "
          f"({wall_plant / (n_ctrl * plant.n_sub) * 1e6:.1f} us per physics step incl. estimator)")

    # bare mj_step on the same model
    m = plant.model
    d = mujoco.MjData(m)
    n_phys = n_ctrl * plant.n_sub
    t0 = time.perf_counter()
    for _ in range(n_phys):
        mujoco.mj_step(m, d)
    wall_bare = time.perf_counter() - t0
    print(f"bare mj_step  : {wall_bare:7.2f} s wall  x{args.duration / wall_bare:6.1f} real time "
          f"({wall_bare / n_phys * 1e6:.1f} us per step, {n_phys} steps)")
    if not np.isfinite(d.qpos).all():
        print("(bare loop state became non-finite)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
