"""Figures of a run, drawn from its :class:`~snake_mj.simulation.record.RunRecord` only (never simulates).

Two entry points:

- :func:`plot_run` draws the paper's figure set (section 8, Figs 3-11) for whatever scenario
  was run, any number of robots, either plant, any controller. Signals a controller did not
  report (``record.get`` gives NaN) leave their panel with a note instead of a curve.
- :func:`paper_figures` runs ``experiments/paper_single.toml`` (Figs 3-7) and
  ``experiments/paper_formation.toml`` (Figs 8-11) on the simplified plant, saves each record
  to ``<out>/data/<name>.npz`` first and then plots from the saved files; with
  ``resimulate=False`` it re-plots from those files without simulating.

Matplotlib is used through its object API on the Agg canvas (no pyplot, no global backend
switch, no display needed). PNG files are written under a temporary name and renamed into
place, like every other output of snake_mj.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from snake_mj.core import config as cfg
from snake_mj.simulation.record import RunRecord

FIGSIZE = (8.0, 5.0)
"""Default figure size [in]; figures with more panels grow in height."""
DPI = 120
STYLE = {"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "legend.fontsize": 8,
         "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
         "lines.linewidth": 1.3}
MAX_ROBOT_PANELS = 4
"""Figures with one panel per robot (joint errors) show at most this many robots."""
N_SNAPSHOTS = 5
"""Instants of the formation figure at which the robots' bodies are drawn."""



# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _robot_color(j: int) -> str:
    return f"C{j % 10}"


def _robot_label(record: RunRecord, j: int) -> str:
    return f"robot {record.scenario.formation.robots[j].id}"


def _signal(record: RunRecord, name: str) -> np.ndarray | None:
    """The signal as a float array, or None when the run did not record it (all NaN)."""
    v = record.signals.get(name)
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    if v.size == 0 or not np.isfinite(v).any():
        return None
    return v


def _missing(ax, *names: str) -> None:
    ax.text(0.5, 0.5, ", ".join(names) + " not recorded in this run", transform=ax.transAxes,
            ha="center", va="center", color="0.4", fontsize=9, style="italic")


def _note(ax, text: str, loc: str = "lower right") -> None:
    """A small boxed note in a corner of the axes (e.g. final values)."""
    x, ha = (0.98, "right") if "right" in loc else (0.02, "left")
    y, va = (0.04, "bottom") if "lower" in loc else (0.96, "top")
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, fontsize=8,
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9})


def _new_figure(rows: int = 1, *, height: float | None = None, sharex: bool = True):
    fig = Figure(figsize=(FIGSIZE[0], height or FIGSIZE[1]), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def _title(fig: Figure, record: RunRecord, title: str) -> None:
    """The caption as title; the run's identity in small print above the top panel's right end."""
    # wrap at spaces outside $...$ only (mathtext must stay on one line)
    parts = title.split("$")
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


def _t(t: float, t_end: float) -> str:
    """A time label with as many decimals as the run's length needs."""
    decimals = 0 if t_end >= 10 else 1 if t_end >= 1 else 2
    return f"t = {t:.{decimals}f} s"


def _time_axis(ax) -> None:
    ax.set_xlabel("t [s]")


def _robots(record: RunRecord, robots: Sequence[int] | None) -> list[int]:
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


def _legend(ax, **kw) -> None:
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


def _key(ax, record: RunRecord, js: Sequence[int], styles: Sequence[tuple[str, str]],
         **kw) -> None:
    """A compact legend: one colour entry per robot plus one black entry per line style
    (label, linestyle), instead of robots x quantities entries."""
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=_robot_color(j), lw=2.0, label=_robot_label(record, j))
               for j in js]
    styled = [Line2D([], [], color="k", ls=ls, lw=1.1, label=lab) for lab, ls in styles]
    if len(handles) + len(styled) > MAX_LEGEND:   # keep the line styles, cap the robots
        keep = max(1, MAX_LEGEND - len(styled) - 1)
        more = len(handles) - keep
        handles = [*handles[:keep], Line2D([], [], color="none", label=f"... and {more} more robots")]
    handles += styled
    ax.legend(handles=handles, **{"loc": "best", "framealpha": 0.9, **kw})


