"""The envelope figures of a sweep, drawn from its table alone (re-plottable without simulating).

Per axis: each summary quantity against the axis value, both plants, failed runs as red
crosses along the top, transferring points filled and the others hollow (other axes varying:
every point faint, the median per value as a line); the transfer gap MuJoCo - simplified
against each axis; a map for each pair of the first :data:`MAP_AXES` axes (fraction of
points transferring per cell, cells with failed runs marked, the failure boundary drawn); and,
for a sweep run with --convergence, the physics-step error of each quantity against the gap.
File names (:func:`envelope_files`) depend on the sweep's axes and plants only.
"""

from __future__ import annotations

import itertools
import re
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patheffects import withStroke
from matplotlib.ticker import FuncFormatter, NullFormatter

from snake_mj.analysis.envelope import (
    LIMITS, SUMMARY, SUMMARY_UNITS, Criteria, Levels, by_point, completed, flip_edges, gaps,
    grid, summary, summary_step_error, transfers, verdict)
from snake_mj.presentation.figures.style import (
    FAILED_COLOR, FIGSIZE, PLANT_COLORS, PLANT_MARKERS, check_format, new_figure, note,
    save_figure, style_context)

MAP_AXES = 4
"""Maps are drawn for every pair of the first MAP_AXES axes (at most 6 maps)."""
PANEL_HEIGHT = 2.1
"""Height of one quantity's panel [in]."""
_TOP = {"mujoco": 0.965, "simplified": 0.905}
"""Height (axes fraction) of the failed-run crosses of each plant."""
_FAIL_MARK = {"mujoco": "x", "simplified": "+"}
_NAMES = {"sync_err": "synchronisation error", "cross_track": "cross-track error",
          "vt_rel": "relative speed error |v_t - v_d| / v_d", "heading_rms": "heading error (rms)"}
_PLANT = {"simplified": "simplified", "mujoco": "MuJoCo"}


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key.replace("[*]", "_all")).strip("_") or "axis"


def envelope_files(keys: Sequence[str], *, plants: Sequence[str], convergence: bool = False,
                   fmt: str = "png") -> list[str]:
    """What :func:`plot_envelope` writes for a sweep over axes ``keys`` on ``plants``, in order:
    ``envelope_axis<i>_<key>``, ``envelope_gap_axis<i>_<key>`` (both plants),
    ``envelope_map_axis<i>_axis<j>`` (pairs of the first MAP_AXES axes) and
    ``envelope_step_error`` (``convergence`` and MuJoCo); i, j are 1-based axis numbers."""
    check_format(fmt)
    names = [f"envelope_axis{i}_{_slug(k)}.{fmt}" for i, k in enumerate(keys, 1)]
    if {"simplified", "mujoco"} <= set(plants):
        names += [f"envelope_gap_axis{i}_{_slug(k)}.{fmt}" for i, k in enumerate(keys, 1)]
    n = min(len(keys), MAP_AXES)
    names += [f"envelope_map_axis{i + 1}_axis{j + 1}.{fmt}"
              for i, j in itertools.combinations(range(n), 2)]
    if convergence and "mujoco" in plants:
        names.append(f"envelope_step_error.{fmt}")
    return names


def plot_envelope(rows: list[dict[str, Any]], axes: Sequence[Levels], out_dir: str | Path, *,
                  plants: Sequence[str], criteria: Criteria = Criteria(),
                  convergence: bool = False, fmt: str = "png") -> list[Path]:
    """Draw :func:`envelope_files` into ``out_dir`` (created) from the table ``rows``;
    ``axes``: the sweep's axes in order, as :class:`Levels`. Returns the paths."""
    out_dir = Path(out_dir)
    names = envelope_files([a.key for a in axes], plants=plants, convergence=convergence, fmt=fmt)
    out_dir.mkdir(parents=True, exist_ok=True)
    both = {"simplified", "mujoco"} <= set(plants)
    figs = [lambda k=k: fig_axis(rows, axes, k, plants=plants, criteria=criteria)
            for k in range(len(axes))]
    if both:
        figs += [lambda k=k: fig_gap(rows, axes, k, criteria=criteria) for k in range(len(axes))]
    figs += [lambda i=i, j=j: fig_map(rows, axes, i, j, plants=plants, criteria=criteria)
             for i, j in itertools.combinations(range(min(len(axes), MAP_AXES)), 2)]
    if convergence and "mujoco" in plants:
        figs.append(lambda: fig_step_error(rows, both=both, criteria=criteria))
    paths = []
    for make, name in zip(figs, names, strict=True):
        with style_context():
            paths.append(save_figure(make(), out_dir / name))
    return paths


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _others(axes: Sequence[Levels], k: int) -> list[str]:
    """Keys of the axes besides ``k`` that take more than one value."""
    return [a.key for i, a in enumerate(axes) if i != k and len(a) > 1]


