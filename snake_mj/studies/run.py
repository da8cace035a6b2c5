"""One run with its outputs: simulate a scenario and write every requested file safely.

:func:`run` is what ``snake-mj run`` and ``snake-mj demo`` do, for scripts and notebooks: the
video rendered while the run goes, an optional progress bar, and every sink fed from the one
record into a staging directory that replaces the earlier run's files only at the end
(:class:`~snake_mj.core.output_dir.OutputDir`). :func:`write_outputs` feeds the sinks from a
record that already exists.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from snake_mj.core.fault_config import check_plant
from snake_mj.analysis.metrics import compute_metrics
from snake_mj.control.base import Controller
from snake_mj.core import config as cfg
from snake_mj.core.output_dir import ERROR_LOG, OutputDir, write_json, write_text
from snake_mj.presentation.figures import FIGURE_FORMATS, run_figure_files
from snake_mj.presentation.progress import progress_bar
from snake_mj.presentation.video.cameras import CAMERAS
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, make_controller, simulate

log = logging.getLogger(__name__)

MAX_FPS = 240.0
"""Upper bound of the video frame rate [1/s]."""
MAX_FRAMES = 200_000
"""Upper bound of a video's frames (duration x fps + 1): about 1.9 h of simulated time at 30 fps."""
SIZE_RANGE = (16, 4096)
"""Allowed video width and height [px]."""


@dataclass(frozen=True)
class OutputOptions:
    """Which sinks a run feeds besides metrics, arrays and the resolved config.

    Attributes:
      rrd: write the rerun recording ``run.rrd``.
      video: write ``video.mp4`` (``camera``, ``fps`` [1/s], ``size`` (width, height) [px],
        ``caption``: scenario, plant, time and the robots' errors drawn into the frames).
      figures: write the figure set under ``figures/`` in ``figure_format`` (png, pdf, svg).
    """

    rrd: bool = True
    video: bool = True
    figures: bool = True
    camera: str = "track"
    fps: float = 30.0
    size: tuple[int, int] = (640, 480)
    figure_format: str = "png"
    caption: bool = True

    def __post_init__(self):
        if self.camera not in CAMERAS:
            raise cfg.ConfigError(f"camera = {self.camera!r}: one of {', '.join(CAMERAS)}")
        if not (isinstance(self.fps, (int, float)) and 0 < self.fps <= MAX_FPS):
            raise cfg.ConfigError(f"fps = {self.fps!r}: allowed range is (0, {MAX_FPS:g}]")
        lo, hi = SIZE_RANGE
        if not (len(self.size) == 2 and all(isinstance(v, int) and lo <= v <= hi for v in self.size)):
            raise cfg.ConfigError(f"size = {self.size!r}: (width, height), each in [{lo}, {hi}]")
        if self.figure_format not in FIGURE_FORMATS:
            raise cfg.ConfigError(f"figure_format = {self.figure_format!r}: one of "
                                  f"{', '.join(FIGURE_FORMATS)}")

    def check(self, scenario: cfg.Scenario) -> None:
        """ConfigError when these outputs cannot be made for ``scenario`` (a video too long)."""
        frames = int(scenario.simulation.duration * self.fps) + 1
        if self.video and frames > MAX_FRAMES:
            raise cfg.ConfigError(f"fps = {self.fps:g}: the video would have {frames} frames over "
                                  f"{scenario.simulation.duration:g} s (at most {MAX_FRAMES}); "
                                  "lower the frame rate or write no video")


def planned_files(opts: OutputOptions) -> list[str]:
    """What :func:`write_outputs` writes with ``opts`` (relative paths), for the clash check."""
    names = ["scenario.toml", "timeseries.npz", "metrics.json"]
    if opts.rrd:
        names.append("run.rrd")
    if opts.figures:
        names += [f"figures/{name}" for name in run_figure_files(opts.figure_format)]
    if opts.video:
        names.append("video.mp4")
    return names


def write_error_log(record: RunRecord, stage: Path) -> list[str]:
    """``error.log`` with the failure and the traceback of an exception, when there is one."""
    trace = record.meta.get("traceback")
    if not trace:
        return []
    write_text(stage / ERROR_LOG, f"{record.meta.get('failure')}\n\n{trace}")
    return [ERROR_LOG]


