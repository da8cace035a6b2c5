"""The paper's figures (section 8, Figs 3-11): the two runs on the simplified plant, saved,
then plotted from the saved records with the paper's captions, quoted as the paper's
(``snake-mj figures``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from snake_mj.core import config as cfg
from snake_mj.core.paths import experiments_dir as _experiments
from snake_mj.presentation.figures.run import (
    fig_cross_track, fig_formation, fig_gait, fig_heading, fig_joint_errors, fig_position,
    fig_reference_velocities, fig_sync_errors, fig_velocities)
from snake_mj.presentation.figures.style import FigureFn, check_format, save_figure, style_context
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation import runner


PAPER_RUNS = ("paper_single", "paper_formation")
"""Scenario files (``<experiments>/<name>.toml``) of section 8, and the names of their records
(``<out>/data/<name>.npz``)."""


@dataclass(frozen=True)
class PaperFigure:
    number: int
    stem: str
    run: str
    fn: FigureFn
    caption: str

    def filename(self, fmt: str = "png") -> str:
        return f"fig{self.number:02d}_{self.stem}.{fmt}"


PAPER_FIGURES: tuple[PaperFigure, ...] = (
    PaperFigure(3, "joint_errors", "paper_single", fig_joint_errors,
                "Exponential stability of the joint tracking errors"),
    PaperFigure(4, "heading", "paper_single", fig_heading,
                "Orientation reference tracking and orientation error"),
    PaperFigure(5, "velocities", "paper_single", fig_velocities,
                "Forward and sideways velocities with references"),
    PaperFigure(6, "gait", "paper_single", fig_gait,
                r"The joint oscillation frequency $\dot\lambda$ converges to a positive "
                r"constant and the joint offset $\phi_o$ is bounded and becomes zero"),
    PaperFigure(7, "position", "paper_single", fig_position,
                "Snake robot j = 1 converges to $p_y^1 = {y1:g}$ and follows the reference "
                "position"),
    PaperFigure(8, "reference_velocities", "paper_formation", fig_reference_velocities,
                "The reference velocities converge to the desired speed profile of the "
                "formation $v_d = {v_d:g}$ m/s after compensating the formation error"),
    PaperFigure(9, "cross_track", "paper_formation", fig_cross_track,
                "The cross-track errors of all snake robots converge to zero"),
    PaperFigure(10, "sync_errors", "paper_formation", fig_sync_errors,
                "The synchronisation errors defined in (51) converge to zero"),
    PaperFigure(11, "formation", "paper_formation", fig_formation,
                "Snake robots move in the desired geometric formation"),
)
"""Figs 3-11 of section 8: number, file stem, which run, function, the paper's caption
(``{v_d}`` and ``{y1}`` are filled in from the run's scenario)."""


class FiguresIncomplete(RuntimeError):
    """A paper run failed (divergence, interruption). Its partial record was saved and every
    figure was still drawn; ``paths`` lists them, ``failures`` maps run name -> message."""

    def __init__(self, message: str, paths: list[Path], failures: dict[str, str]):
        super().__init__(message)
        self.paths = paths
        self.failures = failures


def _load_record(path: Path) -> RunRecord:
    try:
        return RunRecord.load(path)
    except cfg.ConfigError as exc:
        raise cfg.ConfigError(f"{path}: {exc}") from None
    except (OSError, ValueError, KeyError) as exc:
        raise cfg.ConfigError(f"{path}: not a snake_mj record ({exc})") from None


def paper_title(number: int, caption: str, record: RunRecord) -> str:
    """The title of Fig. ``number``: the paper's ``caption``, named as the paper's (it states the
    paper's result, not necessarily this run's), and, for a run that failed, that it failed."""
    if not record.meta.get("completed", True):
        return f"Fig. {number}, this run failed (the paper's caption: “{caption}”)"
    return f"Fig. {number}, the paper's caption: “{caption}”"


def paper_figure_files(fmt: str = "png") -> list[str]:
    """What :func:`paper_figures` writes, relative to its directory."""
    check_format(fmt)
    return [f"data/{name}.npz" for name in PAPER_RUNS] + [pf.filename(fmt) for pf in PAPER_FIGURES]


def paper_figures(out_dir: str | Path = Path("out") / "figures", *,
                  simulate_missing: bool = True, resimulate: bool = True,
                  experiments_dir: str | Path | None = None,
                  duration: float | None = None, stage: str | Path | None = None,
                  fmt: str = "png") -> list[Path]:
    """Figs 3-11 of the paper's section 8, from the simplified plant.

    Each run's record is saved to ``<out_dir>/data/<name>.npz`` and the figures are drawn from
    the saved files into ``<out_dir>/figNN_<stem>.<fmt>`` (nine files).

    Args:
      out_dir: output directory (created).
      simulate_missing: when a record is to be re-used but its npz is missing, simulate it
        (True) or raise :class:`~snake_mj.core.config.ConfigError` before writing anything (False).
      resimulate: simulate every run afresh (True, the default) or re-use the saved npz files
        (False: re-plot without simulating; ``snake-mj figures --replot``).
      experiments_dir: where ``paper_single.toml`` and ``paper_formation.toml`` are
        (default: the package's ``experiments/``).
      duration: overrides the scenarios' duration [s] of the runs that are simulated (for quick
        checks; saved records are re-plotted as they are).
      stage: where the files are written (default ``out_dir``; the CLI writes into a staging
        directory and moves the files into ``out_dir`` at the end, snake_mj.core.output_dir.OutputDir).
        Saved records are read from ``out_dir``.
      fmt: figure file format (png, pdf or svg).

    Returns the figure paths in order. Raises :class:`FiguresIncomplete` (after writing
    everything) when a run failed.
    """
    out_dir = Path(out_dir)
    check_format(fmt)
    exp = Path(experiments_dir) if experiments_dir is not None else _experiments()
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise cfg.ConfigError(f"duration = {duration!r}: allowed range is (0, inf)")
    if out_dir.exists() and not out_dir.is_dir():
        raise cfg.ConfigError(f"--out {out_dir}: exists and is not a directory")
    data_dir = out_dir / "data"
    stage = Path(stage) if stage is not None else out_dir
    # validate everything before the first file is written
    todo: dict[str, cfg.Scenario] = {}
    records: dict[str, RunRecord] = {}
    for name in PAPER_RUNS:
        npz = data_dir / f"{name}.npz"
        if not resimulate and npz.is_file():
            records[name] = _load_record(npz)
            continue
        if not resimulate and not simulate_missing:
            raise cfg.ConfigError(f"{npz}: no saved record to re-plot (run without --replot "
                                  "first)")
        toml = exp / f"{name}.toml"
        if not toml.is_file():
            raise cfg.ConfigError(f"{toml}: scenario file not found (experiments dir {exp})")
        sc = cfg.load(toml)
        if duration is not None:
            sc = sc.replace(**{"simulation.duration": duration})
        todo[name] = sc
    (stage / "data").mkdir(parents=True, exist_ok=True)
    failures: dict[str, str] = {}
    for name, sc in todo.items():
        try:
            record = runner.simulate(sc, plant="simplified")
        except runner.RunFailed as exc:
            record, failures[name] = exc.record, str(exc)
        record.save(stage / "data" / f"{name}.npz")
    for name in PAPER_RUNS:  # plot from the saved files, as a re-plot would
        if name in todo:
            records[name] = _load_record(stage / "data" / f"{name}.npz")
        if not records[name].meta.get("completed", True):
            failures.setdefault(name, str(records[name].meta.get("failure")))
    paths = []
    for pf in PAPER_FIGURES:
        with style_context():
            rec = records[pf.run]
            caption = pf.caption.format(v_d=rec.scenario.formation.v_d,
                                        y1=rec.scenario.formation.robots[0].y_path)
            fig = pf.fn(rec, None, title=paper_title(pf.number, caption, rec))
            paths.append(save_figure(fig, stage / pf.filename(fmt)))
    if failures:
        msg = "; ".join(f"{k}: {v}" for k, v in failures.items())
        raise FiguresIncomplete(f"run failed ({msg}); figures show what ran", paths, failures)
    return paths
