"""Benchmark: wall time of the paper's 60 s triangle on the simplified plant.

    python experiments/bench_simplified.py [--repeat 5]

Prints the best and median wall time of ``simulate`` (no outputs written) at the default
control step, and the per-step cost. Goal (issue 2): under 2 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from snake_mj.core import config
from snake_mj.simulation.runner import simulate

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--config", type=Path, default=HERE / "paper_formation.toml")
    args = ap.parse_args()
    sc = config.load(args.config)
    simulate(sc, duration=1.0)  # warm-up (imports, caches)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        simulate(sc)
        times.append(time.perf_counter() - t0)
    steps = round(sc.simulation.duration / sc.simulation.dt)
    print(f"{sc.name}: {sc.n_robots} robots, {sc.simulation.duration:g} s at dt = "
          f"{sc.simulation.dt:g} s ({steps} control steps), simplified plant")
    print(f"wall time: best {min(times):.3f} s, median {statistics.median(times):.3f} s "
          f"over {args.repeat} runs ({min(times) / steps * 1e6:.0f} us per step)")


if __name__ == "__main__":
    main()
