"""One sweep point on one plant -> one table row: the function every worker runs.

:class:`Task` carries what a worker needs (the resolved scenario as TOML text, so it pickles
small and means the same on any machine); :func:`run_task` simulates it and returns the row:
the axis values, ``status`` / ``completed`` / ``failure`` / ``failure_time_s`` /
``failure_signal`` / ``outcome`` (with the default criteria; the table's is the sweep's, see
:func:`with_outcome`) and its evidence, the flattened metrics.json, ``wall_s`` and provenance. The same task
gives the same row on any worker, except ``wall_s`` and ``worker`` (a run is deterministic).
:func:`task_key` names a row: a hash of the code version, the plant, the resolved scenario
and the convergence setting.
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import time
import tomllib
import traceback
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from snake_mj.analysis.envelope import EVIDENCE
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.core import config as cfg

NONDETERMINISTIC = ("wall_s", "realtime_factor", "worker", "half_step_wall_s", "cpu_s")
"""Columns that differ between runs of the same task (timings, where it ran)."""
STATUSES = ("completed", "failed", "error")
"""``completed``: ran its whole duration; ``failed``: the run stopped (divergence, a guard;
a result); ``error``: the worker could not produce a result (it crashed, raised outside
the run, or a KeyboardInterrupt stopped the run inside it). Only ``error`` rows are run
again by ``--resume``."""


@lru_cache(maxsize=None)
def code_version() -> str:
    """``<package version>+<12 hex digits of a hash of every snake_mj source file>``."""
    import snake_mj
    root = Path(snake_mj.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return f"{snake_mj.__version__}+{digest.hexdigest()[:12]}"


@dataclass(frozen=True)
class Task:
    """Point ``point`` of a sweep on ``plant``.

    ``scenario_toml``: the resolved scenario; ``values``: the axis values (by key);
    ``convergence``: also run at half the physics step and estimate each metric's step error
    (MuJoCo only); ``key``: :func:`task_key` of the rest; ``variant``: the sweep variant's
    name (None in a sweep without variants: its rows have no ``variant`` column). The
    variant is not part of the key: variants whose resolved scenarios are the same share
    one run.
    """

    point: int
    plant: str
    scenario_toml: str
    values: tuple[tuple[str, Any], ...]
    convergence: bool = False
    key: str = ""
    variant: str | None = None
    calibration: Any = None
    """The calibration (a studies.sweep.calibrated.CalibrationJob) whose model the
    controller gets before the run (None: the scenario's model); its key is part of the
    task's key."""

    @classmethod
    def make(cls, point: int, plant: str, scenario: cfg.Scenario, values: dict[str, Any],
             convergence: bool = False, variant: str | None = None,
             calibration: Any = None) -> "Task":
        text = cfg.dumps_toml(scenario)
        conv = convergence and plant == "mujoco"
        identity = cfg.dumps_toml(run_identity(scenario, plant))
        if calibration is not None:
            identity += f"\0{calibration.key}"
        return cls(point, plant, text, tuple(values.items()), conv,
                   task_key(plant, identity, conv), variant, calibration)

    def run(self) -> dict[str, Any]:
        """:func:`run_task` of this task (what a worker calls)."""
        return run_task(self)

    def crash_result(self, message: str) -> dict[str, Any]:
        """The ``error`` row of this task when its worker died (``message`` says how)."""
        row = base_row(self)
        row["worker"] = None
        row.update(error_columns(message))
        return row

    def mismatch(self, row: dict[str, Any]) -> str | None:
        """Why ``row`` (read from this task's row file) is not the result of this task's run
        (its key, plant, code version, or an axis value both have, differ), or None."""
        from snake_mj.studies.sweep.table import to_arrow
        for col, want in (("key", self.key), ("plant", self.plant),
                          ("code_version", code_version())):
            if row.get(col) != want:
                return f"its {col} is {row.get(col)!r}"
        stored = to_arrow([{f"axis.{k}": v for k, v in self.values}]).to_pylist()[0]
        for col, want in stored.items():   # as a row file holds them (NaN as null, ...)
            if col in row and row[col] != want:
                return f"its {col} is {row[col]!r}, not {want!r}"
        return None

    def as_row_of(self, row: dict[str, Any]) -> dict[str, Any]:
        """``row`` (the result of a task with this one's key) with this task's point and axis
        values (and variant): points and variants whose runs are the same share one run."""
        out = {k: v for k, v in row.items() if not k.startswith("axis.") and k != "variant"}
        out["point"] = self.point
        if self.variant is not None:
            out["variant"] = self.variant
        out.update({f"axis.{k}": v for k, v in self.values})
        return out


def execute(job) -> dict[str, Any]:
    """What every worker runs: ``job.run()`` (a :class:`Task`, or a calibration:
    studies.sweep.calibrated.CalibrationJob)."""
    return job.run()


def run_identity(scenario: cfg.Scenario, plant: str) -> cfg.Scenario:
    """The part of ``scenario`` a run on ``plant`` depends on: not its name; and the
    simplified plant and snake_mj's own controllers never read the ``[mujoco]`` table, so
    there it is reset to its defaults (sweep points that differ only in it share one
    simplified run)."""
    sc = scenario.replace(name="scenario")
    if plant == "simplified" and scenario.controller.startswith("snake_mj."):
        return sc.replace(mujoco=cfg.MujocoConfig())
    return sc


def task_key(plant: str, scenario_toml: str, convergence: bool) -> str:
    """20 hex digits naming a row: code version, plant, the resolved scenario's
    :func:`run_identity`, convergence."""
    h = hashlib.sha256("\0".join((code_version(), plant, scenario_toml, str(convergence))).encode())
    return h.hexdigest()[:20]


def _scenario(task: Task) -> cfg.Scenario:
    return cfg.from_dict(tomllib.loads(task.scenario_toml))


def _simulate(sc: cfg.Scenario, plant: str) -> tuple[dict[str, Any], Any]:
    from snake_mj.simulation.runner import RunFailed, simulate
    try:
        record = simulate(sc, plant=plant, link_poses=False)
    except RunFailed as exc:
        record = exc.record
        if record.meta.get("failure_signal") == "interrupted":   # no result: see run_task
            t = record.meta.get("failure_time_s")
            raise KeyboardInterrupt(f"at t = {t:.3f} s" if t is not None else "") from None
    return compute_metrics(record), record


def run_task(task: Task) -> dict[str, Any]:
    """Simulate ``task`` and return its row (never raises for a failed run; an exception
    outside the run gives an ``error`` row with the message, and so does a KeyboardInterrupt
    raised in the worker: a run stopped by one has no result, and the user's interrupt of
    the sweep stops the sweep in its own process, never here)."""
    row = base_row(task)
    cpu0 = time.process_time()
    try:
        sc = _scenario(task)
        metrics, record = _simulate(sc, task.plant)
        row.update(metrics_columns(metrics))
        row["v_d"] = sc.formation.v_d
        if task.calibration is not None:
            from snake_mj.studies.sweep.calibrated import model_columns
            row.update(model_columns(sc))
        if task.convergence:
            half = sc.replace(**{"mujoco.timestep": sc.mujoco.timestep / 2})
            t0 = time.perf_counter()
            m_half, _ = _simulate(half, task.plant)
            row["half_step_wall_s"] = time.perf_counter() - t0
            row["half_step_completed"] = bool(m_half["completed"])
            row.update(step_errors(flatten(metrics), flatten(m_half)))
    except KeyboardInterrupt as exc:   # raised by the controller or the plant: not a result
        where = f" {exc}" if str(exc) else ""
        row.update(error_columns(f"KeyboardInterrupt inside the worker{where} (raised by the run's "
                                 "code, not the user's interrupt of the sweep)",
                                 traceback.format_exc()))
    except Exception as exc:  # noqa: BLE001 - the sweep goes on; the row says what happened
        row.update(error_columns(f"{type(exc).__name__}: {exc}", traceback.format_exc()))
    row["cpu_s"] = time.process_time() - cpu0   # the worker's CPU time for the whole task
    return row


def base_row(task: Task) -> dict[str, Any]:
    """The columns every row has before it runs: point, key, plant, (variant,) axis values,
    provenance."""
    row: dict[str, Any] = {"point": task.point, "key": task.key, "plant": task.plant}
    if task.variant is not None:
        row["variant"] = task.variant
    row.update({f"axis.{k}": v for k, v in task.values})
    row.update({"code_version": code_version(), "worker": f"{socket.gethostname()}:{os.getpid()}"})
    return row


def metrics_columns(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics.json contract as row columns (robot and formation metrics flattened)."""
    completed = bool(metrics["completed"])
    cols = {"status": "completed" if completed else "failed", "completed": completed,
            "failure": metrics["failure"], "failure_time_s": metrics.get("failure_time_s"),
            "failure_signal": metrics.get("failure_signal"), "outcome": metrics.get("outcome"),
            **{k: metrics.get(k) for k in EVIDENCE},
            "duration_s": metrics["duration_s"], "wall_s": metrics["wall_s"],
            "realtime_factor": metrics["realtime_factor"], "error": None}
    cols.update(flatten(metrics))
    return cols


def with_outcome(row: dict[str, Any], criteria) -> dict[str, Any]:
    """``row`` with its ``outcome`` judged on the sweep's ``criteria``
    (:func:`snake_mj.analysis.envelope.outcome`; a worker judged it on the default ones)."""
    from snake_mj.analysis.envelope import outcome
    return {**row, "outcome": outcome(row, criteria)}


def error_columns(message: str, trace: str | None = None) -> dict[str, Any]:
    """The columns of a point the worker could not run (or crashed on)."""
    return {"status": "error", "completed": False, "failure": message, "failure_time_s": None,
            "failure_signal": "worker", "outcome": "error", "error": trace or message}


def step_errors(full: dict[str, float | None], half: dict[str, float | None]) -> dict[str, float | None]:
    """Richardson estimate of each metric's physics-step error at the sweep's step h:
    ``m(h) - m*`` with ``m* = 2 m(h/2) - m(h)`` (first order: the error halves with the step,
    measured in docs/sweeps.md), i.e. ``2 (m(h) - m(h/2))``, as ``step_error.<metric>``."""
    out: dict[str, float | None] = {}
    for k, v in full.items():
        w = half.get(k)
        ok = v is not None and w is not None and math.isfinite(v) and math.isfinite(w)
        out[f"step_error.{k}"] = 2.0 * (v - w) if ok else None
    return out
