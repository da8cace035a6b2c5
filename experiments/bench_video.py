"""Benchmark: what a video frame costs to draw, and the streaming's per-sample costs.

    python experiments/bench_video.py [--frames 300] [--size 640x480]

Prints, for the paper's triangle (simplified plant, 30 fps, ``"track"`` camera):

- the wall and CPU time per frame of :func:`~snake_mj.presentation.video.render_frames`
  (posing and drawing, no encoding) plain, with ``shadows=True`` and with
  ``reflections=True``;
- the same, plain, in fresh processes with ``LP_NUM_THREADS`` = 0, 1 and 2 (Mesa llvmpipe's
  rasterizer threads; the streaming worker runs with 0);
- the size of one frame message a :class:`~snake_mj.presentation.video.VideoStream` sends its
  worker, and the time its observer takes for a sample that makes no frame.

CPU times are this process's (or the child's) user + system time. The load average is
printed before and after: other processes on the machine change every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

from benchlib import load_average  # noqa: E402
from snake_mj.presentation.video import select_gl_backend

select_gl_backend()  # before mujoco is first imported

import numpy as np  # noqa: E402

from snake_mj.core import config  # noqa: E402
from snake_mj.presentation.video import VideoStream, render_frames  # noqa: E402
from snake_mj.presentation.video.protocol import message  # noqa: E402
from snake_mj.simulation.derived import link_poses  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
FPS = 30


def _draw(record, n: int, **kw) -> tuple[float, float]:
    """Wall and CPU seconds per frame over ``n`` frames (the first, with the scene and the
    OpenGL context made, not counted)."""
    frames = render_frames(record, fps=FPS, **kw)
    next(frames)
    w, c = time.perf_counter(), time.process_time()
    for _ in range(n - 1):
        next(frames)
    frames.close()
    return (time.perf_counter() - w) / (n - 1), (time.process_time() - c) / (n - 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    ap.add_argument("--draw-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    sc = config.load(HERE / "paper_formation.toml")
    record = simulate(sc, plant="simplified", duration=(args.frames - 1) / FPS)
    kw = dict(width=width, height=height)
    if args.draw_only:  # the child of the LP_NUM_THREADS comparison
        print(json.dumps(_draw(record, args.frames, **kw)))
        return
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")
    print(f"{args.frames} frames {width}x{height}, per frame (wall / cpu):")
    plain = _draw(record, args.frames, **kw)
    for name, extra in (("plain", None), ("shadows", {"shadows": True}),
                        ("reflections", {"reflections": True})):
        w, c = plain if extra is None else _draw(record, args.frames, **kw, **extra)
        print(f"  {name:12s}: {1e3 * w:6.2f} ms / {1e3 * c:6.2f} ms"
              f"   (x{w / plain[0]:.1f} wall)")
    for n in ("0", "1", "2"):
        out = subprocess.run([sys.executable, __file__, "--draw-only", "--frames",
                              str(args.frames), "--size", args.size],
                             env=dict(os.environ, LP_NUM_THREADS=n), check=True,
                             capture_output=True, text=True).stdout
        w, c = json.loads(out.splitlines()[-1])
        print(f"  LP_NUM_THREADS={n}: {1e3 * w:6.2f} ms / {1e3 * c:6.2f} ms")

    poses, px, py = link_poses(record)[0], record["px"][0], record["py"][0]
    size = len(message(("f", 0, np.asarray(poses, float), np.stack([px, py], -1))))
    print(f"frame message: {size} bytes ({poses.shape[0]} robots x {poses.shape[1]} links)")
    seen = []
    simulate(sc, plant="simplified", duration=0.1, observers=[seen.append])
    with tempfile.TemporaryDirectory() as tmp:
        stream = VideoStream(sc, Path(tmp) / "v.mp4")  # not started: it takes no frames
        stream(seen[0])
        n = 200_000
        t = timeit.timeit(lambda: stream(seen[1]), number=n) / n
    print(f"observer, a sample that makes no frame: {1e9 * t:.0f} ns (incl. the lambda call)")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
