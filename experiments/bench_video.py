"""Benchmark: what a video frame costs to draw, and the streaming's per-sample costs.

    python experiments/bench_video.py [--frames 300] [--size 640x480] [--captions-only]
                                      [--faults-only]

Prints, for the paper's triangle (simplified plant, 30 fps, ``"track"`` camera):

- the wall and CPU time per frame of :func:`~snake_mj.presentation.video.render_frames`
  (posing and drawing, no encoding, no captions) plain, with ``shadows=True`` and with
  ``reflections=True``;
- the same, plain, in fresh processes with ``LP_NUM_THREADS`` = 0, 1 and 2 (Mesa llvmpipe's
  rasterizer threads; the streaming worker runs with 0);
- captions (:mod:`~snake_mj.presentation.video.caption`): per frame, the plain draw, the
  numpy/Pillow captioner on the drawn frame, and MuJoCo's ``mjr_overlay`` text drawn into the
  frame before read-back (the same texts), interleaved frame by frame, and the encoding
  (wall and ffmpeg CPU per frame); the ratios are caption cost / (draw + encode);
- faults (:mod:`~snake_mj.presentation.video.fault_overlay`): per frame, posing, drawing and
  captioning the triangle with :data:`BENCH_FAULTS` (a ground patch, a locked joint on every
  robot, a push, heading noise) drawn, against the same record with ``faults=False``,
  interleaved frame by frame (``--faults-only``: this part alone);
- the OpenGL renderer that drew (``GL_RENDERER``) and the EGL device, when there is one;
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
from snake_mj.presentation.video import gl, select_gl_backend

select_gl_backend()  # before mujoco is first imported

import numpy as np  # noqa: E402

from snake_mj.core import config  # noqa: E402
from snake_mj.presentation.video import VideoStream, render_frames  # noqa: E402
from snake_mj.presentation.video.caption import record_values  # noqa: E402
from snake_mj.presentation.video.encode import Encoder, ffmpeg_exe  # noqa: E402
from snake_mj.presentation.video.protocol import message  # noqa: E402
from snake_mj.simulation.derived import link_poses  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
FPS = 30
BENCH_FAULTS = [
    {"kind": "ground", "x_min": -1.0, "x_max": 1.0, "y_min": -2.0, "y_max": 2.0, "c_t": 2.0,
     "c_n": 20.0},
    {"kind": "lock", "joint": 5, "start_s": 1.0},
    {"kind": "push", "robot": 1, "force_y_n": 1.0, "start_s": 2.0, "end_s": 8.0},
    {"kind": "noise", "field": "theta", "sigma": 0.02}]
"""The faults of the fault-drawing benchmark (every kind of geom and the caption line)."""


def _draw(record, n: int, **kw) -> tuple[float, float]:
    """Wall and CPU seconds per frame over ``n`` frames (the first, with the scene and the
    OpenGL context made, not counted)."""
    frames = render_frames(record, fps=FPS, caption=False, **kw)
    next(frames)
    w, c = time.perf_counter(), time.process_time()
    for _ in range(n - 1):
        next(frames)
    frames.close()
    return (time.perf_counter() - w) / (n - 1), (time.process_time() - c) / (n - 1)


def _overlay_texts(cap, t: float, values) -> list:
    """The captioner's texts as ``mjr_overlay`` calls (top-left title and time, bottom-left
    panel; mjr_overlay has one colour, so no colour swatches)."""
    import mujoco

    grid = mujoco.mjtGridPos
    rows = "\n".join(f"{lb}" for lb in cap.spec.labels)
    nums = "\n".join(f"{v[0]:+6.3f} {v[1]:+6.3f} {v[2]:5.3f}/{v[3]:5.3f}" for v in values)
    return [(grid.mjGRID_TOPLEFT, cap.spec.title, f"t = {t:.2f} s"),
            (grid.mjGRID_BOTTOMLEFT, "e_ct e_sync v_t/v_t,ref\n" + rows, "\n" + nums)]


def _captions(record, n: int, width: int, height: int) -> dict:
    """Per-frame seconds (wall) of the plain draw, the Pillow captioner, the draw with
    mjr_overlay, and the encoding (wall, ffmpeg CPU); the GL renderer's name."""
    from snake_mj.presentation.video import FrameRenderer, VideoScene
    from snake_mj.presentation.video.write import record_captioner

    scene = VideoScene(record, fps=FPS, width=width, height=height)
    cap = record_captioner(record, width, height, float(scene.times[-1]))
    k_n = min(n, scene.n_frames)
    plain = pil = mjr = 0.0
    kept = []
    with FrameRenderer(scene.model, width, height) as r:
        r.draw(scene.scene, scene.pose(0))  # warm-up
        gl_name = r.gl_renderer
        for k in range(1, k_n):
            cam = scene.pose(k)
            t0 = time.perf_counter()
            frame = r.draw(scene.scene, cam)
            t1 = time.perf_counter()
            cap.draw(frame, float(scene.times[k]), scene.values[k])
            t2 = time.perf_counter()
            r.draw_overlay(scene.scene, cam, _overlay_texts(cap, float(scene.times[k]),
                                                            scene.values[k]))
            t3 = time.perf_counter()
            plain, pil, mjr = plain + t1 - t0, pil + t2 - t1, mjr + t3 - t2
            if len(kept) < 120:
                kept.append(frame)
    m = k_n - 1
    with tempfile.TemporaryDirectory() as tmp:
        reps = max(1, m // len(kept))
        enc = Encoder(Path(tmp) / "v.mp4", fps=FPS, width=width, height=height, crf=23,
                      preset="ultrafast", ffmpeg=ffmpeg_exe())
        c0 = os.times()
        t0 = time.perf_counter()
        enc.start()
        for _ in range(reps):
            for f in kept:
                enc.put(f)
        enc.finish()
        e_wall = (time.perf_counter() - t0) / (reps * len(kept))
        c1 = os.times()
        e_cpu = (c1.children_user + c1.children_system - c0.children_user
                 - c0.children_system) / (reps * len(kept))
    return {"draw": plain / m, "pillow": pil / m, "mjr": mjr / m - plain / m,
            "mjr_total": mjr / m, "enc_wall": e_wall, "enc_cpu": e_cpu, "gl": gl_name,
            "frames": m}


def _faults(record, n: int, width: int, height: int) -> dict:
    """Per-frame wall seconds of pose + draw + caption with the record's faults drawn and
    with ``faults=False``, interleaved frame by frame (two scenes, two renderers)."""
    from snake_mj.presentation.video import FrameRenderer, VideoScene
    from snake_mj.presentation.video.write import record_captioner

    sides = []
    for drawn in (True, False):
        scene = VideoScene(record, fps=FPS, width=width, height=height, faults=drawn)
        cap = record_captioner(record, width, height, float(scene.times[-1]),
                               faults=scene.faults is not None)
        sides.append((scene, cap, FrameRenderer(scene.model, width, height)))
    spent = [0.0, 0.0]
    k_n = min(n, sides[0][0].n_frames)
    try:
        for k in range(k_n):
            for i, (scene, cap, r) in enumerate(sides):
                t0 = time.perf_counter()
                frame = r.draw(scene.scene, scene.pose(k))
                cap.draw(frame, float(scene.times[k]), scene.values[k], scene.fault_line(k))
                if k:  # the first frame (uploads, caches) not counted
                    spent[i] += time.perf_counter() - t0
    finally:
        for _, _, r in sides:
            r.close()
    fm = sides[0][0].faults
    return {"drawn": spent[0] / (k_n - 1), "off": spent[1] / (k_n - 1), "frames": k_n - 1,
            "geoms": (len(fm.patches), len(fm.joints), len(fm.pushes))}


def _print_faults(sc, n: int, width: int, height: int) -> None:
    data = config.to_dict(sc)
    faulted = config.from_dict({**data, "faults": BENCH_FAULTS})
    record = simulate(faulted, plant="simplified", duration=(n - 1) / FPS)
    f = _faults(record, n, width, height)
    p, j, a = f["geoms"]
    print(f"faults, {f['frames']} frames, {p} patch, {j} joint markers, {a} arrow, per frame "
          f"(wall, pose + draw + caption):")
    print(f"  faults off (faults=False): {1e3 * f['off']:6.2f} ms")
    print(f"  faults drawn             : {1e3 * f['drawn']:6.2f} ms "
          f"(+{1e3 * (f['drawn'] - f['off']):.2f} ms, "
          f"{100 * (f['drawn'] / f['off'] - 1):+.1f} %)")


def _print_captions(record, n: int, width: int, height: int) -> None:
    c = _captions(record, n, width, height)
    base = c["draw"] + c["enc_cpu"]
    print(f"captions, {c['frames']} frames, renderer {c['gl']!r}, per frame (wall):")
    print(f"  draw (no caption)      : {1e3 * c['draw']:6.2f} ms")
    print(f"  encode (ultrafast)     : {1e3 * c['enc_wall']:6.2f} ms wall, "
          f"{1e3 * c['enc_cpu']:6.2f} ms ffmpeg CPU")
    print(f"  + Pillow captioner     : {1e3 * c['pillow']:6.2f} ms "
          f"= {100 * c['pillow'] / base:4.1f} % of draw + encode")
    print(f"  + mjr_overlay text     : {1e3 * c['mjr']:6.2f} ms "
          f"= {100 * c['mjr'] / base:4.1f} % of draw + encode "
          f"(draw with it {1e3 * c['mjr_total']:.2f} ms)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    ap.add_argument("--draw-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--faults-only", action="store_true",
                    help="only the fault drawing's per-frame cost (and the renderer)")
    ap.add_argument("--captions-only", action="store_true",
                    help="only the captions' and encoding's per-frame costs (and the renderer)")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    sc = config.load(HERE / "paper_formation.toml")
    record = simulate(sc, plant="simplified", duration=(args.frames - 1) / FPS)
    kw = dict(width=width, height=height)
    if args.draw_only:  # the child of the LP_NUM_THREADS comparison
        print(json.dumps(_draw(record, args.frames, **kw)))
        return
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")
    print(f"OpenGL: MUJOCO_GL={os.environ.get('MUJOCO_GL')}, MUJOCO_EGL_DEVICE_ID="
          f"{os.environ.get('MUJOCO_EGL_DEVICE_ID')}, EGL devices {list(gl.egl_devices())}")
    if args.captions_only or args.faults_only:
        if args.captions_only:
            _print_captions(record, args.frames, width, height)
        if args.faults_only:
            _print_faults(sc, args.frames, width, height)
        print(f"load average after: {load_average()}")
        return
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

    _print_captions(record, args.frames, width, height)
    _print_faults(sc, args.frames, width, height)
    poses, px, py = link_poses(record)[0], record["px"][0], record["py"][0]
    values = record_values(record, np.array([0]))[0]  # the caption panel's (R, 4)
    size = len(message(("f", 0, np.asarray(poses, float), np.stack([px, py], -1), values)))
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