def _offset(plant: str, point: int, lv: Levels, spread: bool) -> float:
    """Horizontal offset of a point on a categorical axis: plants side by side, points of the
    same value spread (deterministically) when other axes vary."""
    if not lv.categorical:
        return 0.0
    base = {"simplified": -0.12, "mujoco": 0.12}.get(plant, 0.0)
    return base + (((point * 0.6180339887) % 1.0 - 0.5) * 0.14 if spread else 0.0)


def _x_axis(ax, lv: Levels) -> None:
    ax.set_xlabel(lv.label)
    if lv.categorical:
        ax.set_xticks(range(len(lv)), lv.labels)
        ax.set_xlim(-0.6, len(lv) - 0.4)
    elif lv.log:
        ax.set_xscale("log")
        g = FuncFormatter(lambda v, _: f"{v:g}")
        ax.xaxis.set_major_formatter(g)
        lo, hi = (lv.edges[0], lv.edges[-1]) if lv.edges else (min(lv.positions), max(lv.positions))
        ax.xaxis.set_minor_formatter(g if hi < 100 * lo else NullFormatter())


def _y_scale(ax, values: list[float]) -> None:
    """A log y axis when the positive values span more than two decades."""
    pos = [v for v in values if v > 0]
    if pos and len(pos) == len(values) and max(pos) > 100 * min(pos):
        ax.set_yscale("log")


def _failed_marks(ax, plant: str, xs: list[float]) -> bool:
    if xs:
        ax.plot(xs, [_TOP[plant]] * len(xs), ls="none", marker=_FAIL_MARK[plant], ms=8, mew=2,
                color=FAILED_COLOR, transform=ax.get_xaxis_transform(), clip_on=False)
    return bool(xs)


def _limit(ax, q: str, criteria: Criteria) -> float | None:
    if q not in LIMITS:
        return None
    lim = float(getattr(criteria, LIMITS[q]))
    ax.axhline(lim, color="k", ls="--", lw=0.9)
    return lim


def _medians(xs: list[float], ys: list[float], lv: Levels, pos: list[int]) -> tuple[list, list]:
    """Median of ``ys`` per level (``pos``: each point's level), at the levels' positions."""
    mx, my = [], []
    for k in range(len(lv)):
        sel = [y for y, p in zip(ys, pos) if p == k]
        if sel:
            mx.append(lv.positions[k])
            my.append(float(np.median(sel)))
    return mx, my


def _crowded(rows: list[dict[str, Any]], lv: Levels) -> bool:
    """Whether some level of ``lv`` holds more than one point of a plant (other axes vary)."""
    seen: set = set()
    for by in by_point(rows).values():
        for plant, r in by.items():
            cell = (plant, lv.index(r.get(lv.column)))
            if cell in seen:
                return True
            seen.add(cell)
    return False


def _legend(fig: Figure, handles: list) -> None:
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(3, len(handles)),
                   fontsize=8, framealpha=0.9)


def _title(fig: Figure, text: str) -> None:
    fig.suptitle("\n".join(textwrap.wrap(text, 95)), fontsize=11)


def _headroom(ax) -> None:
    """Room along the top for the failed-run crosses: the data below 85 % of the height."""
    lo, hi = ax.get_ylim()
    if ax.get_yscale() == "log":
        ax.set_ylim(lo, lo * (hi / lo) ** (1 / 0.85))
    else:
        ax.set_ylim(lo, lo + (hi - lo) / 0.85)


def _plant_handles(plants: Sequence[str], crowded: bool, criterion: bool) -> list:
    h = []
    for p in plants:
        c, m = PLANT_COLORS.get(p, "k"), PLANT_MARKERS.get(p, "o")
        h.append(Line2D([], [], ls="none", marker=m, color=c, label=f"{_PLANT.get(p, p)}: transfers"))
        h.append(Line2D([], [], ls="none", marker=m, mfc="none", color=c,
                        label=f"{_PLANT.get(p, p)}: misses a criterion"))
    for p in plants:
        h.append(Line2D([], [], ls="none", marker=_FAIL_MARK.get(p, "x"), mew=2, color=FAILED_COLOR,
                        label=f"{_PLANT.get(p, p)} run failed (at the top)"))
    if crowded:
        h.append(Line2D([], [], color="0.3", lw=1.8, marker="D", ms=4, mfc="white",
                        label="median (completed runs)"))
    if criterion:
        h.append(Line2D([], [], color="k", ls="--", lw=0.9, label="criterion (below it passes)"))
    return h


