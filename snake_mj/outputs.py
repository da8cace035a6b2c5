"""Writing a run's files: the output directory, the resolved config, arrays and metrics.

Rules every writer here keeps: nothing is written before the inputs are validated; each file
is written under a temporary name and renamed into place, so a reader never sees half a file;
an output directory holds exactly one run's files (files a previous run left are removed
first).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from . import config as cfg
from .metrics import compute_metrics, write_json
from .record import RunRecord

RUN_FILES = ("metrics.json", "timeseries.npz", "scenario.toml", "gait.json", "run.rrd",
             "video.mp4", "transfer.json", "transfer.md", "timeseries_simplified.npz",
             "timeseries_mujoco.npz")
"""Files snake_mj writes into a run directory (figures go to ``figures/``)."""


def prepare_dir(path: str | Path) -> Path:
    """Create ``path`` and remove the files an earlier run left there."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise cfg.ConfigError(f"--out {path}: exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:
        for p in (path / name, path / (name + ".part")):
            if p.exists():
                p.unlink()
    figures = path / "figures"
    if figures.is_dir():
        for p in figures.glob("*.png"):
            p.unlink()
    return path


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_run(record: RunRecord, out_dir: Path) -> dict:
    """Write ``scenario.toml``, ``timeseries.npz`` and ``metrics.json``; return the metrics."""
    write_text(out_dir / "scenario.toml", cfg.dumps_toml(record.scenario))
    record.save(out_dir / "timeseries.npz")
    metrics = compute_metrics(record)
    write_json(metrics, out_dir / "metrics.json")
    return metrics


@dataclass(frozen=True)
class OutputOptions:
    """Which sinks a run feeds besides metrics, arrays and the resolved config."""

    rrd: bool = True
    video: bool = True
    figures: bool = True
    camera: str = "track"
    fps: float = 30.0
    size: tuple[int, int] = (640, 480)


def write_outputs(record: RunRecord, out_dir: Path, opts: OutputOptions, *,
                  video=None) -> tuple[dict, list[Path]]:
    """Feed every requested sink from the one record; return (metrics, written paths).

    A run that did not complete (divergence, Ctrl-C) still gets its metrics, arrays,
    recording and figures; its video is skipped (no half-run video under the final name).

    ``video``: a :class:`~snake_mj.sinks.video.VideoStream` that watched the run (rendering
    during it); it is closed last, so that its last frames are drawn while the other files
    are written (aborted for a run that did not complete). Without one the video is rendered
    from the record.
    """
    complete = record.meta.get("completed", True)
    if video is not None and not (opts.video and complete):
        video.abort()  # no video for this run: stop the worker before writing the rest
    metrics = write_run(record, out_dir)
    written = [out_dir / n for n in ("metrics.json", "timeseries.npz", "scenario.toml")]
    if opts.rrd:
        from .sinks.rerun_sink import write_rrd
        written.append(write_rrd(record, out_dir / "run.rrd"))
    if opts.figures:
        from .figures import plot_run
        written.extend(plot_run(record, out_dir / "figures"))
    if opts.video:
        if not complete:
            print("snake-mj: video skipped: the run did not complete", file=sys.stderr)
        elif video is not None:
            written.append(video.close())
        else:
            from .sinks.video import write_video
            written.append(write_video(record, out_dir / "video.mp4", fps=opts.fps,
                                       width=opts.size[0], height=opts.size[1], camera=opts.camera))
    return metrics, written