def _lw(j: int, js: Sequence[int]) -> float:
    """Line width of robot j: earlier robots drawn wider, so coinciding curves (symmetric
    robots) stay visible as a band around the later one."""
    n = len(js)
    if n <= 1:
        return STYLE["lines.linewidth"]
    rank = list(js).index(j)
    return 1.2 + 1.8 * (n - 1 - rank) / (n - 1)


def _fmt(x: float, unit: str = "", decimals: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    if x != 0 and abs(x) < 10 ** (-decimals):
        return f"{x:.1e} {unit}".rstrip()
    return f"{x:.{decimals}f} {unit}".rstrip()


def _final_note(ax, record: RunRecord, js: Sequence[int], values: np.ndarray, unit: str,
                decimals: int = 3, loc: str = "lower right", prefix: str = "") -> None:
    """Boxed note with each robot's value at the last sample."""
    if len(record.t) == 0:
        return
    lines = [f"{prefix}at {_t(record.t[-1], record.t[-1])}:"]
    if len(js) <= MAX_LEGEND:
        lines += [f"{_robot_label(record, j)}: {_fmt(float(values[-1, j]), unit, decimals)}"
                  for j in js]
    else:  # many robots: their range, not a list that covers the plot
        last = values[-1, list(js)]
        lines.append(f"{len(js)} robots: {_fmt(float(np.nanmin(last)), unit, decimals)} to "
                     f"{_fmt(float(np.nanmax(last)), unit, decimals)}")
    _note(ax, "\n".join(lines), loc)


# --------------------------------------------------------------------------------------------
# the figures: each takes a record and returns a Figure
# --------------------------------------------------------------------------------------------

JOINT_WINDOW_S = 10.0
"""The linear panels of the joint-error figure show the first JOINT_WINDOW_S seconds (the
transient); the log panel below shows the whole run."""


def fig_joint_errors(record: RunRecord, robots: Sequence[int] | None = None,
                     title: str | None = None) -> Figure:
    """Fig 3: φ_i − φ_ref,i of every joint over the initial transient (one panel per robot),
    and max_i |φ_i − φ_ref,i| over the whole run on a log scale, where exponential
    convergence is a straight line."""
    js = _robots(record, robots)[:MAX_ROBOT_PANELS]
    t = record.t
    rows = len(js) + 1
    fig, axes = _new_figure(rows, height=max(FIGSIZE[1], 1.2 + 1.8 * rows), sharex=False)
    phi, phi_ref = _signal(record, "phi"), _signal(record, "phi_ref")
    ok = phi is not None and phi_ref is not None and phi.ndim == 3 and phi_ref.shape == phi.shape
    t_end = float(t[-1]) if len(t) else 0.0
    window = min(t_end, JOINT_WINDOW_S)
    for k, (ax, j) in enumerate(zip(axes, js)):
        ax.set_ylabel(r"$\phi_i - \phi_{ref,i}$ [m]")
        ax.set_title(f"{_robot_label(record, j)}, first {window:g} s", loc="left", fontsize=9)
        if window > 0:
            ax.set_xlim(float(t[0]), float(t[0]) + window)
        if not ok:
            _missing(ax, "phi_ref" if phi is not None else "phi")
            continue
        sel = t <= t[0] + window + 1e-9
        err = phi[sel, j, :] - phi_ref[sel, j, :]
        n_joints = err.shape[1]
        colors = _joint_colors(n_joints)
        for i in range(n_joints):
            ax.plot(t[sel], err[:, i], color=colors[i], lw=1.0, label=f"joint {i + 1}")
        ax.axhline(0.0, color="k", lw=0.6)
        if k == 0:
            _legend(ax, ncol=min(5, n_joints), loc="upper right")
        if k == len(js) - 1:
            _time_axis(ax)
    ax = axes[-1]
    ax.set_ylabel(r"$\max_i |\phi_i - \phi_{ref,i}|$ [m]")
    ax.set_title("whole run, log scale", loc="left", fontsize=9)
    if ok:
        for j in js:
            e = np.abs(phi[:, j, :] - phi_ref[:, j, :]).max(-1)
            e = np.where(e > 0, e, np.nan)
            ax.semilogy(t, e, color=_robot_color(j), lw=_lw(j, js) * 0.8,
                        label=_robot_label(record, j))
        _legend(ax, loc="upper right")
    else:
        _missing(ax, "phi_ref")
    _time_axis(ax)
    _title(fig, record, title or "Exponential stability of the joint tracking errors")
    return fig


def _joint_colors(n: int):
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.9, max(n, 1))]


