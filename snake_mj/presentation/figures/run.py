"""The figure set of one run (the paper's Figs 3-11 for any scenario), drawn from its
:class:`~snake_mj.simulation.record.RunRecord` only (never simulates).

:func:`plot_run` draws them for any number of robots, either plant, any controller; a signal
the controller did not report leaves its panel with a note instead of a curve. A default
title says what is plotted, never an outcome (a run may not converge); the final values are
in a note on the plot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from snake_mj.presentation.figures.style import (
    FIGSIZE, MAX_ROBOT_PANELS, FigureFn, caption, check_format, final_note,
    legend, line_width, missing, new_figure, note, robot_color, robot_indices, robot_label,
    plot_robots, save_figure, signal_or_none, style_context, style_key, time_axis, time_label)
from snake_mj.simulation.record import RunRecord

N_SNAPSHOTS = 5
"""Instants of the formation figure at which the robots' bodies are drawn."""



JOINT_WINDOW_S = 10.0
"""The linear panels of the joint-error figure show the first JOINT_WINDOW_S seconds (the
transient); the log panel below shows the whole run."""


def fig_joint_errors(record: RunRecord, robots: Sequence[int] | None = None,
                     title: str | None = None) -> Figure:
    """Fig 3: φ_i − φ_ref,i of every joint over the initial transient (one panel per robot),
    and max_i |φ_i − φ_ref,i| over the whole run on a log scale, where exponential
    convergence is a straight line."""
    js = robot_indices(record, robots)[:MAX_ROBOT_PANELS]
    t = record.t
    rows = len(js) + 1
    fig, axes = new_figure(rows, height=max(FIGSIZE[1], 1.2 + 1.8 * rows), sharex=False)
    phi, phi_ref = signal_or_none(record, "phi"), signal_or_none(record, "phi_ref")
    ok = phi is not None and phi_ref is not None and phi.ndim == 3 and phi_ref.shape == phi.shape
    t_end = float(t[-1]) if len(t) else 0.0
    window = min(t_end, JOINT_WINDOW_S)
    for k, (ax, j) in enumerate(zip(axes, js)):
        ax.set_ylabel(r"$\phi_i - \phi_{ref,i}$ [m]")
        ax.set_title(f"{robot_label(record, j)}, first {window:g} s", loc="left", fontsize=9)
        if window > 0:
            ax.set_xlim(float(t[0]), float(t[0]) + window)
        if not ok:
            missing(ax, "phi_ref" if phi is not None else "phi")
            continue
        sel = t <= t[0] + window + 1e-9
        err = phi[sel, j, :] - phi_ref[sel, j, :]
        n_joints = err.shape[1]
        colors = _joint_colors(n_joints)
        for i in range(n_joints):
            ax.plot(t[sel], err[:, i], color=colors[i], lw=1.0, label=f"joint {i + 1}")
        ax.axhline(0.0, color="k", lw=0.6)
        if k == 0:
            legend(ax, ncol=min(5, n_joints), loc="upper right")
        if k == len(js) - 1:
            time_axis(ax)
    ax = axes[-1]
    ax.set_ylabel(r"$\max_i |\phi_i - \phi_{ref,i}|$ [m]")
    ax.set_title("whole run, log scale", loc="left", fontsize=9)
    if ok:
        for j in js:
            e = np.abs(phi[:, j, :] - phi_ref[:, j, :]).max(-1)
            e = np.where(e > 0, e, np.nan)
            ax.semilogy(t, e, color=robot_color(j), lw=line_width(j, js) * 0.8,
                        label=robot_label(record, j))
        legend(ax, loc="upper right")
    else:
        missing(ax, "phi_ref")
    time_axis(ax)
    caption(fig, record, title or r"Joint tracking errors $\phi_i - \phi_{ref,i}$")
    return fig


def _joint_colors(n: int):
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.9, max(n, 1))]