def write_outputs(record: RunRecord, stage: Path, opts: OutputOptions, *,
                  video=None) -> tuple[dict, list[str], list[str]]:
    """Feed every requested sink from the one record, in ``stage``; return (metrics, the
    files written relative to ``stage``, errors of sinks that failed).

    A run that did not complete (divergence, exception, Ctrl-C) still gets its metrics,
    arrays, recording and figures; a run that failed (divergence, exception) gets its video
    rendered from the record, up to where it stopped, its last frames captioned with when and
    why (an interrupted run gets none: it was asked to stop). A sink that fails, or is interrupted, does not stop the others: its error is
    returned, and recorded in metrics.json (``output_errors``), which is written last.

    ``video``: a :class:`~snake_mj.presentation.video.VideoStream` that watched the run (rendering
    during it); it is closed after the other sinks, so that its last frames are drawn while
    they write (aborted for a run that did not complete). Without one (and for a run with
    faults, whose video draws them from the record) the video is rendered from the record.
    """
    complete = record.meta.get("completed", True)
    interrupted = record.meta.get("failure_signal") == "interrupted"
    if video is not None and not (opts.video and complete):
        video.abort()  # no video for this run: stop the worker before writing the rest
    write_text(stage / "scenario.toml", cfg.dumps_toml(record.scenario))
    record.save(stage / "timeseries.npz")
    written = ["scenario.toml", "timeseries.npz", *write_error_log(record, stage)]
    errors: list[str] = []
    stopped = []

    def sink(name, fn):
        if stopped:  # asked to stop: no more slow sinks (the cheap files are already there)
            errors.append(f"{name}: skipped after the interruption")
            if video is not None:
                video.abort()
            return
        try:
            for p in fn():
                written.append(Path(p).relative_to(stage).as_posix())
        except Exception as exc:  # noqa: BLE001 - one failed sink does not cost the others
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
        except KeyboardInterrupt as exc:  # Ctrl-C or a signal while it wrote: the rest is kept
            errors.append(f"{name}: interrupted ({str(exc) or 'SIGINT'})")
            stopped.append(name)

    if opts.rrd:
        from snake_mj.presentation.rrd import write_rrd
        sink("run.rrd", lambda: [write_rrd(record, stage / "run.rrd")])
    if opts.figures:
        from snake_mj.presentation.figures import plot_run
        sink("figures", lambda: plot_run(record, stage / "figures", fmt=opts.figure_format))
    if opts.video:
        if interrupted or len(record.t) == 0:
            log.warning("video skipped: %s", "the run was interrupted" if interrupted
                        else "the run has no samples")
        elif video is not None and complete:
            sink("video.mp4", lambda: [video.close()])
        else:  # no stream, or a failed run's (aborted): rendered from the record
            from snake_mj.presentation.video import write_video
            sink("video.mp4", lambda: [write_video(record, stage / "video.mp4", fps=opts.fps,
                                                   width=opts.size[0], height=opts.size[1],
                                                   camera=opts.camera, caption=opts.caption)])
    metrics = compute_metrics(record)
    if errors:
        metrics["output_errors"] = errors
    write_json(metrics, stage / "metrics.json")
    written.append("metrics.json")
    return metrics, written, errors