def fig_heading(record: RunRecord, robots: Sequence[int] | None = None,
                title: str | None = None) -> Figure:
    """Fig 4: θ and θ_ref; the heading error θ − θ_ref."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax1, ax2) = _new_figure(2)
    theta, theta_ref = _signal(record, "theta"), _signal(record, "theta_ref")
    err = _signal(record, "heading_err")
    if err is None and theta is not None and theta_ref is not None:
        err = theta - theta_ref
    for j in js:
        c, lw = _robot_color(j), _lw(j, js)
        if theta is not None:
            ax1.plot(t, theta[:, j], color=c, lw=lw)
        if theta_ref is not None:
            ax1.plot(t, theta_ref[:, j], color=c, ls="--", lw=1.1)
        if err is not None:
            ax2.plot(t, err[:, j], color=c, lw=lw, label=_robot_label(record, j))
    if theta is None and theta_ref is None:
        _missing(ax1, "theta", "theta_ref")
    elif theta_ref is None:
        _note(ax1, "θ_ref not recorded", "upper right")
    if err is None:
        _missing(ax2, "heading_err")
    ax1.set_ylabel(r"$\theta$, $\theta_{ref}$ [rad]")
    ax2.set_ylabel(r"$\tilde\theta = \theta - \theta_{ref}$ [rad]")
    ax2.axhline(0.0, color="k", lw=0.6)
    _key(ax1, record, js, [(r"$\theta$", "-"), (r"$\theta_{ref}$ (14)", "--")],
         loc="upper right", ncol=2 if len(js) > 1 else 1)
    _legend(ax2, loc="lower right")
    _time_axis(ax2)
    _title(fig, record, title or "Orientation reference tracking and orientation error")
    return fig


def fig_velocities(record: RunRecord, robots: Sequence[int] | None = None,
                   title: str | None = None) -> Figure:
    """Fig 5: v_t with v_t,ref; v_n and the transformed v̄_n, whose reference is zero."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax1, ax2) = _new_figure(2)
    vt, vt_ref = _signal(record, "vt"), _signal(record, "vt_ref")
    vn, vbn = _signal(record, "vn"), _signal(record, "vbar_n")
    for j in js:
        c, lw = _robot_color(j), _lw(j, js)
        if vt is not None:
            ax1.plot(t, vt[:, j], color=c, lw=lw)
        if vt_ref is not None:
            ax1.plot(t, vt_ref[:, j], color=c, ls="--", lw=1.1)
        if vn is not None:
            ax2.plot(t, vn[:, j], color=c, lw=lw)
        if vbn is not None:
            ax2.plot(t, vbn[:, j], color=c, ls=":", lw=1.2)
    if vt is None:
        _missing(ax1, "vt")
    if vn is None and vbn is None:
        _missing(ax2, "vn")
    ax2.axhline(0.0, color="k", ls="--", lw=0.9)
    ax1.set_ylabel(r"$v_t$, $v_{t,ref}$ [m/s]")
    ax2.set_ylabel(r"$v_n$, $\bar v_n$ [m/s]")
    _key(ax1, record, js, [(r"$v_t$", "-"), (r"$v_{t,ref}$", "--")], loc="lower right",
         ncol=2 if len(js) > 1 else 1)
    _key(ax2, record, js, [(r"$v_n$", "-"), (r"$\bar v_n = v_n + \epsilon v_\theta$", ":"),
                           (r"reference $\bar v_n = 0$", "--")],
         loc="lower right", ncol=2 if len(js) > 1 else 1)
    _time_axis(ax2)
    _title(fig, record, title or "Forward and sideways velocities with references")
    return fig


