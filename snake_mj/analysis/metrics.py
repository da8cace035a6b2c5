"""Tracking metrics of a run, computed from its :class:`~snake_mj.simulation.record.RunRecord`.

:func:`compute_metrics` returns the ``metrics.json`` contract (docs/outputs.md); other tools
read it, so its keys only grow. Every value is a plain float (NaN becomes ``null`` in JSON),
but for the run's description (scenario, plant, failure, ``outcome``: how the run ended, one of
:data:`snake_mj.analysis.envelope.OUTCOMES`, and the evidence it is judged on).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from snake_mj.analysis.envelope import EVIDENCE, HEADING_LOSS, LAMBDA_DOT_BURST, outcome
from snake_mj.simulation.record import RunRecord

FINAL_KEYS = ("px", "py", "theta", "vt", "vt_ref", "lambda_dot", "phi_o", "cross_track",
              "pt_err", "sync_err")
RMS_KEYS = ("joint_err", "heading_err", "cross_track", "vt_err", "sync_err")
MEAN_KEYS = ("vt", "cross_track", "sync_err", "lambda_dot", "phi_o", "pt_err")
WINDOW_S = 10.0
"""Length of the final window of the rms_last_10s / mean_last_10s statistics [s]."""
JOINT_SETTLE_S = 5.0
"""max_abs.joint_err_after_5s ignores the first 5 s (the initial transient of (13))."""


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _stat(fn, x: np.ndarray) -> float | None:
    """fn(x) as a metric value; None for no samples (a run that failed at its first step)."""
    return _f(fn(x)) if x.size else None


def last_window(t: np.ndarray) -> np.ndarray:
    """(T,) mask of the samples in the final WINDOW_S of the time axis ``t`` [s]."""
    return t >= (t[-1] if len(t) else 0.0) - WINDOW_S - 1e-9


def window_text(duration_s: float) -> str:
    """The final window of a run of ``duration_s`` [s] in words: "the last 10 s", or for a run
    shorter than WINDOW_S (whose window is all of it) "the whole 5 s run"."""
    if duration_s >= WINDOW_S:
        return f"the last {WINDOW_S:g} s"
    return f"the whole {duration_s:.3g} s run"


def _first_time(t: np.ndarray, x: np.ndarray, limit: float) -> float | None:
    """The first sample time [s] where |x| of any robot exceeds ``limit`` (None: never)."""
    if not len(t):
        return None
    with np.errstate(invalid="ignore"):
        over = np.abs(np.asarray(x, dtype=float).reshape(len(t), -1)) > limit
    hit = np.flatnonzero(over.any(axis=1))
    return round(float(t[hit[0]]), 9) if hit.size else None


def outcome_evidence(record: RunRecord) -> dict[str, float | None]:
    """What :func:`snake_mj.analysis.envelope.outcome` reads from the record
    (:data:`~snake_mj.analysis.envelope.EVIDENCE`): ``lambda_dot_burst_s``, the first time
    |λ̇| > LAMBDA_DOT_BURST, and ``heading_loss_s``, the first time |θ − θ_ref| > HEADING_LOSS,
    over all robots [s]; None where it never happens (or the signal is not recorded)."""
    return {"lambda_dot_burst_s": _first_time(record.t, record.get("lambda_dot"), LAMBDA_DOT_BURST),
            "heading_loss_s": _first_time(record.t, record.get("heading_err"), HEADING_LOSS)}


def run_outcome(metrics: dict[str, Any], v_d: float) -> str | None:
    """:func:`~snake_mj.analysis.envelope.outcome` of a run from its metrics (the default
    criteria; ``v_d`` [m/s]: the formation speed the speed criterion compares with)."""
    row = {**flatten(metrics), "completed": metrics["completed"], "plant": metrics["plant"],
           "failure_signal": metrics["failure_signal"], "v_d": v_d,
           **{k: metrics.get(k) for k in EVIDENCE}}
    return outcome(row)


def compute_metrics(record: RunRecord) -> dict[str, Any]:
    """The metrics of one run (see the module docstring). Statistics that overflow (a run
    that diverged to huge values) are null, without a warning."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _metrics(record)


