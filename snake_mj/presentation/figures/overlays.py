"""Overlay plots of one scenario run on both plants: simplified (solid) against MuJoCo
(dashed), one colour per robot, drawn from the two records only; a MuJoCo run under a
calibrated controller model, when given, is drawn dash-dotted on the same axes."""

from __future__ import annotations

from pathlib import Path

from snake_mj.presentation.figures.style import (
    check_format, legend, new_figure, robot_color, robot_label, save_figure, style_context,
    time_axis)
from snake_mj.simulation.record import SIGNALS, RunRecord

OVERLAYS = (
    ("theta", "theta_ref", "heading θ"),
    ("vt", "vt_ref", "tangential velocity v_t"),
    ("lambda_dot", None, "gait frequency λ̇"),
    ("phi_o", None, "joint offset φ_o"),
    ("cross_track", None, "cross-track error p̄_y − y_path"),
    ("sync_err", None, "synchronisation error (argument of g in (51))"),
)
"""The signals overlaid against time: name, its reference (drawn from the simplified run) or
None, title."""


def overlay_files(fmt: str = "png") -> list[str]:
    """What :func:`plot_overlays` writes, in order."""
    check_format(fmt)
    return [f"transfer_paths.{fmt}", *(f"transfer_{name}.{fmt}" for name, *_ in OVERLAYS)]


def plot_overlays(simplified: RunRecord, mujoco: RunRecord, out_dir: str | Path, *,
                  fmt: str = "png", calibrated: RunRecord | None = None) -> list[Path]:
    """The paths in the plane and every :data:`OVERLAYS` signal against time [s], written to
    ``out_dir`` (created) as :func:`overlay_files`; returns the paths. ``calibrated``: the
    MuJoCo run under the calibrated controller model, added dash-dotted."""
    out_dir = Path(out_dir)
    names = overlay_files(fmt)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = simplified.n_robots
    with style_context():
        fig, (ax,) = new_figure(1, sharex=False)
        for j in range(n):
            c, lab = robot_color(j), robot_label(simplified, j)
            ax.plot(simplified.get("px")[:, j], simplified.get("py")[:, j], color=c, label=f"{lab} simplified")
            ax.plot(mujoco.get("px")[:, j], mujoco.get("py")[:, j], "--", color=c, label=f"{lab} MuJoCo")
            if calibrated is not None:
                ax.plot(calibrated.get("px")[:, j], calibrated.get("py")[:, j], "-.", color=c,
                        label=f"{lab} MuJoCo, calibrated model")
            ax.axhline(simplified.scenario.formation.robots[j].y_path, color=c, lw=0.6, alpha=0.5)
        ax.set(xlabel="p_x [m]", ylabel="p_y [m]", title="Paths in the plane: simplified vs MuJoCo"
               + (" (dash-dot: calibrated model)" if calibrated is not None else ""))
        ax.set_aspect("equal", adjustable="datalim")
        legend(ax, fontsize=7, ncol=2)
        paths = [save_figure(fig, out_dir / names[0])]
        for (name, ref, title), file in zip(OVERLAYS, names[1:]):
            fig, (ax,) = new_figure(1, height=4.5)
            for j in range(n):
                c, lab = robot_color(j), robot_label(simplified, j)
                ax.plot(simplified.t, simplified.get(name)[:, j], color=c, lw=1.0,
                        label=f"{lab} simplified")
                ax.plot(mujoco.t, mujoco.get(name)[:, j], "--", color=c, lw=0.8, label=f"{lab} MuJoCo")
                if calibrated is not None:
                    ax.plot(calibrated.t, calibrated.get(name)[:, j], "-.", color=c, lw=0.8,
                            label=f"{lab} MuJoCo, calibrated")
                if ref is not None:
                    ax.plot(simplified.t, simplified.get(ref)[:, j], ":", color="k", lw=0.8,
                            label=f"{ref} (simplified)" if j == 0 else None)
            ax.set(ylabel=f"{name} [{SIGNALS[name][0]}]",
                   title=f"{title}: simplified (solid) vs MuJoCo (dashed)"
                   + (", calibrated model (dash-dot)" if calibrated is not None else ""))
            time_axis(ax)
            legend(ax, fontsize=7, ncol=2)
            paths.append(save_figure(fig, out_dir / file))
    return paths