@dataclass
class RunResult:
    """What :func:`run` made.

    Attributes:
      record: the run's arrays (partial when the run failed).
      metrics: the ``metrics.json`` contract.
      out: the output directory; files: the paths written there, in order.
      errors: sinks that could not write (each ``"<file>: <error>"``).
    """

    record: RunRecord
    metrics: dict[str, Any]
    out: Path
    files: list[Path] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    @property
    def completed(self) -> bool:
        """The run ran its whole duration."""
        return bool(self.metrics["completed"])

    @property
    def ok(self) -> bool:
        """Completed, and every requested file written."""
        return self.completed and not self.errors

    def show_video(self, *, width: int | None = None, title: str | None = None,
                   return_html: bool = False) -> str | None:
        """Show the run's video inline in a notebook (mediapy): the ``video.mp4`` it wrote,
        as encoded, or, when it wrote none, one rendered from the record at the video's
        defaults (:mod:`snake_mj.presentation.notebook`, whose ``show_video(self.record,
        ...)`` takes the frame size, rate and camera); ``width`` [px]: shown this wide."""
        from snake_mj.presentation import notebook

        video = self.out / "video.mp4"
        if video in self.files and video.is_file():
            return notebook.show_video_file(video, width=width, title=title,
                                            return_html=return_html)
        kw = {} if width is None else {"width": width, "height": int(width) * 3 // 4 // 2 * 2}
        return notebook.show_video(self.record, title=title, return_html=return_html, **kw)

    def show_stills(self, **kwargs) -> str | None:
        """Show frames of the run inline in a notebook (mediapy; by default 4 from start to
        end, top camera); ``kwargs`` as :func:`snake_mj.presentation.notebook.show_stills`."""
        from snake_mj.presentation import notebook

        return notebook.show_stills(self.record, **kwargs)


def failure_note(record: RunRecord, out: Path, what: str = "run") -> str:
    """One line saying why a run failed and where its traceback is."""
    where = f"; traceback in {out / ERROR_LOG}" if record.meta.get("traceback") else ""
    return f"{what} failed: {record.meta['failure']}{where}; writing what ran"


def run(scenario: cfg.Scenario | str | Path, *, out: str | Path, plant: str = "simplified",
        outputs: OutputOptions | None = None, controller: Controller | None = None,
        search: Iterable[str | Path] = (), force: bool = False,
        progress: bool = False) -> RunResult:
    """Simulate ``scenario`` on ``plant`` and write its outputs into ``out``.

    Args:
      scenario: a Scenario or the path of a scenario TOML file.
      out: the output directory (created; an earlier snake_mj run's files there are replaced
        at the end, anyone else's are refused unless ``force``).
      plant: ``"simplified"`` or ``"mujoco"``.
      outputs: which files besides metrics, arrays and config (default all, PNG figures).
      controller: a controller instance (default: the scenario's ``controller``, looked up in
        ``search`` first, then on the Python path).
      progress: show a progress bar on a terminal.

    Returns a :class:`RunResult`; a run that fails (divergence, an exception in the run,
    Ctrl-C) is written and returned too (``result.completed`` is False). Raises ConfigError
    for bad input before anything is written.
    """
    sc = cfg.load(scenario) if isinstance(scenario, (str, Path)) else scenario
    opts = outputs if outputs is not None else OutputOptions()
    opts.check(sc)
    check_plant(sc, plant)   # a fault with no meaning on the plant: before anything is written
    if controller is None:  # a user's controller that fails to load is bad input
        controller = make_controller(sc, [str(s) for s in search])
    out_dir = OutputDir(Path(out), planned=planned_files(opts), force=force)
    video = None
    with out_dir as stage:
        try:
            # drawn while the run goes, by a worker process; a run with faults gets its video
            # from the record after the run, which draws them (the stream has no fault data)
            if opts.video and not sc.faults:
                from snake_mj.presentation.video import VideoStream
                try:  # the run never waits for it when files follow: its backlog is drawn meanwhile
                    video = VideoStream(sc, stage / "video.mp4", fps=opts.fps,
                                        width=opts.size[0], height=opts.size[1], camera=opts.camera,
                                        max_lag=None if opts.rrd or opts.figures else 1.0,
                                        caption=opts.caption,
                                        plant=plant if isinstance(plant, str) else "simplified")
                except ValueError as exc:
                    raise cfg.ConfigError(f"video: {exc}") from None
                video.start()
            with progress_bar(sc.simulation.duration, enabled=progress) as bar:
                try:
                    record = simulate(sc, plant=plant, controller=controller, progress=bar,
                                      observers=[video] if video is not None else ())
                except RunFailed as exc:
                    record = exc.record
                    log.warning(failure_note(record, out_dir.path))
            metrics, written, errors = write_outputs(record, stage, opts, video=video)
            for e in errors:
                log.error("could not write %s", e)
            paths = out_dir.commit(written, completed=bool(metrics["completed"]))
        finally:
            if video is not None:
                video.abort()  # nothing once closed; on any error: no worker, no partial file
    return RunResult(record, metrics, out_dir.path, paths, errors)
