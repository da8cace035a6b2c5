"""Benchmark: the video's own ffmpeg pipe encoder against ``mediapy.VideoWriter``, same frames.

    python experiments/bench_encoder.py [--frames 600] [--repeat 3] [--size 640x480]
                                        [--preset ultrafast] [--crf 23]

Renders ``--frames`` frames of the paper's triangle (simplified plant, 30 fps, ``"track"``
camera) and encodes them to H.264 MP4 both ways with the same ffmpeg binary
(:func:`snake_mj.presentation.video.ffmpeg_exe`: ``$SNAKE_MJ_FFMPEG`` or imageio-ffmpeg's)
and the same x264 settings (crf, preset, ``ENCODER_THREADS`` threads, ``+faststart``):

- encode only: the frames rendered once beforehand, held in memory (RGB), fed to
  ``snake_mj.presentation.video.encode.Encoder`` (``own``: a writer thread feeding ffmpeg's
  stdin), to ``mediapy.VideoWriter.add_image`` from the caller's thread (``mediapy``) and
  from a writer thread behind a queue of 8 frames, as the own encoder has (``mediapy-thread``);
- render + encode: :func:`~snake_mj.presentation.video.write_video` against the same frames
  from :func:`~snake_mj.presentation.video.render_frames` fed to ``mediapy.VideoWriter`` both
  ways: what encoding costs where the video draws its frames.

The three take turns ``--repeat`` times (a different one first each time); medians of the
wall time, the CPU time (encode only: ffmpeg's; render + encode: this process's and
ffmpeg's) and the file size are printed, with the ratios to ``own``: of the medians, and
the median of each round's ratio (a round's three run back to back, under about the same
load). The load average is printed before and after. Results: docs/video.md, *Encoding*.
"""

from __future__ import annotations

import argparse
import os
import queue
import resource
import statistics
import tempfile
import threading
import time
from pathlib import Path

from benchlib import load_average  # noqa: E402
from snake_mj.presentation.video import select_gl_backend

select_gl_backend()  # before mujoco is first imported

import mediapy  # noqa: E402

from snake_mj.core import config  # noqa: E402
from snake_mj.presentation.video import ffmpeg_exe, render_frames, write_video  # noqa: E402
from snake_mj.presentation.video.encode import ENCODER_THREADS, Encoder  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
FPS = 30


def _cpu(children_only: bool) -> float:
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    s = resource.getrusage(resource.RUSAGE_SELF)
    return c.ru_utime + c.ru_stime + (0.0 if children_only else s.ru_utime + s.ru_stime)


def _mediapy_writer(path: Path, *, width: int, height: int, crf: int, preset: str):
    args = ["-preset", preset, "-threads", str(ENCODER_THREADS), "-movflags", "+faststart"]
    return mediapy.VideoWriter(path, (height, width), fps=FPS, crf=crf, ffmpeg_args=args)


def _mediapy(path: Path, frames, **kw) -> None:
    with _mediapy_writer(path, **kw) as writer:
        for frame in frames:
            writer.add_image(frame)


def _mediapy_thread(path: Path, frames, **kw) -> None:
    """``add_image`` in a writer thread, fed through a queue of 8 frames (as ``Encoder``)."""
    pending: queue.Queue = queue.Queue(maxsize=8)
    failed: list = []

    def pump(writer) -> None:
        try:
            while (frame := pending.get()) is not None:
                writer.add_image(frame)
        except BaseException as exc:  # noqa: BLE001 - raised below
            failed.append(exc)

    with _mediapy_writer(path, **kw) as writer:
        thread = threading.Thread(target=pump, args=(writer,), daemon=True)
        thread.start()
        for frame in frames:
            if failed:
                break
            pending.put(frame)
        pending.put(None)
        thread.join()
    if failed:
        raise failed[0]


def _own(path: Path, frames, *, width: int, height: int, crf: int, preset: str) -> None:
    enc = Encoder(path, fps=FPS, width=width, height=height, crf=crf, preset=preset,
                  ffmpeg=ffmpeg_exe()).start()
    for frame in frames:
        enc.put(frame)
    enc.finish()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    ap.add_argument("--preset", default="ultrafast")
    ap.add_argument("--crf", type=int, default=23)
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    enc_kw = dict(width=width, height=height, crf=args.crf, preset=args.preset)
    print(f"load average before: {load_average()} ({os.cpu_count()} CPUs)")
    mediapy.set_ffmpeg(ffmpeg_exe())
    sc = config.load(HERE / "paper_formation.toml")
    record = simulate(sc, plant="simplified", duration=(args.frames - 1) / FPS)
    video_kw = dict(fps=FPS, width=width, height=height)
    t = time.perf_counter()
    frames = list(render_frames(record, **video_kw))
    print(f"{len(frames)} frames {width}x{height} rendered in {time.perf_counter() - t:.2f} s; "
          f"ffmpeg {ffmpeg_exe()}; crf {args.crf}, preset {args.preset}, "
          f"{ENCODER_THREADS} x264 thread(s)")

    cases = {
        ("encode only", "own"): lambda p: _own(p, frames, **enc_kw),
        ("encode only", "mediapy"): lambda p: _mediapy(p, frames, **enc_kw),
        ("encode only", "mediapy-thread"): lambda p: _mediapy_thread(p, frames, **enc_kw),
        ("render + encode", "own"): lambda p: write_video(record, p, preset=args.preset,
                                                          crf=args.crf, **video_kw),
        ("render + encode", "mediapy"): lambda p: _mediapy(
            p, render_frames(record, **video_kw), **enc_kw),
        ("render + encode", "mediapy-thread"): lambda p: _mediapy_thread(
            p, render_frames(record, **video_kw), **enc_kw),
    }
    who_all = ("own", "mediapy", "mediapy-thread")
    got: dict = {key: [] for key in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(max(args.repeat, 1)):
            for key in sorted(cases, key=lambda k: (k[0], (who_all.index(k[1]) - i) % 3)):
                fn = cases[key]
                path = Path(tmp) / f"{key[1]}.mp4"
                children_only = key[0] == "encode only"
                c, w = _cpu(children_only), time.perf_counter()
                fn(path)
                got[key].append((time.perf_counter() - w, _cpu(children_only) - c,
                                 path.stat().st_size))
    med = statistics.median
    for what in ("encode only", "render + encode"):
        row = {}
        for who in who_all:
            runs = got[(what, who)]
            row[who] = med(r[0] for r in runs)
            print(f"{what:15s} {who:14s}: {row[who]:6.2f} s  cpu {med(r[1] for r in runs):6.2f} s"
                  f"  {med(r[2] for r in runs) / 1e6:6.2f} MB"
                  f"  [runs: {', '.join(f'{r[0]:.2f}' for r in runs)}]")
        paired = {who: med(a[0] / b[0] for a, b in zip(got[(what, who)], got[(what, "own")]))
                  for who in who_all[1:]}
        print(f"{what:15s} mediapy / own: {row['mediapy'] / row['own']:.2f} "
              f"(paired by round: {paired['mediapy']:.2f}), mediapy-thread / own: "
              f"{row['mediapy-thread'] / row['own']:.2f} (paired: {paired['mediapy-thread']:.2f})")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