def _metrics(record: RunRecord) -> dict[str, Any]:
    t = record.t
    sc = record.scenario
    window = last_window(t)
    settled = t >= JOINT_SETTLE_S - 1e-9
    robots = []
    for j, rb in enumerate(sc.formation.robots):
        def sig(name, j=j):
            return record.get(name)[:, j]

        robots.append({
            "id": rb.id,
            "y_path": rb.y_path,
            "final": {k: _stat(lambda x: x[-1], sig(k)) for k in FINAL_KEYS},
            "rms_last_10s": {k: _stat(lambda x: np.sqrt(np.mean(x ** 2)), sig(k)[window])
                             for k in RMS_KEYS},
            "mean_last_10s": {k: _stat(np.mean, sig(k)[window]) for k in MEAN_KEYS},
            "max_abs": {
                "phi_o": _stat(lambda x: np.max(np.abs(x)), sig("phi_o")),
                "joint_err_after_5s": _stat(lambda x: np.max(np.abs(x)), sig("joint_err")[settled]),
            },
        })
    sync_final = [abs(r["final"]["sync_err"]) for r in robots if r["final"]["sync_err"] is not None]
    wall = float(record.meta.get("wall_s", float("nan")))
    duration = round(float(t[-1]), 9) if len(t) else 0.0
    out = {
        "scenario": sc.name,
        "plant": record.plant,
        "duration_s": duration,
        "dt_s": sc.simulation.dt,
        "wall_s": wall,
        "realtime_factor": _f(duration / wall) if wall > 0 else None,
        "completed": bool(record.meta.get("completed", True)),
        "failure": record.meta.get("failure"),
        "failure_time_s": (round(float(record.meta["failure_time_s"]), 9)
                           if "failure_time_s" in record.meta else None),
        "failure_signal": record.meta.get("failure_signal"),
        **outcome_evidence(record),
        "controller": record.meta.get("controller"),
        "seed": sc.simulation.seed,
        "faults": record.meta.get("faults", []),
        "robots": robots,
        "formation": {"max_abs_sync_err_final": _f(max(sync_final)) if sync_final else None},
    }
    head = list(out).index("completed") + 1   # the outcome next to completed and failure
    items = list(out.items())
    return dict([*items[:head], ("outcome", run_outcome(out, sc.formation.v_d)), *items[head:]])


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


def summary_table(metrics: dict[str, Any]) -> str:
    """A short plain-text table of a run's metrics, one row per robot."""
    head = (f"{metrics['scenario']} on {metrics['plant']}: {metrics['duration_s']:.1f} s simulated "
            f"in {metrics['wall_s']:.2f} s (x{metrics['realtime_factor'] or float('nan'):.1f} real time)")
    cols = ("robot", "cross_track", "heading_err", "vt", "vt_ref", "sync_err", "|phi_o|max")
    rows = [cols]
    for r in metrics["robots"]:
        fin, rms = r["final"], r["rms_last_10s"]

        def fmt(v):
            return "nan" if v is None else f"{v:+.4f}"
        rows.append((str(r["id"]), fmt(fin["cross_track"]), fmt(rms["heading_err"]), fmt(fin["vt"]),
                     fmt(fin["vt_ref"]), fmt(fin["sync_err"]), fmt(r["max_abs"]["phi_o"])))
    widths = [max(len(row[i]) for row in rows) for i in range(len(cols))]
    lines = [head, "  ".join(c.rjust(w) for c, w in zip(rows[0], widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in rows[1:]]
    lines.append(f"(final samples; heading_err is the rms over {window_text(metrics['duration_s'])}; "
                 "lengths in m, angles in rad, speeds in m/s)")
    return "\n".join(lines)


def gait_metrics(record: RunRecord, **gait: float) -> dict[str, Any]:
    """``gait.json`` of an open-loop gait run (one entry per robot, robot 1 first at top level).

    mean_forward_speed [m/s]: centre-of-mass displacement along the initial heading over the
    second half of the run, divided by that half's duration. heading_drift [rad]: θ(end) - θ(0).
    """
    t = record.t
    half = int(np.searchsorted(t, t[-1] / 2.0))
    span = t[-1] - t[half]
    per_robot = []
    for j in range(record.n_robots):
        th0 = record["theta"][0, j]
        dx = record["px"][-1, j] - record["px"][half, j]
        dy = record["py"][-1, j] - record["py"][half, j]
        speed = (dx * np.cos(th0) + dy * np.sin(th0)) / span if span > 0 else float("nan")
        per_robot.append({"id": j + 1, "mean_forward_speed": _f(speed),
                          "heading_drift": _f(record["theta"][-1, j] - th0)})
    return {"scenario": record.scenario.name, "plant": record.plant,
            "duration_s": float(t[-1]), **{k: float(v) for k, v in gait.items()},
            "mean_forward_speed": per_robot[0]["mean_forward_speed"],
            "heading_drift": per_robot[0]["heading_drift"], "robots": per_robot}
