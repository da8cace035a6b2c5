"""Calibrated variants of a sweep: the controller's ``[model]`` calibrated on MuJoCo at each point.

A ``[[variant]]`` with ``calibrate = true`` (or ``calibrate = {at = {...}, duration = ...}``)
gives the controller, at every point, the model ``snake-mj calibrate`` identifies for that
point's robot, ground and physics (snake_mj.studies.calibrate.identify: the probe, the fit set
on MuJoCo, the fit; no held-out runs). ``at``: keys set on the point before it is calibrated
(e.g. ``formation.v_d`` at the design speed, so one calibration serves every speed of a
robot); ``duration``: each calibration experiment's simulated time [s].

:class:`Calibrate` is the variant's setting (parsed here for studies.sweep.spec);
:func:`calibration_key` names a calibration by what it reads (the point's single-robot
calibration scenario, the duration and the code version), so points and variants that need
the same calibration share it; :class:`CalibrationJob` is what a worker runs (the sweep engine
runs every calibration a plan needs first, on the same executor, and keeps each result in
``rows/`` as ``calibration-<key>.parquet``); :func:`apply` gives a task its calibrated model,
or the row of a point whose calibration failed (outcome ``calibration_failed``).

Runs nothing itself; the engine (studies.sweep.engine) decides when.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import socket
import time
import tomllib
import traceback
from dataclasses import dataclass
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.core.params import ConfigError

PREFIX = "calibration-"
"""Row-store key prefix of a calibration's result (never a task key: those are hex)."""
MODEL_COLUMNS = ("c_t", "c_n", "lambda1", "lambda2")
"""The calibrated parameters (snake_mj.analysis.calibration.PARAMETERS), as the
``calibrated.<name>`` columns of a calibrated variant's rows."""


@dataclass(frozen=True)
class Calibrate:
    """How a variant calibrates: ``at`` (dotted key, value) pairs set on each point before its
    calibration, ``duration`` [s] of each calibration experiment (``snake-mj calibrate
    --duration``; default its default)."""

    at: tuple[tuple[str, Any], ...] = ()
    duration: float | None = None

    def describe(self) -> str:
        parts = [f"{k}={v}" for k, v in self.at]
        if self.duration is not None:
            parts.append(f"{self.duration:g} s experiments")
        return "calibrated" + (f" ({', '.join(parts)})" if parts else " at the point")

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"at": dict(self.at)}
        if self.duration is not None:
            out["duration"] = self.duration
        return out


def parse(raw: Any, where: str, *, check_key, flatten) -> Calibrate | None:
    """A variant's ``calibrate`` value: false / absent (None), true, or a table with ``at``
    (dotted keys) and ``duration`` [s]. ``check_key`` and ``flatten`` are the sweep file's
    key checks (studies.sweep.spec)."""
    if raw is None or raw is False:
        return None
    if raw is True:
        return Calibrate()
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}.calibrate = {raw!r}: expected true, false or a table "
                          "{at = {...}, duration = ...}")
    unknown = sorted(set(raw) - {"at", "duration"})
    if unknown:
        raise ConfigError(f"{where}.calibrate.{unknown[0]}: unknown key (allowed keys: at, duration)")
    at = raw.get("at", {})
    if not isinstance(at, dict):
        raise ConfigError(f"{where}.calibrate.at = {at!r}: expected a table of dotted keys")
    pairs = tuple(flatten(at))
    for key, _ in pairs:
        check_key(key, f"{where}.calibrate.at")
    duration = raw.get("duration")
    if duration is not None:
        rng = cfg.field_range("simulation.duration")
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or duration not in rng:
            raise ConfigError(f"{where}.calibrate.duration = {duration!r}: allowed range is {rng}")
        duration = float(duration)
    return Calibrate(pairs, duration)


def calibration_scenario(scenario: cfg.Scenario, how: Calibrate, assign) -> cfg.Scenario:
    """The single-robot scenario the point's calibration runs (studies.calibrate.single_robot
    of ``scenario`` with ``how.at`` set; its start-up options and ``[model]`` reset: the
    calibration's open-loop runs read neither). ``assign`` sets a dotted key (spec's)."""
    from snake_mj.studies.calibrate import single_robot
    data = cfg.to_dict(scenario)
    for key, value in how.at:
        assign(data, key, value, scenario.n_robots, f"calibrate.at ({key})")
    sc = cfg.from_dict(data)
    sc = single_robot(sc).replace(name="calibration", startup=cfg.StartupConfig(),
                                  model=cfg.ModelConfig())
    return sc


