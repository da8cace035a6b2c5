"""The look of snake_mj's figures: style, palette, legends, notes, titles and saving.

Matplotlib through its object API on the Agg canvas only (no pyplot, no global backend or
rcParams change: the style applies inside :func:`style_context`). Files are written under a
temporary name and renamed into place, in one of :data:`FIGURE_FORMATS`.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from snake_mj.core.palette import robot_hex
from snake_mj.simulation.record import RunRecord

FIGSIZE = (8.0, 5.0)
"""Default figure size [in]; figures with more panels grow in height."""
DPI = 120
"""Resolution of PNG files [dots per inch] (PDF and SVG are vector files)."""
FIGURE_FORMATS = ("png", "pdf", "svg")
"""File formats a figure can be written in (``--figure-format``)."""
STYLE = {"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "legend.fontsize": 8,
         "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
         "lines.linewidth": 1.3, "svg.fonttype": "none", "pdf.fonttype": 42}
MAX_ROBOT_PANELS = 4
"""Figures with one panel per robot (joint errors) show at most this many robots."""

FigureFn = Callable[..., Figure]

PLANT_COLORS = {"simplified": "#4d4d4d", "mujoco": "#7b3294"}
"""Colour of each plant in figures that compare them point by point (sweeps): near black for
the paper's model, purple for MuJoCo (red marks failures; robots keep the robot palette)."""
PLANT_MARKERS = {"simplified": "o", "mujoco": "s"}
FAILED_COLOR = "#d62728"
"""Failed runs (did not complete) in every figure."""


def robot_color(j: int) -> str:
    """Colour of robot index ``j`` (0-based), the palette shared by every output."""
    return robot_hex(j)


def robot_label(record: RunRecord, j: int) -> str:
    return f"robot {record.scenario.formation.robots[j].id}"




def signal_or_none(record: RunRecord, name: str) -> np.ndarray | None:
    """The signal as a float array, or None when the run did not record it (all NaN)."""
    v = record.signals.get(name)
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    if v.size == 0 or not np.isfinite(v).any():
        return None
    return v


def plot_robots(ax, record: RunRecord, js: Sequence[int], values: np.ndarray | None, *,
                x: np.ndarray | None = None, ls: str = "-", lw: float | None = None,
                label: bool = False) -> None:
    """One line per robot index in ``js`` of ``values`` (T, R) against ``x`` (default the
    record's time), in the robot's colour; nothing when ``values`` is None. ``lw`` defaults
    to :func:`line_width`; ``label`` names each line after its robot."""
    if values is None:
        return
    x = record.t if x is None else x
    for j in js:
        ax.plot(x, values[:, j], color=robot_color(j), ls=ls,
                lw=line_width(j, js) if lw is None else lw,
                label=robot_label(record, j) if label else None)


def missing(ax, *names: str) -> None:
    ax.text(0.5, 0.5, ", ".join(names) + " not recorded in this run", transform=ax.transAxes,
            ha="center", va="center", color="0.4", fontsize=9, style="italic")


def note(ax, text: str, loc: str = "lower right") -> None:
    """A small boxed note in a corner of the axes (e.g. final values)."""
    x, ha = (0.98, "right") if "right" in loc else (0.02, "left")
    y, va = (0.04, "bottom") if "lower" in loc else (0.96, "top")
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, fontsize=8,
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9})