def fig_heading(record: RunRecord, robots: Sequence[int] | None = None,
                title: str | None = None) -> Figure:
    """Fig 4: θ and θ_ref; the heading error θ − θ_ref."""
    js = robot_indices(record, robots)
    fig, (ax1, ax2) = new_figure(2)
    theta, theta_ref = signal_or_none(record, "theta"), signal_or_none(record, "theta_ref")
    err = signal_or_none(record, "heading_err")
    if err is None and theta is not None and theta_ref is not None:
        err = theta - theta_ref
    plot_robots(ax1, record, js, theta)
    plot_robots(ax1, record, js, theta_ref, ls="--", lw=1.1)
    plot_robots(ax2, record, js, err, label=True)
    if theta is None and theta_ref is None:
        missing(ax1, "theta", "theta_ref")
    elif theta_ref is None:
        note(ax1, "θ_ref not recorded", "upper right")
    if err is None:
        missing(ax2, "heading_err")
    ax1.set_ylabel(r"$\theta$, $\theta_{ref}$ [rad]")
    ax2.set_ylabel(r"$\tilde\theta = \theta - \theta_{ref}$ [rad]")
    ax2.axhline(0.0, color="k", lw=0.6)
    style_key(ax1, record, js, [(r"$\theta$", "-"), (r"$\theta_{ref}$ (14)", "--")],
              loc="upper right", ncol=2 if len(js) > 1 else 1)
    legend(ax2, loc="lower right")
    time_axis(ax2)
    caption(fig, record, title or "Orientation reference tracking and orientation error")
    return fig


def fig_velocities(record: RunRecord, robots: Sequence[int] | None = None,
                   title: str | None = None) -> Figure:
    """Fig 5: v_t with v_t,ref; v_n and the transformed v̄_n, whose reference is zero."""
    js = robot_indices(record, robots)
    fig, (ax1, ax2) = new_figure(2)
    vt, vt_ref = signal_or_none(record, "vt"), signal_or_none(record, "vt_ref")
    vn, vbn = signal_or_none(record, "vn"), signal_or_none(record, "vbar_n")
    plot_robots(ax1, record, js, vt)
    plot_robots(ax1, record, js, vt_ref, ls="--", lw=1.1)
    plot_robots(ax2, record, js, vn)
    plot_robots(ax2, record, js, vbn, ls=":", lw=1.2)
    if vt is None:
        missing(ax1, "vt")
    if vn is None and vbn is None:
        missing(ax2, "vn")
    ax2.axhline(0.0, color="k", ls="--", lw=0.9)
    ax1.set_ylabel(r"$v_t$, $v_{t,ref}$ [m/s]")
    ax2.set_ylabel(r"$v_n$, $\bar v_n$ [m/s]")
    style_key(ax1, record, js, [(r"$v_t$", "-"), (r"$v_{t,ref}$", "--")], loc="lower right",
              ncol=2 if len(js) > 1 else 1)
    style_key(ax2, record, js, [(r"$v_n$", "-"), (r"$\bar v_n = v_n + \epsilon v_\theta$", ":"),
                                (r"reference $\bar v_n = 0$", "--")],
              loc="lower right", ncol=2 if len(js) > 1 else 1)
    time_axis(ax2)
    caption(fig, record, title or "Forward and sideways velocities with references")
    return fig


def fig_gait(record: RunRecord, robots: Sequence[int] | None = None,
             title: str | None = None) -> Figure:
    """Fig 6: gait frequency λ̇; joint offset φ_o with the bound ±α of Remark 1."""
    js = robot_indices(record, robots)
    fig, (ax1, ax2) = new_figure(2)
    lam_dot, phi_o = signal_or_none(record, "lambda_dot"), signal_or_none(record, "phi_o")
    plot_robots(ax1, record, js, lam_dot, label=True)
    plot_robots(ax2, record, js, phi_o, label=True)
    if lam_dot is None:
        missing(ax1, "lambda_dot")
    else:
        ax1.axhline(0.0, color="k", lw=0.6)
        final_note(ax1, record, js, lam_dot, "rad/s", 2, prefix="λ̇ ")
    alpha = record.scenario.gait.amplitude
    if phi_o is None:
        missing(ax2, "phi_o")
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
    legend(ax1, loc="upper right")
    legend(ax2, loc="upper right", ncol=len(js) + 1)
    time_axis(ax2)
    caption(fig, record, title or r"Joint oscillation frequency $\dot\lambda$ and joint offset "
            r"$\phi_o$ with its bound $\pm\alpha$")
    return fig


