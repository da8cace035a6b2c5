"""Transfer study: one scenario on the simplified plant and on MuJoCo, side by side.

This module owns the comparison of two runs of the same scenario: ``transfer.json`` (every
metric of the metrics.json contract for both plants and their difference), ``transfer.md``
(the same as a markdown table) and the overlay plots (``transfer_*.png``). It reads only the
two :class:`~snake_mj.simulation.record.RunRecord` objects and their metrics.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from snake_mj.simulation.record import SIGNALS, RunRecord


def flatten(metrics: dict[str, Any]) -> dict[str, float | None]:
    """Per-robot metrics as ``"robot1.final.cross_track" -> value`` (plus formation ones)."""
    flat: dict[str, float | None] = {}
    for rb in metrics["robots"]:
        for group in ("final", "rms_last_10s", "mean_last_10s", "max_abs"):
            for key, value in rb.get(group, {}).items():
                flat[f"robot{rb['id']}.{group}.{key}"] = value
    for key, value in metrics["formation"].items():
        flat[f"formation.{key}"] = value
    return flat


def compare(simplified: dict[str, Any], mujoco: dict[str, Any]) -> dict[str, Any]:
    """``transfer.json``: for every metric, the two values and mujoco - simplified."""
    a, b = flatten(simplified), flatten(mujoco)
    rows = {}
    for key in a:
        va, vb = a[key], b.get(key)
        diff = vb - va if (va is not None and vb is not None) else None
        rows[key] = {"simplified": va, "mujoco": vb, "difference": diff}
    return {
        "scenario": simplified["scenario"],
        "duration_s": {"simplified": simplified["duration_s"], "mujoco": mujoco["duration_s"]},
        "completed": {"simplified": simplified["completed"], "mujoco": mujoco["completed"]},
        "failure": {"simplified": simplified["failure"], "mujoco": mujoco["failure"]},
        "wall_s": {"simplified": simplified["wall_s"], "mujoco": mujoco["wall_s"]},
        "metrics": rows,
    }


def markdown(transfer: dict[str, Any], mujoco_settings: str = "") -> str:
    """The transfer table as markdown."""

    def fmt(v):
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:+.4f}"

    lines = [f"# Transfer: {transfer['scenario']}", ""]
    if mujoco_settings:
        lines += [f"MuJoCo plant: {mujoco_settings}", ""]
    for plant in ("simplified", "mujoco"):
        if not transfer["completed"][plant]:
            lines += [f"**{plant} run did not complete**: {transfer['failure'][plant]}", ""]
    lines += ["| metric | simplified | MuJoCo | difference |", "|---|---:|---:|---:|"]
    for key, row in transfer["metrics"].items():
        lines.append(f"| {key} | {fmt(row['simplified'])} | {fmt(row['mujoco'])} | "
                     f"{fmt(row['difference'])} |")
    lines += ["", "Lengths in m, angles in rad, speeds in m/s; difference = MuJoCo − simplified."]
    return "\n".join(lines) + "\n"


_OVERLAYS = (
    ("theta", "theta_ref", "heading θ", "rad"),
    ("vt", "vt_ref", "tangential velocity v_t", "m/s"),
    ("lambda_dot", None, "gait frequency λ̇", "rad/s"),
    ("phi_o", None, "joint offset φ_o", "m"),
    ("cross_track", None, "cross-track error p̄_y − y_path", "m"),
    ("sync_err", None, "synchronisation error (argument of g in (51))", "m"),
)


OVERLAY_FILES = ("transfer_paths.png", *(f"transfer_{name}.png" for name, *_ in _OVERLAYS))
"""What :func:`plot_overlays` writes."""


def plot_overlays(simplified: RunRecord, mujoco: RunRecord, out_dir: Path) -> list[Path]:
    """Overlay plots, simplified (solid) against MuJoCo (dashed), one line per robot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n = simplified.n_robots

    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    for j in range(n):
        c = colours[j % len(colours)]
        ax.plot(simplified["px"][:, j], simplified["py"][:, j], color=c, label=f"robot {j + 1} simplified")
        ax.plot(mujoco["px"][:, j], mujoco["py"][:, j], "--", color=c, label=f"robot {j + 1} MuJoCo")
        ax.axhline(simplified.scenario.formation.robots[j].y_path, color=c, lw=0.6, alpha=0.5)
    ax.set(xlabel="p_x [m]", ylabel="p_y [m]", title="Paths in the plane: simplified vs MuJoCo")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, ncol=2)
    written.append(_save(fig, out_dir / "transfer_paths.png"))

    for name, ref, title, unit in _OVERLAYS:
        fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
        for j in range(n):
            c = colours[j % len(colours)]
            ax.plot(simplified.t, simplified.get(name)[:, j], color=c, lw=1.0,
                    label=f"robot {j + 1} simplified")
            ax.plot(mujoco.t, mujoco.get(name)[:, j], "--", color=c, lw=0.8,
                    label=f"robot {j + 1} MuJoCo")
            if ref is not None:
                ax.plot(simplified.t, simplified.get(ref)[:, j], ":", color="k", lw=0.8,
                        label=f"{ref} (simplified)" if j == 0 else None)
        ax.set(xlabel="time [s]", ylabel=f"{name} [{SIGNALS.get(name, (unit,))[0]}]",
               title=f"{title}: simplified (solid) vs MuJoCo (dashed)")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        written.append(_save(fig, out_dir / f"transfer_{name}.png"))
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    tmp = path.with_name(path.stem + ".part.png")
    fig.tight_layout()
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path


def mujoco_settings(record: RunRecord) -> str:
    mj = record.scenario.mujoco
    return (f"friction = {mj.friction}, actuation = {mj.actuation}, physics step = "
            f"{mj.timestep:g} s, control period = {record.scenario.simulation.dt:g} s")