def new_figure(rows: int = 1, *, cols: int = 1, height: float | None = None,
               width: float | None = None, sharex: bool = True):
    """A figure on the Agg canvas and its axes, row by row (``rows`` x ``cols`` panels)."""
    fig = Figure(figsize=(width or FIGSIZE[0], height or FIGSIZE[1]), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, list(axes.ravel())


def caption(fig: Figure, record: RunRecord, text: str) -> None:
    """The caption as title; the run's identity in small print above the top panel's right end."""
    # wrap at spaces outside $...$ only (mathtext must stay on one line)
    parts = text.split("$")
    protected = "$".join(p.replace(" ", "\x00") if i % 2 else p for i, p in enumerate(parts))
    lines = textwrap.wrap(protected, 90) or [""]
    fig.suptitle("\n".join(lines).replace("\x00", " "), fontsize=11)
    sub = f"{record.scenario.name} · {record.plant} plant · {_controller_name(record)}"
    if not record.meta.get("completed", True):
        sub += f" · RUN FAILED: {record.meta.get('failure')}"
    if fig.axes:
        fig.axes[0].set_title(sub, loc="right", fontsize=7, color="0.45")


def _controller_name(record: RunRecord) -> str:
    ctrl = str(record.meta.get("controller", "controller ?"))
    return ctrl.rsplit(":", 1)[-1]


def time_label(t: float, t_end: float) -> str:
    """A time label with as many decimals as the run's length needs."""
    decimals = 0 if t_end >= 10 else 1 if t_end >= 1 else 2
    return f"t = {t:.{decimals}f} s"


def time_axis(ax) -> None:
    ax.set_xlabel("t [s]")


def robot_indices(record: RunRecord, robots: Sequence[int] | None) -> list[int]:
    """0-based robot indices to draw (all by default)."""
    if robots is None:
        return list(range(record.n_robots))
    out = [int(j) for j in robots]
    for j in out:
        if not 0 <= j < record.n_robots:
            raise ValueError(f"robots: index {j} out of range for {record.n_robots} robot(s)")
    return out


MAX_LEGEND = 8
"""Legend entries shown at most; beyond it the legend names the first ones and says how many
more there are (50 robots would cover the plot)."""


def legend(ax, **kw) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        _capped(ax, handles, labels, kw)


def _capped(ax, handles, labels, kw) -> None:
    if len(handles) > MAX_LEGEND:
        from matplotlib.lines import Line2D
        more = len(handles) - (MAX_LEGEND - 1)
        handles = [*handles[:MAX_LEGEND - 1], Line2D([], [], color="none")]
        labels = [*labels[:MAX_LEGEND - 1], f"... and {more} more"]
    if "ncol" in kw:
        kw = {**kw, "ncol": min(kw["ncol"], len(handles), 6)}
    ax.legend(handles, labels, **{"loc": "best", "framealpha": 0.9, **kw})


def style_key(ax, record: RunRecord, js: Sequence[int], styles: Sequence[tuple[str, str]],
         **kw) -> None:
    """A compact legend: one colour entry per robot plus one black entry per line style
    (label, linestyle), instead of robots x quantities entries."""
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=robot_color(j), lw=2.0, label=robot_label(record, j))
               for j in js]
    styled = [Line2D([], [], color="k", ls=ls, lw=1.1, label=lab) for lab, ls in styles]
    if len(handles) + len(styled) > MAX_LEGEND:   # keep the line styles, cap the robots
        keep = max(1, MAX_LEGEND - len(styled) - 1)
        more = len(handles) - keep
        handles = [*handles[:keep], Line2D([], [], color="none", label=f"... and {more} more robots")]
    handles += styled
    ax.legend(handles=handles, **{"loc": "best", "framealpha": 0.9, **kw})


def line_width(j: int, js: Sequence[int]) -> float:
    """Line width of robot j: earlier robots drawn wider, so coinciding curves (symmetric
    robots) stay visible as a band around the later one."""
    n = len(js)
    if n <= 1:
        return STYLE["lines.linewidth"]
    rank = list(js).index(j)
    return 1.2 + 1.8 * (n - 1 - rank) / (n - 1)


def fmt_value(x: float, unit: str = "", decimals: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    if x != 0 and abs(x) < 10 ** (-decimals):
        return f"{x:.1e} {unit}".rstrip()
    return f"{x:.{decimals}f} {unit}".rstrip()


def final_note(ax, record: RunRecord, js: Sequence[int], values: np.ndarray, unit: str,
                decimals: int = 3, loc: str = "lower right", prefix: str = "") -> None:
    """Boxed note with each robot's value at the last sample."""
    if len(record.t) == 0:
        return
    lines = [f"{prefix}at {time_label(record.t[-1], record.t[-1])}:"]
    if len(js) <= MAX_LEGEND:
        lines += [f"{robot_label(record, j)}: {fmt_value(float(values[-1, j]), unit, decimals)}"
                  for j in js]
    else:  # many robots: their range, not a list that covers the plot
        last = values[-1, list(js)]
        lines.append(f"{len(js)} robots: {fmt_value(float(np.nanmin(last)), unit, decimals)} to "
                     f"{fmt_value(float(np.nanmax(last)), unit, decimals)}")
    note(ax, "\n".join(lines), loc)


def check_format(fmt: str) -> str:
    """``fmt`` if it is one of :data:`FIGURE_FORMATS`, else ValueError naming the choices."""
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"figure format {fmt!r}: one of {', '.join(FIGURE_FORMATS)}")
    return fmt


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` atomically (a temporary file renamed into place) in the format of the
    path's suffix (one of :data:`FIGURE_FORMATS`)."""
    path = Path(path)
    fmt = check_format(path.suffix.lstrip("."))
    tmp = path.with_name(path.name + ".part")
    fig.savefig(tmp, format=fmt, dpi=DPI)
    tmp.replace(path)
    return path


def style_context() -> AbstractContextManager:
    """The figures' style (:data:`STYLE`), applied only inside the ``with`` block."""
    from matplotlib import rc_context
    return rc_context(STYLE)
