"""Benchmark: what the outputs cost on the 60 s MuJoCo triangle.

    python experiments/bench_outputs.py [--plant mujoco] [--duration 60]

Prints the wall time of the run without outputs, then of writing the rerun recording and of
rendering + encoding the 640x480, 30 fps video from the same record, each as a share of the
run without outputs. Goals (issue 4): recording < 10 %, video < 100 %. The imports of rerun
and of the renderer are done (and timed) before, so the figures are the per-run costs.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from snake_mj import config  # noqa: E402
from snake_mj.runner import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="mujoco", choices=("simplified", "mujoco"))
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--config", type=Path, default=HERE / "paper_formation.toml")
    args = ap.parse_args()
    sc = config.load(args.config).replace(**{"simulation.duration": args.duration})

    t0 = time.perf_counter()
    from snake_mj.sinks.rerun_sink import write_rrd
    from snake_mj.sinks.video import write_video
    t_import = time.perf_counter() - t0
    simulate(sc, plant=args.plant, duration=1.0)  # warm-up: model build, caches

    t0 = time.perf_counter()
    record = simulate(sc, plant=args.plant)
    t_run = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_rrd(record, Path(tmp) / "run.rrd")
        t_rrd = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_video(record, Path(tmp) / "video.mp4", fps=30, width=640, height=480)
        t_video = time.perf_counter() - t0
    print(f"{sc.name} on {args.plant}, {args.duration:g} s simulated (imports {t_import:.2f} s, not counted)")
    print(f"run without outputs : {t_run:6.2f} s  (x{args.duration / t_run:.1f} real time)")
    print(f"+ rerun recording   : {t_rrd:6.2f} s  (+{100 * t_rrd / t_run:.0f} %)")
    print(f"+ video 640x480@30  : {t_video:6.2f} s  (+{100 * t_video / t_run:.0f} %)")


if __name__ == "__main__":
    main()
