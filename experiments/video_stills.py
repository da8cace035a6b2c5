"""The video stills of README and docs/outputs.md, taken from real videos: frames decoded
from the MP4s that ``snake-mj demo`` and ``snake-mj transfer --video`` write for the paper's
triangle.

    python experiments/video_stills.py [--t 60] [--out docs/img]

Writes ``demo_video.png`` (a frame of ``out/demo/video.mp4``: MuJoCo, captions on) and
``transfer_video.png`` (a frame of the transfer's ``video.mp4``: the simplified run's snakes as
ghosts over MuJoCo's), both at simulated time ``--t`` [s] (default 60: the runs' end). The
runs go to a temporary directory; only the PNGs are kept.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from snake_mj.presentation.video import select_gl_backend

select_gl_backend()  # before mujoco is first imported

import mediapy  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from snake_mj import cli  # noqa: E402
from snake_mj.presentation.notebook import use_project_ffmpeg  # noqa: E402

HERE = Path(__file__).resolve().parent
FPS = 30


def frame_at(path: Path, t: float) -> np.ndarray:
    """The frame of the MP4 at ``path`` nearest time ``t`` [s] (the last if it is shorter),
    decoded by mediapy (frames read one at a time, up to that one)."""
    use_project_ffmpeg()
    frame = None
    with mediapy.VideoReader(path) as reader:
        k = round(t * reader.fps)
        for i, image in enumerate(reader):
            frame = image
            if i >= k:
                break
    return np.asarray(frame)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t", type=float, default=60.0, help="simulated time of the still [s]")
    ap.add_argument("--out", type=Path, default=HERE.parent / "docs" / "img")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    config = str(HERE / "paper_formation.toml")
    with tempfile.TemporaryDirectory() as tmp:
        demo, tr = Path(tmp) / "demo", Path(tmp) / "transfer"
        assert cli.main(["demo", "--out", str(demo), "--no-rrd", "--no-figures", "--quiet"]) == 0
        assert cli.main(["transfer", config, "--video", "--out", str(tr), "--quiet"]) == 0
        for name, video in (("demo_video.png", demo / "video.mp4"),
                            ("transfer_video.png", tr / "video.mp4")):
            Image.fromarray(frame_at(video, args.t)).save(args.out / name)
            print(f"wrote {args.out / name} (t = {args.t:g} s of {video.name})")


if __name__ == "__main__":
    main()
