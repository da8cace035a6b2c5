"""Comparison of one scenario's runs on the two plants: ``transfer.json`` (every metric of
the metrics.json contract for both plants and their difference) and ``transfer.md`` (the same
as a markdown table), from the two runs' metrics."""

from __future__ import annotations

import math
from typing import Any

from snake_mj.analysis.metrics import flatten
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


