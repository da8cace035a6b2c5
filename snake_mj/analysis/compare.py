"""Comparison of one scenario's runs on the two plants: ``transfer.json`` (every metric of
the metrics.json contract for both plants and their difference) and ``transfer.md`` (the same
as a markdown table), from the two runs' metrics. With a calibrated controller model there are
three runs (:data:`RUNS3`: simplified, MuJoCo with the paper's model, MuJoCo with the
calibrated one): :func:`compare3`, the per-robot :func:`closed_loop_summary` (tracking errors,
gait-frequency gap, start-up peak of λ̇) and :func:`markdown3`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from snake_mj.analysis.metrics import flatten, last_window
from snake_mj.simulation.record import RunRecord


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


def mujoco_settings(record: RunRecord) -> str:
    mj = record.scenario.mujoco
    return (f"friction = {mj.friction}, actuation = {mj.actuation}, physics step = "
            f"{mj.timestep:g} s, control period = {record.scenario.simulation.dt:g} s")


# --------------------------------------------------------------------------------------------
# Three closed loops: simplified plant, MuJoCo with the paper's model, MuJoCo with a calibrated
# controller model (``snake-mj transfer --calibrated``).
# --------------------------------------------------------------------------------------------

RUNS3 = ("simplified", "mujoco", "mujoco_calibrated")
"""The three runs of a calibrated transfer, in column order."""
RUN_TITLES = {"simplified": "simplified plant (paper model)", "mujoco": "MuJoCo, paper model",
              "mujoco_calibrated": "MuJoCo, calibrated model"}
"""Each run's column title."""
STARTUP_S = 5.0
"""The start-up window of the |λ̇| peak [s]."""


def compare3(simplified: dict[str, Any], mujoco: dict[str, Any],
             calibrated: dict[str, Any]) -> dict[str, Any]:
    """``transfer.json`` of a calibrated transfer: for every metric the three values and each
    MuJoCo run minus the simplified one (``difference``: paper model, ``difference_calibrated``)."""
    runs = dict(zip(RUNS3, (simplified, mujoco, calibrated)))
    flat = {k: flatten(m) for k, m in runs.items()}
    rows = {}
    for key in flat["simplified"]:
        row = {k: flat[k].get(key) for k in RUNS3}
        for name, col in (("difference", "mujoco"), ("difference_calibrated", "mujoco_calibrated")):
            va, vb = row["simplified"], row[col]
            row[name] = vb - va if (va is not None and vb is not None) else None
        rows[key] = row
    out: dict[str, Any] = {"scenario": simplified["scenario"]}
    for key in ("duration_s", "completed", "failure", "wall_s"):
        out[key] = {k: m[key] for k, m in runs.items()}
    out["metrics"] = rows
    return out


def startup_peak(record: RunRecord, *, window_s: float = STARTUP_S) -> list[float | None]:
    """max |λ̇| [rad/s] over the first ``window_s`` of the run, per robot (None: no samples)."""
    mask = record.t <= window_s + 1e-9
    lam = np.abs(record.get("lambda_dot")[mask])
    if not lam.size:
        return [None] * record.n_robots
    return [float(v) if math.isfinite(v) else None for v in lam.max(axis=0)]


def ripple(record: RunRecord) -> list[float | None]:
    """Standard deviation of λ̇ [rad/s] over the last 10 s, per robot: how much the speed
    loop modulates the gait frequency within a cycle (None: no samples)."""
    lam = record.get("lambda_dot")[last_window(record.t)]
    if not lam.size:
        return [None] * record.n_robots
    return [float(v) if math.isfinite(v) else None for v in lam.std(axis=0)]