def fig_position(record: RunRecord, robots: Sequence[int] | None = None,
                 title: str | None = None) -> Figure:
    """Fig 7: p_y with the path y = y_j; p_t with p_t,ref (and p_x); the error p_t − p_t,ref."""
    js = robot_indices(record, robots)
    fig, (ax1, ax2, ax3) = new_figure(3, height=6.5)
    py, px = signal_or_none(record, "py"), signal_or_none(record, "px")
    pt, pt_ref = signal_or_none(record, "pt"), signal_or_none(record, "pt_ref")
    pt_err = signal_or_none(record, "pt_err")
    if pt_err is None and pt is not None and pt_ref is not None:
        pt_err = pt - pt_ref
    robots_cfg = record.scenario.formation.robots
    plot_robots(ax1, record, js, py)
    for j in js:
        ax1.axhline(robots_cfg[j].y_path, color=robot_color(j), ls="--", lw=0.9)
    plot_robots(ax2, record, js, pt)
    plot_robots(ax2, record, js, pt_ref, ls="--", lw=1.1)
    plot_robots(ax2, record, js, px, ls=":", lw=1.1)
    plot_robots(ax3, record, js, pt_err)
    if py is None:
        missing(ax1, "py")
    elif len(js) == 1:
        final_note(ax1, record, js, py, "m", 3, loc="lower right", prefix="p_y ")
    if pt is None and pt_ref is None:
        missing(ax2, "pt", "pt_ref")
    if pt_err is None:
        missing(ax3, "pt_ref")
    ax3.axhline(0.0, color="k", lw=0.6)
    ax1.set_ylabel(r"$p_y$ [m]")
    ax2.set_ylabel(r"$p_t$, $p_{t,ref}$, $p_x$ [m]")
    ax3.set_ylabel(r"$p_t - p_{t,ref}$ [m]")
    path_label = (rf"path $y = {robots_cfg[js[0]].y_path:g}$ m" if len(js) == 1
                  else r"path $y = y_j$")
    style_key(ax1, record, js, [(r"$p_y$", "-"), (path_label, "--")], loc="center right")
    style_key(ax2, record, js, [(r"$p_t = \int v_t\,dt$", "-"),
                                (r"$p_{t,ref} = \int v_{t,ref}\,dt$", "--"), (r"$p_x$", ":")],
              loc="upper left", ncol=2 if len(js) > 1 else 1)
    style_key(ax3, record, js, [], loc="lower right")
    time_axis(ax3)
    if title is None:
        if len(js) == 1:
            rb = robots_cfg[js[0]]
            title = (f"Snake robot j = {rb.id}: position $p_y$ against its path $y = {rb.y_path:g}$ m, "
                     "and the reference position")
        else:
            title = "Snake robots' positions $p_y$ against their paths, and the reference positions"
    caption(fig, record, title)
    return fig


def fig_reference_velocities(record: RunRecord, robots: Sequence[int] | None = None,
                             title: str | None = None) -> Figure:
    """Fig 8: v_t,ref of every robot (51) with the formation's desired speed v_d."""
    js = robot_indices(record, robots)
    fig, (ax,) = new_figure(1)
    vt_ref = signal_or_none(record, "vt_ref")
    v_d = record.scenario.formation.v_d
    if vt_ref is None:
        missing(ax, "vt_ref")
    else:
        plot_robots(ax, record, js, vt_ref, label=True)
        final_note(ax, record, js, vt_ref, "m/s", 4)
    ax.axhline(v_d, color="k", ls="--", lw=0.9, label=rf"$v_d = {v_d:g}$ m/s")
    ax.set_ylabel(r"$v_{t,ref}$ [m/s]")
    legend(ax, loc="upper right")
    time_axis(ax)
    caption(fig, record, title or "Reference velocities $v_{t,ref}$ of the formation and its "
            f"desired speed $v_d = {v_d:g}$ m/s")
    return fig


def _per_robot_error(record: RunRecord, robots: Sequence[int] | None, name: str,
                     ylabel: str, title: str, needs_formation: bool = False) -> Figure:
    """One error signal of every robot against time, with the zero line (Figs 9, 10)."""
    js = robot_indices(record, robots)
    fig, (ax,) = new_figure(1)
    values = signal_or_none(record, name)
    if needs_formation and record.n_robots < 2:
        missing(ax, f"single robot, no formation: {name}")
    elif values is None:
        missing(ax, name)
    else:
        plot_robots(ax, record, js, values, label=True)
        final_note(ax, record, js, values, "m", 4)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel(ylabel)
    legend(ax, loc="upper right")
    time_axis(ax)
    caption(fig, record, title)
    return fig