def _aggregation(rows: list[dict[str, Any]], axes: Sequence[Levels], k: int) -> str:
    others = _others(axes, k)
    if not others:
        return "one point per value"
    per = f"bin ({len(axes[k])} bins)" if axes[k].edges is not None else "value"
    how = f"points faint, median per {per}" if _crowded(rows, axes[k]) else "one point per value"
    return f"{how}; other axes vary: {', '.join(others)}"


def _series(ax, xs, ys, ok, pos, lv: Levels, crowded: bool, color: str, marker: str,
            plant: str = "") -> None:
    """Points (filled: transfers, hollow: not) and, when other axes vary, the median per
    level (beside the plant's points on a categorical axis); else the points joined in axis
    order."""
    _scatter(ax, xs, ys, ok, color, marker, 0.35 if crowded else 0.95)
    if crowded:
        mx, my = _medians(xs, ys, lv, pos)
        dx = _offset(plant, 0, lv, False)
        ax.plot([x + dx for x in mx], my, color=color, lw=1.8, marker="D", ms=4, mfc="white",
                zorder=4)
    elif len(xs) > 1:
        order = np.argsort(xs)
        ax.plot(np.asarray(xs)[order], np.asarray(ys)[order], color=color, lw=0.9, alpha=0.6)


def _scatter(ax, xs, ys, ok, color, marker, alpha) -> None:
    for sel, face in ((ok, color), ([not o for o in ok], "none")):
        px = [x for x, s in zip(xs, sel) if s]
        py = [y for y, s in zip(ys, sel) if s]
        if px:
            ax.scatter(px, py, marker=marker, s=26, facecolors=face, edgecolors=color,
                       alpha=alpha, linewidths=1.1, zorder=3)


# --------------------------------------------------------------------------------------------
# The figures
# --------------------------------------------------------------------------------------------


def fig_axis(rows: list[dict[str, Any]], axes: Sequence[Levels], k: int, *,
             plants: Sequence[str], criteria: Criteria = Criteria()) -> Figure:
    """Each :data:`SUMMARY` quantity against axis ``k``, one colour per plant."""
    lv = axes[k]
    pts = by_point(rows)
    crowded = _crowded(rows, lv)
    fig, panels = new_figure(len(SUMMARY), height=1.6 + PANEL_HEIGHT * len(SUMMARY))
    for q, ax in zip(SUMMARY, panels):
        shown: list[float] = []
        any_failed = False
        for plant in plants:
            color, marker = PLANT_COLORS.get(plant, "k"), PLANT_MARKERS.get(plant, "o")
            xs, ys, ok, pos, failed = [], [], [], [], []
            for p, by in pts.items():
                row = by.get(plant)
                x = None if row is None else lv.x(row.get(lv.column))
                if x is None:
                    continue
                x += _offset(plant, p, lv, crowded)
                if not completed(row):
                    failed.append(x)
                    continue
                v = summary(row)[q]
                if v is not None:
                    xs.append(x)
                    ys.append(v)
                    ok.append(transfers(row, criteria))
                    pos.append(lv.index(row.get(lv.column)))
            _series(ax, xs, ys, ok, pos, lv, crowded, color, marker, plant)
            any_failed |= _failed_marks(ax, plant, failed)
            shown += ys
        lim = _limit(ax, q, criteria)
        _y_scale(ax, shown + ([lim] if lim else []))
        if any_failed:
            _headroom(ax)
        ax.set_ylabel(f"{q} [{SUMMARY_UNITS[q]}]")
        ax.set_title(_NAMES[q], loc="left", fontsize=9)
        if not shown:
            note(ax, "no values" + (" (one robot: no synchronisation error)" if q == "sync_err" else ""),
                 "upper left")
        _x_axis(ax, lv)
    for ax in panels[:-1]:
        ax.set_xlabel("")
    _title(fig, f"Transfer envelope against {lv.label} ({_aggregation(rows, axes, k)})")
    _legend(fig, _plant_handles(plants, crowded, True))
    return fig