def closed_loop_summary(records: dict[str, RunRecord], metrics: dict[str, dict[str, Any]],
                        prediction: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Per robot, for each run of :data:`RUNS3`: rms cross-track and heading error over the last
    10 s [m, rad], mean λ̇ over the last 10 s, its gap to the simplified plant's (the paper
    model's prediction) and its standard deviation (:func:`ripple`) [rad/s], the start-up peak of |λ̇| (first :data:`STARTUP_S`) [rad/s].
    ``prediction``: the metrics of the simplified plant run with the calibrated model as its
    robot, whose mean λ̇ is the calibrated model's prediction (``gap_to_own_model``)."""
    peaks = {k: startup_peak(records[k]) for k in RUNS3}
    ripples = {k: ripple(records[k]) for k in RUNS3}
    flat = {k: flatten(metrics[k]) for k in RUNS3}
    own = {"simplified": flat["simplified"], "mujoco": flat["simplified"]}
    if prediction is not None:
        own["mujoco_calibrated"] = flatten(prediction)
    rows = []
    for j, rb in enumerate(metrics["simplified"]["robots"]):
        key = f"robot{rb['id']}"
        lam_model = flat["simplified"][f"{key}.mean_last_10s.lambda_dot"]
        row: dict[str, Any] = {"id": rb["id"]}
        for k in RUNS3:
            lam = flat[k][f"{key}.mean_last_10s.lambda_dot"]
            entry = {
                "rms_cross_track": flat[k][f"{key}.rms_last_10s.cross_track"],
                "rms_heading_err": flat[k][f"{key}.rms_last_10s.heading_err"],
                "mean_lambda_dot": lam,
                "lambda_dot_gap": _sub(lam, lam_model),
                "lambda_dot_std": ripples[k][j],
                "startup_peak_lambda_dot": peaks[k][j],
            }
            if k in own:
                entry["lambda_dot_gap_to_own_model"] = _sub(
                    lam, own[k][f"{key}.mean_last_10s.lambda_dot"])
            row[k] = entry
        rows.append(row)
    return rows


def _sub(a: float | None, b: float | None) -> float | None:
    return a - b if (a is not None and b is not None) else None


SUMMARY_ROWS = (
    ("rms_cross_track", "rms cross-track, last 10 s [m]"),
    ("rms_heading_err", "rms heading error, last 10 s [rad]"),
    ("mean_lambda_dot", "mean λ̇, last 10 s [rad/s]"),
    ("lambda_dot_gap", "λ̇ gap to the simplified plant (paper model) [rad/s]"),
    ("lambda_dot_gap_to_own_model", "λ̇ gap to the controller's own model's prediction [rad/s]"),
    ("lambda_dot_std", "λ̇ ripple: its standard deviation, last 10 s [rad/s]"),
    ("startup_peak_lambda_dot", f"start-up peak of |λ̇|, first {STARTUP_S:g} s [rad/s]"),
)


def markdown3(transfer: dict[str, Any], mujoco_settings: str = "") -> str:
    """The calibrated transfer as markdown: the closed-loop summary per robot, then every
    metric in three columns."""

    def fmt(v):
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:+.4f}"

    lines = [f"# Transfer: {transfer['scenario']} (paper and calibrated controller models)", ""]
    if mujoco_settings:
        lines += [f"MuJoCo plant: {mujoco_settings}", ""]
    models = transfer.get("controller_models", {})
    for name in ("paper", "calibrated"):
        if name in models:
            m = models[name]
            lines.append(f"- {name} model: c_t = {m['c_t']:g}, c_n = {m['c_n']:g}, "
                         f"λ1 = {m['lambda1']:g}, λ2 = {m['lambda2']:g}")
    lines.append("")
    for plant in RUNS3:
        if not transfer["completed"][plant]:
            lines += [f"**{plant} run did not complete**: {transfer['failure'][plant]}", ""]
    head = "| | " + " | ".join(RUN_TITLES[k] for k in RUNS3) + " |"
    for rb in transfer.get("closed_loop", []):
        lines += [f"## Robot {rb['id']}", "", head, "|---|---:|---:|---:|"]
        for key, label in SUMMARY_ROWS:
            cells = [fmt(rb[k].get(key)) if key in rb[k] else "—" for k in RUNS3]
            lines.append(f"| {label.replace('|', chr(92) + '|')} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["The λ̇ gap is the run's mean λ̇ minus the simplified plant's (the paper model's "
              "prediction); the gap to the controller's own model compares the calibrated run "
              "with the simplified plant run on the calibrated model.", "",
              "## Every metric", "",
              "| metric | simplified | MuJoCo (paper) | MuJoCo (calibrated) | diff. paper | "
              "diff. calibrated |", "|---|---:|---:|---:|---:|---:|"]
    for key, row in transfer["metrics"].items():
        lines.append(f"| {key} | {fmt(row['simplified'])} | {fmt(row['mujoco'])} | "
                     f"{fmt(row['mujoco_calibrated'])} | {fmt(row['difference'])} | "
                     f"{fmt(row['difference_calibrated'])} |")
    lines += ["", "Lengths in m, angles in rad, speeds in m/s; diff. = MuJoCo − simplified."]
    return "\n".join(lines) + "\n"
