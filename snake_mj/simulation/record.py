"""The record of a run: one set of arrays that every sink (metrics, npz, rerun, video, plots)
reads. Simulation writes it; post-processing only reads it, so figures re-plot without
re-simulating (``RunRecord.load``).

Every array has a leading time axis ``T`` and a robot axis ``R``: scalars per robot are
(T, R), joint signals (T, R, N-1). ``SIGNALS`` lists the names and units; docs/outputs.md's table
(timeseries.npz) holds the same list (tests/test_docs.py checks it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snake_mj.core import config as cfg

# name -> (unit, description). State signals come from the plant, the rest from the controller
# or are derived from both (snake_mj.simulation.derived).
SIGNALS: dict[str, tuple[str, str]] = {
    "phi": ("m", "joint coordinates φ (simplified units)"),
    "v_phi": ("m/s", "joint velocities v_φ"),
    "theta": ("rad", "heading θ (continuous)"),
    "v_theta": ("rad/s", "heading rate v_θ"),
    "px": ("m", "centre of mass x"),
    "py": ("m", "centre of mass y"),
    "vt": ("m/s", "tangential velocity v_t"),
    "vn": ("m/s", "normal velocity v_n"),
    "pt": ("m", "tangential position p_t = ∫ v_t"),
    "u_bar": ("m/s^2", "joint accelerations ū of (12) at each sample"),
    "phi_ref": ("m", "joint references φ_ref (10)"),
    "phi_dot_ref": ("m/s", "joint reference velocities"),
    "phi_ddot_ref": ("m/s^2", "joint reference accelerations"),
    "theta_ref": ("rad", "heading reference θ_ref (14), filtered when configured"),
    "theta_ref_dot": ("rad/s", "θ̇_ref used in (17)"),
    "theta_los": ("rad", "unfiltered LOS heading -atan(e/Δ)"),
    "vt_ref": ("m/s", "reference velocity v_t,ref (51)"),
    "vt_ref_dot": ("m/s^2", "time derivative of v_t,ref"),
    "pt_ref": ("m", "reference position p_t,ref = ∫ v_t,ref"),
    "lambda": ("rad", "gait phase λ"),
    "lambda_dot": ("rad/s", "gait frequency λ̇"),
    "u_lambda": ("rad/s^2", "compensator input u_λ (35)"),
    "phi_o": ("m", "joint offset φ_o after the reference filter (19)"),
    "phi_o_cmd": ("m", "joint offset of the static compensator (17) before filtering"),
    "delta1": ("m/s^2/(rad/s)", "δ1 = ηC (28)"),
    "delta2": ("rad/s", "δ2 (30)"),
    "z1": ("m/s", "backstepping error z1 (24)"),
    "z2": ("rad/s", "backstepping error z2 = λ̇ - δ2"),
    "vt_guard": ("bool", "singularity guard of (17) active"),
    "delta1_guard": ("bool", "singularity guard of (29) active"),
    "link_pose": ("m, m, rad", "link centres and absolute angles (R, N, 3), MuJoCo runs"),
    # derived
    "pbar_x": ("m", "transformed position p̄_x"),
    "pbar_y": ("m", "transformed position p̄_y"),
    "vbar_n": ("m/s", "transformed normal velocity v̄_n"),
    "cross_track": ("m", "p̄_y - y_path"),
    "heading_err": ("rad", "θ - θ_ref"),
    "vt_err": ("m/s", "v_t - v_t,ref"),
    "pt_err": ("m", "p_t - p_t,ref"),
    "joint_err": ("m", "max over joints |φ - φ_ref|"),
    "sync_err": ("m", "argument of g in (51)"),
    # runs with [[faults]] (docs/faults.md); measured_<field> (the unit of <field>) holds what
    # the controller read where a measurement or delay fault changes it
    "fault_active": ("bool", "(T, F): fault i acts at the sample (the order of [[faults]])"),
    "ground_patch": ("-", "index of the ground patch each robot or link is on, -1 none"),
}


@dataclass
class RunRecord:
    """Arrays of one run.

    Attributes:
      scenario: the resolved scenario.
      plant: ``"simplified"`` or ``"mujoco"``.
      t: (T,) sample times [s] (every control period, first sample at 0).
      signals: name -> (T, R) or (T, R, N-1) array, names and units in :data:`SIGNALS`.
      meta: free-form run information (wall time, failure, versions).
    """

    scenario: cfg.Scenario
    plant: str
    t: np.ndarray
    signals: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_robots(self) -> int:
        return self.scenario.n_robots

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def get(self, name: str) -> np.ndarray:
        """The signal, or NaN of the right shape when the controller did not report it."""
        if name in self.signals:
            return self.signals[name]
        return np.full((len(self.t), self.n_robots), np.nan)

    # -- persistence ----------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Write ``timeseries.npz``: ``t`` plus every signal, and the scenario and meta as JSON."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh, t=self.t, **self.signals,
                _scenario=np.array(json.dumps(cfg.to_dict(self.scenario))),
                _plant=np.array(self.plant), _meta=np.array(json.dumps(self.meta, default=str)))
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> "RunRecord":
        with np.load(path, allow_pickle=False) as z:
            scenario = cfg.from_dict(json.loads(str(z["_scenario"])))
            signals = {k: z[k] for k in z.files if not k.startswith("_") and k != "t"}
            return cls(scenario, str(z["_plant"]), z["t"], signals, json.loads(str(z["_meta"])))