def fig_gait(record: RunRecord, robots: Sequence[int] | None = None,
             title: str | None = None) -> Figure:
    """Fig 6: gait frequency λ̇; joint offset φ_o with the bound ±α of Remark 1."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax1, ax2) = _new_figure(2)
    lam_dot, phi_o = _signal(record, "lambda_dot"), _signal(record, "phi_o")
    for j in js:
        c, lab, lw = _robot_color(j), _robot_label(record, j), _lw(j, js)
        if lam_dot is not None:
            ax1.plot(t, lam_dot[:, j], color=c, lw=lw, label=lab)
        if phi_o is not None:
            ax2.plot(t, phi_o[:, j], color=c, lw=lw, label=lab)
    if lam_dot is None:
        _missing(ax1, "lambda_dot")
    else:
        ax1.axhline(0.0, color="k", lw=0.6)
        _final_note(ax1, record, js, lam_dot, "rad/s", 2, prefix="λ̇ ")
    alpha = record.scenario.gait.amplitude
    if phi_o is None:
        _missing(ax2, "phi_o")
    ax2.axhline(alpha, color="k", ls="--", lw=0.9, label=r"$\pm\alpha$ (Remark 1)")
    ax2.axhline(-alpha, color="k", ls="--", lw=0.9)
    ax2.axhline(0.0, color="k", lw=0.6)
    if alpha > 0:
        lim = 1.7 * alpha
        if phi_o is not None:
            lim = max(lim, 1.1 * float(np.nanmax(np.abs(phi_o[:, js]))))
        ax2.set_ylim(-lim, lim)
    ax1.set_ylabel(r"$\dot\lambda$ [rad/s]")
    ax2.set_ylabel(r"$\phi_o$ [m]")
    _legend(ax1, loc="upper right")
    _legend(ax2, loc="upper right", ncol=len(js) + 1)
    _time_axis(ax2)
    _title(fig, record, title or r"The joint oscillation frequency $\dot\lambda$ converges to a "
           r"positive constant and the joint offset $\phi_o$ is bounded and becomes zero")
    return fig


def fig_position(record: RunRecord, robots: Sequence[int] | None = None,
                 title: str | None = None) -> Figure:
    """Fig 7: p_y with the path y = y_j; p_t with p_t,ref (and p_x); the error p_t − p_t,ref."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax1, ax2, ax3) = _new_figure(3, height=6.5)
    py, px = _signal(record, "py"), _signal(record, "px")
    pt, pt_ref = _signal(record, "pt"), _signal(record, "pt_ref")
    pt_err = _signal(record, "pt_err")
    if pt_err is None and pt is not None and pt_ref is not None:
        pt_err = pt - pt_ref
    robots_cfg = record.scenario.formation.robots
    for j in js:
        c, lw = _robot_color(j), _lw(j, js)
        if py is not None:
            ax1.plot(t, py[:, j], color=c, lw=lw)
        ax1.axhline(robots_cfg[j].y_path, color=c, ls="--", lw=0.9)
        if pt is not None:
            ax2.plot(t, pt[:, j], color=c, lw=lw)
        if pt_ref is not None:
            ax2.plot(t, pt_ref[:, j], color=c, ls="--", lw=1.1)
        if px is not None:
            ax2.plot(t, px[:, j], color=c, ls=":", lw=1.1)
        if pt_err is not None:
            ax3.plot(t, pt_err[:, j], color=c, lw=lw)
    if py is None:
        _missing(ax1, "py")
    elif len(js) == 1:
        _final_note(ax1, record, js, py, "m", 3, loc="lower right", prefix="p_y ")
    if pt is None and pt_ref is None:
        _missing(ax2, "pt", "pt_ref")
    if pt_err is None:
        _missing(ax3, "pt_ref")
    ax3.axhline(0.0, color="k", lw=0.6)
    ax1.set_ylabel(r"$p_y$ [m]")
    ax2.set_ylabel(r"$p_t$, $p_{t,ref}$, $p_x$ [m]")
    ax3.set_ylabel(r"$p_t - p_{t,ref}$ [m]")
    path_label = (rf"path $y = {robots_cfg[js[0]].y_path:g}$ m" if len(js) == 1
                  else r"path $y = y_j$")
    _key(ax1, record, js, [(r"$p_y$", "-"), (path_label, "--")], loc="center right")
    _key(ax2, record, js, [(r"$p_t = \int v_t\,dt$", "-"),
                           (r"$p_{t,ref} = \int v_{t,ref}\,dt$", "--"), (r"$p_x$", ":")],
         loc="upper left", ncol=2 if len(js) > 1 else 1)
    _key(ax3, record, js, [], loc="lower right")
    _time_axis(ax3)
    if title is None:
        if len(js) == 1:
            rb = robots_cfg[js[0]]
            title = (f"Snake robot j = {rb.id} converges to $p_y^{{{rb.id}}} = {rb.y_path:g}$ m "
                     "and follows the reference position")
        else:
            title = "Snake robots converge to their paths and follow the reference position"
    _title(fig, record, title)
    return fig


