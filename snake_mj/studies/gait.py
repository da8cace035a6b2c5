"""An open-loop gait run (``snake-mj gait``): the gait (10) at a fixed frequency with no
steering or speed control, for the mean forward speed and heading drift (``gait.json``)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from snake_mj.analysis.metrics import gait_metrics
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import config as cfg
from snake_mj.core.joint_map import JointMap
from snake_mj.core.output_dir import OutputDir, write_json, write_text
from snake_mj.simulation.runner import RunFailed, simulate
from snake_mj.studies.run import failure_note, write_error_log

log = logging.getLogger(__name__)


@dataclass
class GaitResult:
    """``gait.json``'s content (``data``), the output directory and the files written."""

    data: dict[str, Any]
    out: Path
    files: list[Path]


def gait_scenario(scenario: cfg.Scenario, *, plant: str, amplitude_rad: float, phase_deg: float,
                  servo_kp: float | None = None, servo_kd: float | None = None) -> cfg.Scenario:
    """``scenario`` with the gait amplitude (given as a joint angle [rad], turned into the
    plant's joint units) and phase shift [deg], and MuJoCo servo gains when given (they make
    the actuation a servo)."""
    changes: dict[str, Any] = {"gait.phase_shift_deg": phase_deg}
    amplitude = amplitude_rad
    if plant == "mujoco":
        amplitude = float(JointMap.from_scenario(scenario).to_phi(amplitude_rad))
        changes["mujoco.actuation"] = "servo" if (servo_kp or servo_kd) else scenario.mujoco.actuation
        if servo_kp:
            changes["mujoco.servo_kp"] = servo_kp
        if servo_kd:
            changes["mujoco.servo_kd"] = servo_kd
    elif servo_kp or servo_kd:
        raise cfg.ConfigError("--kp/--kd: servo gains apply to --plant mujoco only")
    changes["gait.amplitude"] = float(amplitude)
    return scenario.replace(**changes)


def run_gait(scenario: cfg.Scenario, *, out: str | Path, plant: str, omega: float,
             force: bool = False, **reported: float) -> GaitResult:
    """Run ``scenario`` (see :func:`gait_scenario`) in open loop at gait frequency ``omega``
    [rad/s] and write ``gait.json`` (with ``reported`` values copied in) and ``scenario.toml``."""
    out_dir = OutputDir(Path(out), planned=["gait.json", "scenario.toml"], force=force)
    with out_dir as stage:
        try:
            record = simulate(scenario, plant=plant, controller=OpenLoopGait(scenario, omega=omega))
            completed = True
        except RunFailed as exc:
            record, completed = exc.record, False
            log.warning(failure_note(record, out_dir.path))
        data = gait_metrics(record, **reported, omega=omega)
        data["completed"] = completed
        write_json(data, stage / "gait.json")
        write_text(stage / "scenario.toml", cfg.dumps_toml(scenario))
        paths = out_dir.commit(["gait.json", "scenario.toml", *write_error_log(record, stage)],
                               completed=completed)
    return GaitResult(data, out_dir.path, paths)