def calibration_key(scenario: cfg.Scenario, how: Calibrate) -> str:
    """``calibration-`` and 20 hex digits: the code version, the calibration scenario's TOML
    and the experiment duration."""
    from snake_mj.studies.sweep.task import code_version
    text = "\0".join((code_version(), "calibration", cfg.dumps_toml(scenario), repr(how.duration)))
    return PREFIX + hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class CalibrationJob:
    """One calibration for a worker: ``key`` (:func:`calibration_key`), the calibration
    scenario as TOML, the experiment ``duration`` [s] (None: the default)."""

    key: str
    scenario_toml: str
    duration: float | None = None

    def run(self) -> dict[str, Any]:
        """The calibration's result row: ``status`` ``completed`` with ``calibrated.<p>`` for each
        of :data:`MODEL_COLUMNS` (and which were ``fixed``), ``failed`` with the reason (the
        snake does not move, a run diverged, the design does not fit: a result, kept), or
        ``error`` (anything else: run again by ``--resume``)."""
        from snake_mj.analysis.calibration import CalibrationFailed
        from snake_mj.studies.calibrate import DURATION_S, identify
        row = self._base()
        t0 = time.perf_counter()
        try:
            sc = cfg.from_dict(tomllib.loads(self.scenario_toml))
            ident = identify(sc, duration=self.duration if self.duration is not None else DURATION_S)
            row.update({"status": "completed", "failure": None, "error": None,
                        "fixed": ",".join(sorted(ident.result.fixed)),
                        **{f"calibrated.{n}": v for n, v in ident.model().items()}})
        except (ConfigError, CalibrationFailed) as exc:
            row.update({"status": "failed", "failure": str(exc), "error": None})
        except KeyboardInterrupt:
            row.update({"status": "error", "failure": "KeyboardInterrupt inside the worker",
                        "error": traceback.format_exc()})
        except Exception as exc:  # noqa: BLE001 - the sweep goes on; the rows say what happened
            row.update({"status": "error", "failure": f"{type(exc).__name__}: {exc}",
                        "error": traceback.format_exc()})
        row["wall_s"] = time.perf_counter() - t0
        return row

    def crash_result(self, message: str) -> dict[str, Any]:
        """The result of a calibration whose worker died (run again by ``--resume``)."""
        return {**self._base(), "worker": None, "status": "error", "failure": message,
                "error": message}

    def _base(self) -> dict[str, Any]:
        from snake_mj.studies.sweep.task import code_version
        return {"key": self.key, "kind": "calibration", "code_version": code_version(),
                "worker": f"{socket.gethostname()}:{os.getpid()}"}


def usable(result: dict[str, Any] | None) -> bool:
    """Whether ``result`` (a calibration row read back) is a result of this code, kept
    (``completed`` or ``failed``; an ``error`` is run again)."""
    from snake_mj.studies.sweep.task import code_version
    return (result is not None and result.get("kind") == "calibration"
            and result.get("code_version") == code_version()
            and result.get("status") in ("completed", "failed"))


def apply(task, result: dict[str, Any]):
    """``task`` (a calibrated variant's) with the calibrated ``[model]`` in its scenario, or,
    when the calibration did not complete, the row that says so (status ``failed``, failure
    signal ``calibration``; nothing runs)."""
    from snake_mj.studies.sweep.task import base_row
    if result.get("status") == "completed":
        sc = cfg.from_dict(tomllib.loads(task.scenario_toml))
        model = {n: result[f"calibrated.{n}"] for n in MODEL_COLUMNS}
        sc = sc.replace(model=model)
        return dataclasses.replace(task, scenario_toml=cfg.dumps_toml(sc))
    row = base_row(task)
    row.update({"status": "failed", "completed": False,
                "failure": f"calibration failed: {result.get('failure')}",
                "failure_time_s": None, "failure_signal": "calibration",
                "outcome": "calibration_failed", "error": None, "wall_s": 0.0,
                "duration_s": 0.0})
    return row


def model_columns(scenario: cfg.Scenario) -> dict[str, float]:
    """The ``calibrated.<name>`` columns of a calibrated task's row: the controller's model."""
    believed = scenario.controller_model()
    return {f"calibrated.{n}": float(getattr(believed, n)) for n in MODEL_COLUMNS}