def fig_cross_track(record: RunRecord, robots: Sequence[int] | None = None,
                    title: str | None = None) -> Figure:
    """Fig 9: cross-track errors p̄_y − y_j of every robot."""
    return _per_robot_error(record, robots, "cross_track", r"cross-track error $\bar p_y - y_j$ [m]",
                            title or r"Cross-track errors $\bar p_y - y_j$ of all snake robots")


def fig_sync_errors(record: RunRecord, robots: Sequence[int] | None = None,
                    title: str | None = None) -> Figure:
    """Fig 10: synchronisation errors, the argument of g in (51):
    Σ_i γ_ji ((p_x^j − p_x^i) − d_ji)."""
    return _per_robot_error(record, robots, "sync_err",
                            r"$\sum_i \gamma_{ji}\,((p_x^j - p_x^i) - d_{ji})$ [m]",
                            title or "Synchronisation errors defined in (51)",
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
    js = robot_indices(record, robots)
    t = record.t
    fig, (ax,) = new_figure(1, sharex=False)
    px, py = signal_or_none(record, "px"), signal_or_none(record, "py")
    robots_cfg = record.scenario.formation.robots
    if px is None or py is None:
        missing(ax, "px", "py")
        caption(fig, record, title or "Snake robots and the desired geometric formation")
        return fig
    x_lo, x_hi = float(np.nanmin(px[:, js])), float(np.nanmax(px[:, js]))
    for j in js:
        ax.axhline(robots_cfg[j].y_path, color=robot_color(j), ls="--", lw=0.8, alpha=0.7)
        ax.plot(px[:, j], py[:, j], color=robot_color(j), lw=1.2,
                label=f"{robot_label(record, j)} (path y = {robots_cfg[j].y_path:g} m)")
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
                ax.plot(bodies[k, j, :, 0], bodies[k, j, :, 1], color=robot_color(j), lw=2.5,
                        solid_capstyle="round", alpha=0.9)
            ax.plot(px[k, j], py[k, j], "o", ms=4, color=robot_color(j), mec="k", mew=0.5)
        y_low = float(np.min(bodies[k, js, :, 1])) if bodies is not None else float(np.min(ys))
        ax.annotate(time_label(t[k], t[-1]), (float(np.mean(xs)), y_low), xytext=(0, -6),
                    textcoords="offset points", ha="center", va="top", fontsize=8)
    # desired formation at the last sample: FRP = mean_j (p_x^j - D_x^j)
    if len(js) > 1:
        k = len(t) - 1
        off = np.array([robots_cfg[j].offset_x for j in js])
        frp = float(np.mean(px[k, js] - off))
        ax.plot(frp + off, [robots_cfg[j].y_path for j in js], "s", ms=9, mfc="none", mec="k",
                mew=1.0, label=f"desired formation at {time_label(t[k], t[-1])}")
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
    legend(ax, loc="upper left", ncol=2, fontsize=8)
    caption(fig, record, title or "Snake robots and the desired geometric formation")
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


def run_figure_files(fmt: str = "png", prefix: str = "") -> list[str]:
    """The file names :func:`plot_run` writes, in order."""
    check_format(fmt)
    return [f"{prefix}{stem}.{fmt}" for stem, _ in RUN_FIGURES]


def plot_run(record: RunRecord, out_dir: str | Path, *, robots: Sequence[int] | None = None,
             prefix: str = "", fmt: str = "png") -> list[Path]:
    """Draw the paper's figure set for ``record`` into ``out_dir``; return the file paths.

    Files (``prefix`` + stem + ``.`` + ``fmt``): joint_errors, heading, velocities, gait, position,
    reference_velocities, cross_track, sync_errors, formation. Every file is written for every
    run; a panel whose signals the run did not record says so instead of showing a curve.

    Args:
      record: the run (e.g. ``RunRecord.load("out/x/timeseries.npz")``).
      out_dir: created if missing.
      robots: 0-based indices of the robots to draw (default all).
      fmt: file format, one of :data:`~snake_mj.presentation.figures.style.FIGURE_FORMATS`.
    """
    out_dir = Path(out_dir)
    names = run_figure_files(fmt, prefix)
    robot_indices(record, robots)  # validate before writing
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for (_, fn), name in zip(RUN_FIGURES, names):
        with style_context():
            paths.append(save_figure(fn(record, robots), out_dir / name))
    return paths
