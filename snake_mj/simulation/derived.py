"""Signals derived from a run's state and references, the same for every controller.

The runner adds :func:`derive`'s signals to every record (cross-track, tracking errors,
synchronisation error from the scenario's formation law); :func:`link_poses` gives the links
a sink draws: recorded on MuJoCo (``link_pose``), placed from (θ, p, φ) on the simplified
plant.
"""

from __future__ import annotations

import numpy as np

from snake_mj.control.formation import FormationLaw
from snake_mj.core import config as cfg
from snake_mj.core.joint_map import JointMap
from snake_mj.core.kinematics import chain_poses
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.simulation.record import RunRecord


def derive(scenario: cfg.Scenario, signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Signals computed from the state and the controller's references, for any controller.

    The synchronisation error uses the scenario's formation law, so it is the same quantity
    whichever controller ran.
    """
    mdl = SimplifiedModel.from_config(scenario.robot)
    robots = scenario.formation.robots
    y_path = np.array([rb.y_path for rb in robots])
    pbx, pby, vbn = mdl.transformed(signals["theta"], signals["px"], signals["py"],
                                    signals["vn"], signals["v_theta"])
    law = FormationLaw.from_scenario(scenario)
    nan = np.full_like(signals["theta"], np.nan)
    out = {
        "pbar_x": pbx, "pbar_y": pby, "vbar_n": vbn, "cross_track": pby - y_path,
        "heading_err": signals["theta"] - signals.get("theta_ref", nan),
        "vt_err": signals["vt"] - signals.get("vt_ref", nan),
        "pt_err": signals["pt"] - signals.get("pt_ref", nan),
        "sync_err": signals["px"] @ law.laplacian.T - law.laplacian @ law.offsets,
    }
    if "phi_ref" in signals:
        out["joint_err"] = np.abs(signals["phi"] - signals["phi_ref"]).max(-1)
    else:
        out["joint_err"] = nan
    return out


def link_poses(record: RunRecord) -> np.ndarray:
    """(T, R, N, 3) link poses of a run: recorded (MuJoCo) or reconstructed (simplified)."""
    if "link_pose" in record.signals:
        return record.signals["link_pose"]
    return chain_link_poses(record.scenario, record["theta"], record["px"], record["py"],
                            record["phi"])


def chain_link_poses(scenario: cfg.Scenario, theta, px, py, phi) -> np.ndarray:
    """(..., N, 3) link poses (x [m], y [m], angle [rad]) of the chains whose reduced state
    has heading θ, centre of mass (p_x, p_y) (...,) and joint coordinates φ (..., N-1) [m]:
    how the simplified plant's links are drawn (its model has no others)."""
    q = JointMap.from_scenario(scenario).to_q(phi)
    return chain_poses(theta, px, py, q, scenario.robot.link_length)