def fig_gap(rows: list[dict[str, Any]], axes: Sequence[Levels], k: int, *,
            criteria: Criteria = Criteria()) -> Figure:
    """The transfer gap (MuJoCo - simplified, per point) of each quantity against axis ``k``."""
    lv = axes[k]
    pts, gp = by_point(rows), gaps(rows)
    crowded = _crowded(rows, lv)
    color, marker = PLANT_COLORS["mujoco"], PLANT_MARKERS["mujoco"]
    fig, panels = new_figure(len(SUMMARY), height=1.6 + PANEL_HEIGHT * len(SUMMARY))
    for q, ax in zip(SUMMARY, panels):
        xs, ys, ok, pos, failed = [], [], [], [], []
        for p, g in gp.items():
            row = pts[p]["mujoco"]
            x = lv.x(row.get(lv.column))
            if x is None:
                continue
            x += _offset("", p, lv, crowded)
            if not (completed(row) and completed(pts[p]["simplified"])):
                failed.append(x)
            elif g[q] is not None:
                xs.append(x)
                ys.append(g[q])
                ok.append(bool(verdict(row, criteria)))
                pos.append(lv.index(row.get(lv.column)))
        _series(ax, xs, ys, ok, pos, lv, crowded, color, marker)
        ax.axhline(0.0, color="k", lw=0.6)
        if _failed_marks(ax, "mujoco", failed):
            _headroom(ax)
        ax.set_ylabel(f"Δ {q} [{SUMMARY_UNITS[q]}]")
        ax.set_title(f"{_NAMES[q]}: MuJoCo − simplified", loc="left", fontsize=9)
        if not ys:
            note(ax, "no point with values on both plants", "upper left")
        _x_axis(ax, lv)
    for ax in panels[:-1]:
        ax.set_xlabel("")
    _title(fig, f"Transfer gap (MuJoCo − simplified) against {lv.label} "
           f"({_aggregation(rows, axes, k)})")
    handles = [Line2D([], [], ls="none", marker=marker, color=color, label="MuJoCo transfers"),
               Line2D([], [], ls="none", marker=marker, mfc="none", color=color,
                      label="MuJoCo misses a criterion"),
               Line2D([], [], ls="none", marker="x", mew=2, color=FAILED_COLOR,
                      label="a run failed: no gap (at the top)")]
    if crowded:
        handles.append(Line2D([], [], color=color, lw=1.8, marker="D", ms=4, mfc="white",
                              label="median"))
    _legend(fig, handles)
    return fig


def fig_map(rows: list[dict[str, Any]], axes: Sequence[Levels], kx: int, ky: int, *,
            plants: Sequence[str], criteria: Criteria = Criteria()) -> Figure:
    """Axis ``ky`` against axis ``kx``: per plant, the fraction of points transferring in each
    cell (k/n written in it), cells with failed runs marked, the failure boundary drawn."""
    from matplotlib import colormaps
    lx, ly = axes[kx], axes[ky]
    cmap = colormaps["RdYlGn"].with_extremes(bad="0.88")
    width = min(4.4 * len(plants) + 1.4, 14.0)
    fig, panels = new_figure(1, cols=len(plants), width=width, height=FIGSIZE[1], sharex=False)
    mesh = None
    for plant, ax in zip(plants, panels):
        g = grid(rows, lx, ly, plant=plant, criteria=criteria)
        frac = g.fraction
        if len(lx) and len(ly):
            mesh = ax.pcolormesh(np.arange(len(lx) + 1) - 0.5, np.arange(len(ly) + 1) - 0.5,
                                 np.ma.masked_invalid(frac), cmap=cmap, vmin=0.0, vmax=1.0,
                                 alpha=0.65)
        small = len(lx) * len(ly) <= 144
        for i, j in itertools.product(range(len(ly)), range(len(lx))):
            if g.n[i, j] and small:
                label = f"{g.n_transfer[i, j]}/{g.n[i, j]}"
                if g.n_failed[i, j]:
                    label += f"\n{g.n_failed[i, j]} failed"
                ax.text(j, i, label, ha="center", va="center", fontsize=8)
            if g.n_failed[i, j]:
                ax.plot(j + 0.36, i + 0.36, marker="x", ms=6, mew=2, color=FAILED_COLOR,
                        path_effects=[withStroke(linewidth=4, foreground="white")])
        for kind, i, j in flip_edges(frac):
            if kind == "x":
                ax.plot([j + 0.5, j + 0.5], [i - 0.5, i + 0.5], color="k", lw=2.6)
            else:
                ax.plot([j - 0.5, j + 0.5], [i + 0.5, i + 0.5], color="k", lw=2.6)
        ax.set_xticks(range(len(lx)), lx.labels, rotation=30 if len(lx) > 5 else 0)
        ax.set_yticks(range(len(ly)), ly.labels)
        ax.set_xlim(-0.5, len(lx) - 0.5)
        ax.set_ylim(-0.5, len(ly) - 0.5)
        ax.grid(False)
        ax.set(xlabel=lx.label, ylabel=ly.label)
        ax.set_title(f"{_PLANT.get(plant, plant)}: {int(g.n_transfer.sum())} of {int(g.n.sum())} "
                     "points transfer (cells: transferring/points)", fontsize=9)
    if mesh is not None:
        fig.colorbar(mesh, ax=panels, label="fraction of points transferring", shrink=0.9)
    pooled = [a.key for i, a in enumerate(axes) if i not in (kx, ky) and len(a) > 1]
    _title(fig, f"Transfer map: {ly.label} against {lx.label}"
           + (f" (other axes pooled: {', '.join(pooled)})" if pooled else ""))
    _legend(fig, [Line2D([], [], color="k", lw=2.6, label="failure boundary (majority flips)"),
                  Line2D([], [], ls="none", marker="x", mew=2, color=FAILED_COLOR,
                         label="cell with failed runs"),
                  Line2D([], [], ls="none", marker="s", ms=9, color="0.88", label="no point in the cell")])
    return fig


