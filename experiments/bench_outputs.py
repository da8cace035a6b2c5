"""Benchmark: what the outputs cost on the 60 s MuJoCo triangle.

    python experiments/bench_outputs.py [--plant mujoco] [--duration 60] [--repeat 3]
                                        [--camera track|top] [--no-post-video]

Prints the wall time of the run without outputs, then, each as a share of it:

- the rerun recording, written from the record after the run (``write_rrd``), and its size;
- the 640x480, 30 fps video streamed during the run (``VideoStream``): the run with the
  stream observing it plus the final flush (``close()``: the frames of the last 3 s and
  the end of encoding), minus the run without outputs;
- for reference, the same video rendered and encoded after the run (``write_video``).

With ``--repeat N`` the runs without outputs and with the stream alternate N times and the
medians are reported (the machine's speed drifts). Each line also gives the CPU seconds
used (this process and its children: the streaming worker and ffmpeg), which other load
changes less than wall times. Goals (issue 4): recording < 10 %, video < 100 %. The imports
of rerun and of the renderer are done (and timed) before, so the figures are the per-run
costs; the streamed video's worker start (a fresh interpreter importing mujoco) is part of
its cost. The load average is printed before and after: other processes on the machine
change every figure.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from benchlib import load_average  # noqa: E402
from snake_mj.presentation.video import select_gl_backend

select_gl_backend()  # before mujoco is first imported

from snake_mj.core import config  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent


def _cpu() -> float:
    """CPU seconds (user + system) of this process and its waited-for children."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _timed(fn):
    w, c = time.perf_counter(), _cpu()
    out = fn()
    return time.perf_counter() - w, _cpu() - c, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="mujoco", choices=("simplified", "mujoco"))
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--config", type=Path, default=HERE / "paper_formation.toml")
    ap.add_argument("--camera", default="track", choices=("track", "top"))
    ap.add_argument("--repeat", type=int, default=1, help="alternate the runs N times")
    ap.add_argument("--nice", type=int, default=0, help="niceness of the streaming worker")
    ap.add_argument("--max-lag", type=float, default=1.0,
                    help="VideoStream max_lag [s]; negative: None (the run never waits)")
    ap.add_argument("--no-post-video", dest="post_video", action="store_false",
                    help="skip the reference write_video after the run")
    args = ap.parse_args()
    sc = config.load(args.config).replace(**{"simulation.duration": args.duration})
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")

    t0 = time.perf_counter()
    from snake_mj.presentation.rrd import write_rrd
    from snake_mj.presentation.video import VideoStream, write_video
    t_import = time.perf_counter() - t0
    simulate(sc, plant=args.plant, duration=1.0)  # warm-up: model build, caches
    video_kw = dict(fps=30, width=640, height=480, camera=args.camera)

    runs, streams, stats = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(max(args.repeat, 1)):
            wall, cpu, record = _timed(lambda: simulate(sc, plant=args.plant))
            runs.append((wall, cpu))

            def streamed():
                lag = None if args.max_lag < 0 else args.max_lag
                with VideoStream(sc, Path(tmp) / "streamed.mp4", nice=args.nice,
                                 max_lag=lag, **video_kw) as stream:
                    t = time.perf_counter()
                    simulate(sc, plant=args.plant, observers=[stream])
                    t_sim = time.perf_counter() - t
                    stream.close()
                return t_sim, dict(stream.stats, run_waited_s=stream.waited_s)

            wall, cpu, (t_sim, st) = _timed(streamed)
            streams.append((wall, cpu, t_sim))
            stats.append(st)
        t_rrd, c_rrd, rrd_path = _timed(lambda: write_rrd(record, Path(tmp) / "run.rrd"))
        rrd_mb = rrd_path.stat().st_size / 1e6
        post = None
        if args.post_video:
            post = _timed(lambda: write_video(record, Path(tmp) / "video.mp4", **video_kw))[:2]

    med = statistics.median
    t_run, c_run = med(r[0] for r in runs), med(r[1] for r in runs)
    t_str, c_str = med(s[0] for s in streams), med(s[1] for s in streams)
    t_sim = med(s[2] for s in streams)

    def share(extra: float, cpu: float) -> str:
        return f"{extra:+6.2f} s  ({100 * extra / t_run:+4.0f} %)  cpu {cpu:+6.2f} s"

    n = len(runs)
    print(f"{sc.name} on {args.plant}, {args.duration:g} s simulated, "
          f"{'median of ' + str(n) if n > 1 else '1 run'} "
          f"(imports {t_import:.2f} s, not counted)")
    print(f"run without outputs        : {t_run:6.2f} s  (x{args.duration / t_run:.1f} real time)"
          f"   cpu {c_run:6.2f} s   [runs: {', '.join(f'{r[0]:.2f}' for r in runs)}]")
    print(f"+ rerun recording (after)  : {share(t_rrd, c_rrd)}   [{rrd_mb:.1f} MB, "
          f"{1e3 * rrd_mb / args.duration:.0f} kB per simulated s]")
    print(f"+ video streamed, {args.camera:5s}    : {share(t_str - t_run, c_str - c_run)}"
          f"   [run with stream {t_sim:.2f} s + flush {t_str - t_sim:.2f} s = {t_str:.2f} s;"
          f" runs: {', '.join(f'{s[0]:.2f}' for s in streams)}]")
    last = stats[-1]
    print("  worker [s after start]   : " + ", ".join(
        f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in last.items()))
    if post is not None:
        print(f"  (video after the run     : {share(*post)})")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
