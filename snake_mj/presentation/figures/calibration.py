"""The calibration figure: measured versus predicted v_t and v_θ (gait-period block means) and
the first joint's φ over the last two gait periods, of the held-out MuJoCo experiments, the
simplified model with the paper's parameters and with the calibrated ones
(``figures/calibration_heldout.png`` of ``snake-mj calibrate``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from snake_mj.presentation.figures.style import (PLANT_COLORS, legend, new_figure, save_figure,
                                                 style_context, time_axis)

MODEL_STYLES = {"measured": (PLANT_COLORS["mujoco"], "-", "MuJoCo (measured)"),
                "paper": (PLANT_COLORS["simplified"], "--", "model, paper parameters"),
                "calibrated": ("#1b9e77", "-.", "model, calibrated")}
SIGNAL_AXES = {"vt": ("$v_t$ [m/s]", 1.0), "v_theta": (r"$v_\theta$ [rad/s]", 1.0)}


def plot_heldout(rows: Sequence[dict[str, Any]], path: str | Path, *, title: str = "") -> Path:
    """One row of panels per held-out experiment (v_t, v_θ, φ_1). Each row is a dict with
    ``label``, ``goal`` (bool: at the operating amplitude), ``blocks``: ``t`` (B,) block-centre
    times [s] and, for each of measured / paper / calibrated, signal -> (B, 1) block means;
    and ``phi``: ``t`` (T,) [s] and, for each, the first joint's φ (T,) [m]."""
    with style_context():
        fig, axes = new_figure(len(rows), cols=3, height=1.9 * len(rows) + 0.8, width=12.0)
        for i, row in enumerate(rows):
            t = row["blocks"]["t"]
            ax = axes[3 * i + 2]
            for who, (color, ls, label) in MODEL_STYLES.items():
                ax.plot(row["phi"]["t"], row["phi"][who], color=color, ls=ls, lw=1.2, label=label)
            ax.set_ylabel(r"$\phi_1$ [m]")
            ax.set_title("first joint, last two gait periods", fontsize=8, loc="left")
            ax.grid(alpha=0.3)
            if i == len(rows) - 1:
                time_axis(ax)
            for k, (signal, (ylabel, _)) in enumerate(SIGNAL_AXES.items()):
                ax = axes[3 * i + k]
                for who, (color, ls, label) in MODEL_STYLES.items():
                    y = row["blocks"][who][signal][:, 0]
                    ax.plot(t, y, color=color, ls=ls, lw=1.4, label=label,
                            marker="." if who == "measured" else None, ms=3)
                ax.set_ylabel(ylabel)
                tag = "" if row.get("goal", True) else " (other amplitude)"
                ax.set_title(f"{row['label']}{tag}", fontsize=8, loc="left")
                ax.grid(alpha=0.3)
                if i == len(rows) - 1:
                    time_axis(ax)
        legend(axes[0], loc="lower right")
        if title:
            fig.suptitle(title, fontsize=10)
        return save_figure(fig, path)