def fig_step_error(rows: list[dict[str, Any]], *, both: bool = True,
                   criteria: Criteria = Criteria()) -> Figure:
    """|physics-step error| of each MuJoCo quantity against |transfer gap| (or against |value|
    for a MuJoCo-only sweep), log-log: above the diagonal the step error is as large as the
    gap, which the sweep then does not resolve."""
    pts, gp = by_point(rows), gaps(rows)
    color, marker = PLANT_COLORS["mujoco"], PLANT_MARKERS["mujoco"]
    fig, panels = new_figure(2, cols=2, height=FIGSIZE[1] + 1.5, sharex=False)
    any_data = False
    for q, ax in zip(SUMMARY, panels):
        xs, ys, ok, left_out = [], [], [], 0
        for p, by in pts.items():
            row = by.get("mujoco")
            err = summary_step_error(row) if row is not None else None
            if err is None:
                continue
            ref = (gp.get(p) or {}).get(q) if both else summary(row)[q]
            if err[q] is None or ref is None or err[q] == 0 or ref == 0:
                left_out += err[q] is not None or ref is not None
                continue
            xs.append(abs(ref))
            ys.append(abs(err[q]))
            ok.append(bool(verdict(row, criteria)))
        unit = SUMMARY_UNITS[q]
        ax.set(xlabel=f"|{'gap' if both else 'value'} of {q}| [{unit}]",
               ylabel=f"|step error of {q}| [{unit}]")
        ax.set_title(_NAMES[q], loc="left", fontsize=9)
        if not xs:
            note(ax, "no point with a nonzero step error and " + ("gap" if both else "value"),
                 "upper left")
            continue
        any_data = True
        _scatter(ax, xs, ys, ok, color, marker, 0.9)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        lo, hi = min(xs + ys) / 2, max(xs + ys) * 2
        ax.plot([lo, hi], [lo, hi], color="k", lw=0.9)
        ax.fill_between([lo, hi], [lo, hi], [hi, hi], color=FAILED_COLOR, alpha=0.07, lw=0)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        above = sum(y >= x for x, y in zip(xs, ys))
        note(ax, f"{above} of {len(xs)} points: |step error| ≥ |{'gap' if both else 'value'}|"
             + (f"\n{left_out} without both numbers" if left_out else ""), "lower right")
    what = "the transfer gap (MuJoCo − simplified)" if both else "the MuJoCo value"
    _title(fig, f"Physics-step error (Richardson, step h against h/2) against {what}; "
           "shaded: step error ≥ it")
    handles = [Line2D([], [], ls="none", marker=marker, color=color, label="MuJoCo transfers"),
               Line2D([], [], ls="none", marker=marker, mfc="none", color=color,
                      label="MuJoCo misses a criterion"),
               Line2D([], [], color="k", lw=0.9, label="step error = " + ("gap" if both else "value"))]
    _legend(fig, handles if any_data else [])
    return fig

