"""Benchmark: the simplified plant alone and the paper's 60 s triangle end to end.

    python experiments/bench_simplified.py [--repeat 5] [--steps 2000]

Prints whether the kernels are compiled (snake_mj.core.compiled.status()) and how long the
plant's first construction took (compilation or cache load), then

- plant only: ``SimplifiedPlant.step`` with one fixed command (the controller's first), per
  control period (best and median over ``--repeat`` rounds of ``--steps`` periods), for each
  integrator setting (rk4, rk4 with 3 substeps, euler);
- end to end: the best and median wall time of ``simulate`` (no outputs written) at the
  default control step, and the per-period cost. Goal (issue 10): <= 0.5 s.

Timings on a shared machine are noisy: compare runs side by side, not with a number here.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from snake_mj.core import compiled, config
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.runner import make_controller, simulate

HERE = Path(__file__).resolve().parent
SETTINGS = (("rk4", {}), ("rk4, 3 substeps", {"simulation.substeps": 3}),
            ("euler", {"simulation.integrator": "euler"}))


def plant_only(sc: config.Scenario, steps: int, repeat: int) -> list[float]:
    """Seconds per ``SimplifiedPlant.step`` with the controller's first command held."""
    plant = SimplifiedPlant(sc)
    ctrl = make_controller(sc)
    state = plant.reset()
    ctrl.reset(state)
    cmd, dt = ctrl.step(0.0, state).command, sc.simulation.dt
    out = []
    for _ in range(repeat):
        plant.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            plant.step(cmd, dt)
        out.append((time.perf_counter() - t0) / steps)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000, help="periods per plant-only round")
    ap.add_argument("--config", type=Path, default=HERE / "paper_formation.toml")
    args = ap.parse_args()
    sc = config.load(args.config)
    SimplifiedPlant(sc)
    print(f"{compiled.status()}; first plant: {compiled.compile_times()['simplified plant (rk4)']:.3f} s "
          "(compilation, or loading the cache)")
    print(f"{sc.name}: {sc.n_robots} robots, N = {sc.robot.n_links}, dt = {sc.simulation.dt:g} s")
    for label, changes in SETTINGS:
        t = plant_only(sc.replace(**changes), args.steps, args.repeat)
        print(f"plant only ({label}): best {min(t) * 1e6:.2f} us, median "
              f"{statistics.median(t) * 1e6:.2f} us per control period")
    simulate(sc, duration=1.0)  # warm-up (imports, caches)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        simulate(sc)
        times.append(time.perf_counter() - t0)
    steps = round(sc.simulation.duration / sc.simulation.dt)
    print(f"end to end: {sc.simulation.duration:g} s ({steps} control periods), simplified plant, "
          f"wall time best {min(times):.3f} s, median {statistics.median(times):.3f} s over "
          f"{args.repeat} runs ({min(times) / steps * 1e6:.0f} us per period)")


if __name__ == "__main__":
    main()
