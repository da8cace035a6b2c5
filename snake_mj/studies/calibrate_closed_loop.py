"""The calibration's closed-loop check: does the calibrated model predict the closed loop?

:func:`closed_loop_check` runs the calibration's scenario itself (every robot, its controller
and duration) in closed loop on MuJoCo, under the paper's controller model and under the
calibrated one, and on the simplified plant as each model describes the snake: the paper's
robot under the paper's controller, the calibrated robot (c_n, λ2) under the calibrated
controller, and the calibrated robot with the fitted heading sway (``robot.sway_*``,
snake_mj.analysis.sway) under it. Each model's prediction error is (model − MuJoCo) of the
mean λ̇ and v_t over the last :data:`LAST_S` seconds ([%]) and of the mean cross-track error
there (the bias, [m]), per robot. A run that fails is reported with its time and reason; its
errors are None. Used by :func:`snake_mj.studies.calibrate.run_calibration` (``snake-mj
calibrate``); docs/calibration.md says what the rows mean.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snake_mj.core import config as cfg
from snake_mj.simulation.runner import RunFailed, simulate

LAST_S = 10.0
"""The window of the means [s] (the end of the run)."""
MIN_DURATION_S = 20.0
"""Shortest closed-loop run [s]: the window plus a start-up of the same length."""
MODELS = ("paper", "calibrated", "calibrated_sway")
"""The predictions, in report order: the paper's model, the calibrated c_n, λ2, and those with
the heading sway."""


def _robot(scenario: cfg.Scenario, values: dict[str, float]) -> dict:
    return {**cfg.to_dict(scenario)["robot"], **values}


def _means(record) -> dict[str, list[float]]:
    t = np.asarray(record.t)
    keep = t >= t[-1] - LAST_S
    return {name: np.asarray(record[name], dtype=float)[keep].mean(axis=0).tolist()
            for name in ("lambda_dot", "vt", "cross_track")}


def _run(scenario: cfg.Scenario, plant: str, duration: float) -> dict[str, Any]:
    try:
        rec = simulate(scenario, plant=plant, duration=duration, link_poses=False)
    except RunFailed as exc:
        if exc.interrupt is not None:
            raise exc.interrupt from None
        return {"failed": str(exc), "t_end": float(exc.record.t[-1]) if len(exc.record.t) else 0.0}
    return {"means": _means(rec)}


def closed_loop_check(scenario: cfg.Scenario, model: dict[str, float], sway: dict[str, float],
                      *, duration: float) -> dict[str, Any]:
    """The closed loops of ``scenario`` (module docstring) for ``duration`` [s] with the
    calibrated ``[model]`` ``model`` (c_t, c_n, λ1, λ2) and the fitted ``sway`` (sway_sin,
    sway_cos [rad/m]). Returns {"duration_s", "last_s", "runs": {name: {"means": {signal:
    per-robot list}} or {"failed", "t_end"}}, "errors": {model: {"lambda_dot_pct", "vt_pct",
    "cross_track_m": per-robot lists or None}}}."""
    calibrated = scenario.replace(model=model)
    runs = {
        "mujoco_paper": _run(scenario, "mujoco", duration),
        "mujoco_calibrated": _run(calibrated, "mujoco", duration),
        "paper": _run(scenario, "simplified", duration),
        "calibrated": _run(calibrated.replace(robot=_robot(scenario, model)), "simplified", duration),
        "calibrated_sway": _run(calibrated.replace(robot=_robot(scenario, {**model, **sway})),
                                "simplified", duration),
    }
    errors = {}
    for name in MODELS:
        ref = runs["mujoco_paper" if name == "paper" else "mujoco_calibrated"]
        got = runs[name]
        if "means" not in ref or "means" not in got:
            errors[name] = None
            continue
        m, r = got["means"], ref["means"]
        errors[name] = {
            "lambda_dot_pct": [100.0 * (a / b - 1.0) for a, b in zip(m["lambda_dot"], r["lambda_dot"])],
            "vt_pct": [100.0 * (a / b - 1.0) for a, b in zip(m["vt"], r["vt"])],
            "cross_track_m": [a - b for a, b in zip(m["cross_track"], r["cross_track"])]}
    return {"duration_s": duration, "last_s": LAST_S, "runs": runs, "errors": errors}


__all__ = ["LAST_S", "MIN_DURATION_S", "MODELS", "closed_loop_check"]