def fig_reference_velocities(record: RunRecord, robots: Sequence[int] | None = None,
                             title: str | None = None) -> Figure:
    """Fig 8: v_t,ref of every robot (51) with the formation's desired speed v_d."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax,) = _new_figure(1)
    vt_ref = _signal(record, "vt_ref")
    v_d = record.scenario.formation.v_d
    if vt_ref is None:
        _missing(ax, "vt_ref")
    else:
        for j in js:
            ax.plot(t, vt_ref[:, j], color=_robot_color(j), lw=_lw(j, js),
                    label=_robot_label(record, j))
        _final_note(ax, record, js, vt_ref, "m/s", 4)
    ax.axhline(v_d, color="k", ls="--", lw=0.9, label=rf"$v_d = {v_d:g}$ m/s")
    ax.set_ylabel(r"$v_{t,ref}$ [m/s]")
    _legend(ax, loc="upper right")
    _time_axis(ax)
    _title(fig, record, title or "The reference velocities converge to the desired speed "
           f"profile of the formation $v_d = {v_d:g}$ m/s after compensating the formation "
           "error")
    return fig


def _per_robot_error(record: RunRecord, robots: Sequence[int] | None, name: str,
                     ylabel: str, title: str, needs_formation: bool = False) -> Figure:
    """One error signal of every robot against time, converging to zero (Figs 9, 10)."""
    js = _robots(record, robots)
    fig, (ax,) = _new_figure(1)
    values = _signal(record, name)
    if needs_formation and record.n_robots < 2:
        _missing(ax, f"single robot, no formation: {name}")
    elif values is None:
        _missing(ax, name)
    else:
        for j in js:
            ax.plot(record.t, values[:, j], color=_robot_color(j), lw=_lw(j, js),
                    label=_robot_label(record, j))
        _final_note(ax, record, js, values, "m", 4)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel(ylabel)
    _legend(ax, loc="upper right")
    _time_axis(ax)
    _title(fig, record, title)
    return fig


def fig_cross_track(record: RunRecord, robots: Sequence[int] | None = None,
                    title: str | None = None) -> Figure:
    """Fig 9: cross-track errors p̄_y − y_j of every robot."""
    return _per_robot_error(record, robots, "cross_track", r"cross-track error $\bar p_y - y_j$ [m]",
                            title or "The cross-track errors of all snake robots converge to zero")


def fig_sync_errors(record: RunRecord, robots: Sequence[int] | None = None,
                    title: str | None = None) -> Figure:
    """Fig 10: synchronisation errors, the argument of g in (51):
    Σ_i γ_ji ((p_x^j − p_x^i) − d_ji)."""
    return _per_robot_error(record, robots, "sync_err",
                            r"$\sum_i \gamma_{ji}\,((p_x^j - p_x^i) - d_{ji})$ [m]",
                            title or "The synchronisation errors defined in (51) converge to zero",
                            needs_formation=True)


def snapshot_indices(t: np.ndarray, n: int = N_SNAPSHOTS) -> list[int]:
    """Sample indices of ``n`` instants spread evenly over the run, first and last included."""
    if len(t) == 0:
        return []
    want = np.linspace(t[0], t[-1], n)
    return sorted({int(np.argmin(np.abs(t - w))) for w in want})


def fig_formation(record: RunRecord, robots: Sequence[int] | None = None,
                  title: str | None = None, n_snapshots: int = N_SNAPSHOTS) -> Figure:
    """Fig 11: the formation in the plane: paths y = y_j, CM trajectories, the robots' bodies
    at a few instants joined by the formation polygon, and the desired formation at the end
    (each robot at the formation reference point plus its offset D_x, on its path)."""
    js = _robots(record, robots)
    t = record.t
    fig, (ax,) = _new_figure(1, sharex=False)
    px, py = _signal(record, "px"), _signal(record, "py")
    robots_cfg = record.scenario.formation.robots
    if px is None or py is None:
        _missing(ax, "px", "py")
        _title(fig, record, title or "Snake robots move in the desired geometric formation")
        return fig
    x_lo, x_hi = float(np.nanmin(px[:, js])), float(np.nanmax(px[:, js]))
    for j in js:
        ax.axhline(robots_cfg[j].y_path, color=_robot_color(j), ls="--", lw=0.8, alpha=0.7)
        ax.plot(px[:, j], py[:, j], color=_robot_color(j), lw=1.2,
                label=f"{_robot_label(record, j)} (path y = {robots_cfg[j].y_path:g} m)")
    idx = snapshot_indices(t, n_snapshots)
    bodies = _bodies(record)
    for k in idx:
        xs, ys = px[k, js], py[k, js]
        if len(js) >= 3:
            ax.fill(xs, ys, fc="0.5", alpha=0.08, ec="0.4", lw=0.8, ls="-")
        elif len(js) == 2:
            ax.plot(xs, ys, color="0.4", lw=0.8)
        for j in js:
            if bodies is not None:
                ax.plot(bodies[k, j, :, 0], bodies[k, j, :, 1], color=_robot_color(j), lw=2.5,
                        solid_capstyle="round", alpha=0.9)
            ax.plot(px[k, j], py[k, j], "o", ms=4, color=_robot_color(j), mec="k", mew=0.5)
        y_low = float(np.min(bodies[k, js, :, 1])) if bodies is not None else float(np.min(ys))
        ax.annotate(_t(t[k], t[-1]), (float(np.mean(xs)), y_low), xytext=(0, -6),
                    textcoords="offset points", ha="center", va="top", fontsize=8)
    # desired formation at the last sample: FRP = mean_j (p_x^j - D_x^j)
    if len(js) > 1:
        k = len(t) - 1
        off = np.array([robots_cfg[j].offset_x for j in js])
        frp = float(np.mean(px[k, js] - off))
        ax.plot(frp + off, [robots_cfg[j].y_path for j in js], "s", ms=9, mfc="none", mec="k",
                mew=1.0, label=f"desired formation at {_t(t[k], t[-1])}")
    if bodies is not None:  # the drawn bodies stick out of the CM range
        x_lo = min(x_lo, float(np.nanmin(bodies[idx][:, js, :, 0])))
        x_hi = max(x_hi, float(np.nanmax(bodies[idx][:, js, :, 0])))
    pad = 0.04 * max(x_hi - x_lo, 1.0)
    ax.set_xlim(x_lo - pad, x_hi + pad)
    ys_all = [robots_cfg[j].y_path for j in js] + [float(np.nanmin(py[:, js])),
                                                   float(np.nanmax(py[:, js]))]
    y_pad = 0.25 * max(max(ys_all) - min(ys_all), 0.5)
    ax.set_ylim(min(ys_all) - 1.4 * y_pad, max(ys_all) + 1.6 * y_pad)
    ax.set_xlabel(r"$p_x$ [m]")
    ax.set_ylabel(r"$p_y$ [m]")
    _legend(ax, loc="upper left", ncol=2, fontsize=8)
    _title(fig, record, title or "Snake robots move in the desired geometric formation")
    return fig


def _bodies(record: RunRecord) -> np.ndarray | None:
    """(T, R, N, 3) link poses (recorded or reconstructed), or None if they cannot be had."""
    try:
        from snake_mj.simulation.derived import link_poses
        poses = np.asarray(link_poses(record), dtype=float)
    except Exception:  # a record without phi/theta: draw the CM only
        return None
    if poses.ndim != 4 or poses.shape[:2] != (len(record.t), record.n_robots):
        return None
    return poses


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

FigureFn = Callable[..., Figure]

RUN_FIGURES: tuple[tuple[str, FigureFn], ...] = (
    ("joint_errors", fig_joint_errors),
    ("heading", fig_heading),
    ("velocities", fig_velocities),
    ("gait", fig_gait),
    ("position", fig_position),
    ("reference_velocities", fig_reference_velocities),
    ("cross_track", fig_cross_track),
    ("sync_errors", fig_sync_errors),
    ("formation", fig_formation),
)
"""The figure set of :func:`plot_run`, in the paper's order (Figs 3-11): file stem, function."""


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG atomically (a ``.part`` file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    fig.savefig(tmp, format="png", dpi=DPI)
    tmp.replace(path)
    return path


def plot_run(record: RunRecord, out_dir: str | Path, *, robots: Sequence[int] | None = None,
             prefix: str = "") -> list[Path]:
    """Draw the paper's figure set for ``record`` into ``out_dir``; return the PNG paths.

    Files (``prefix`` + stem + ``.png``): joint_errors, heading, velocities, gait, position,
    reference_velocities, cross_track, sync_errors, formation. Every file is written for every
    run; a panel whose signals the run did not record says so instead of showing a curve.

    Args:
      record: the run (e.g. ``RunRecord.load("out/x/timeseries.npz")``).
      out_dir: created if missing.
      robots: 0-based indices of the robots to draw (default all).
    """
    out_dir = Path(out_dir)
    _robots(record, robots)  # validate before writing
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, fn in RUN_FIGURES:
        with _rc():
            fig = fn(record, robots)
            paths.append(save_figure(fig, out_dir / f"{prefix}{stem}.png"))
    return paths


def _rc():
    from matplotlib import rc_context
    return rc_context(STYLE)


# --------------------------------------------------------------------------------------------
# the paper's figures
# --------------------------------------------------------------------------------------------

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

    @property
    def filename(self) -> str:
        return f"fig{self.number:02d}_{self.stem}.png"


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


def paper_figure_files() -> list[str]:
    """What :func:`paper_figures` writes, relative to its directory."""
    return [f"data/{name}.npz" for name in PAPER_RUNS] + [pf.filename for pf in PAPER_FIGURES]


def paper_figures(out_dir: str | Path = Path("out") / "figures", *,
                  simulate_missing: bool = True, resimulate: bool = True,
                  experiments_dir: str | Path | None = None,
                  duration: float | None = None, stage: str | Path | None = None) -> list[Path]:
    """Figs 3-11 of the paper's section 8, from the simplified plant.

    Each run's record is saved to ``<out_dir>/data/<name>.npz`` and the figures are drawn from
    the saved files into ``<out_dir>/figNN_<stem>.png`` (nine files).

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

    Returns the figure paths in order. Raises :class:`FiguresIncomplete` (after writing
    everything) when a run failed.
    """
    from snake_mj.simulation.runner import RunFailed, simulate

    out_dir = Path(out_dir)
    from snake_mj.core.paths import experiments_dir as _experiments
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
            record = simulate(sc, plant="simplified")
        except RunFailed as exc:
            record, failures[name] = exc.record, str(exc)
        record.save(stage / "data" / f"{name}.npz")
    for name in PAPER_RUNS:  # plot from the saved files, as a re-plot would
        if name in todo:
            records[name] = _load_record(stage / "data" / f"{name}.npz")
        if not records[name].meta.get("completed", True):
            failures.setdefault(name, str(records[name].meta.get("failure")))
    paths = []
    for pf in PAPER_FIGURES:
        with _rc():
            rec = records[pf.run]
            caption = pf.caption.format(v_d=rec.scenario.formation.v_d,
                                        y1=rec.scenario.formation.robots[0].y_path)
            fig = pf.fn(rec, None, title=f"Fig. {pf.number}: {caption}")
            paths.append(save_figure(fig, stage / pf.filename))
    if failures:
        msg = "; ".join(f"{k}: {v}" for k, v in failures.items())
        raise FiguresIncomplete(f"run failed ({msg}); figures show what ran", paths, failures)
    return paths
