"""The paper's controller, unchanged, in closed loop with the MuJoCo plant.

Transfer setting: θ̇_ref and θ̈_ref from the θ_ref reference filter
(``guidance.reference_derivatives = "filter"``, the default). README "Transfer" says, with
numbers from experiments/readme_numbers.py, why the "model" derivatives leave robots 1 and 3
of the triangle far off their paths on MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.metrics import compute_metrics
from snake_mj.runner import simulate

TRANSFER = {"guidance.reference_derivatives": "filter"}


def _window_mean(rec, name, seconds, robot=0):
    return float(rec[name][rec.t >= rec.t[-1] - seconds, robot].mean())


def test_single_robot_converges_in_heading_and_speed(paper_single):
    sc = paper_single.replace(**TRANSFER)
    rec = simulate(sc, plant="mujoco", duration=20.0)
    assert rec.meta["completed"]
    # heading error and speed error averaged over the last 2 s (a few gait cycles)
    assert abs(_window_mean(rec, "theta", 2.0) - _window_mean(rec, "theta_ref", 2.0)) < 0.06
    assert abs(_window_mean(rec, "vt", 2.0) - _window_mean(rec, "vt_ref", 2.0)) < 0.01
    # on its way to the path y = 1 (started at y = 0)
    assert _window_mean(rec, "py", 1.0) > 0.5
    assert np.abs(rec["joint_err"][rec.t >= 5.0]).max() < 0.02 * sc.gait.amplitude


def test_single_robot_on_coulomb_contacts(paper_single):
    sc = paper_single.replace(**TRANSFER, **{"mujoco.friction": "coulomb"})
    rec = simulate(sc, plant="mujoco", duration=15.0)
    assert rec.meta["completed"]
    assert abs(_window_mean(rec, "vt", 3.0) / _window_mean(rec, "vt_ref", 3.0) - 1.0) < 0.05
    assert _window_mean(rec, "py", 1.0) > 0.3


@pytest.mark.slow
def test_paper_triangle_on_mujoco(paper_formation):
    """The goal of the issue: 60 s of the triangle, viscous friction, computed torque."""
    sc = paper_formation.replace(**TRANSFER)
    rec = simulate(sc, plant="mujoco")
    m = compute_metrics(rec)
    assert m["completed"]
    v_d = sc.formation.v_d
    for r in m["robots"]:
        assert abs(r["final"]["sync_err"]) < 0.05
        assert abs(r["mean_last_10s"]["vt"] - v_d) < 0.05 * v_d
        assert abs(r["mean_last_10s"]["cross_track"]) < 0.05
    for r in (m["robots"][0], m["robots"][2]):
        assert abs(r["final"]["cross_track"]) < 0.15
