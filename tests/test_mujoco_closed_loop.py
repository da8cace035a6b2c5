"""The paper's controller, unchanged, in closed loop with the MuJoCo plant.

Transfer setting: θ̇_ref and θ̈_ref from the θ_ref reference filter
(``guidance.reference_derivatives = "filter"``, the default). README "Transfer" says, with
numbers from experiments/readme_numbers.py, why the "model" derivatives leave robots 1 and 3
of the triangle far off their paths on MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.analysis.metrics import compute_metrics
from snake_mj.simulation.runner import simulate

TRANSFER = {"guidance.reference_derivatives": "filter"}
MARGIN = 3.0
"""Test limits are MARGIN x the value measured on this tree (stated beside each), so that a
change that makes the closed loop several times worse fails, while platform differences
(README "Regression baselines": far below 1 %) do not."""


def _window_mean(rec, name, seconds, robot=0):
    return float(rec[name][rec.t >= rec.t[-1] - seconds, robot].mean())


def test_single_robot_converges_in_heading_and_speed(paper_single):
    sc = paper_single.replace(**TRANSFER)
    rec = simulate(sc, plant="mujoco", duration=20.0)
    assert rec.meta["completed"]
    # heading error and speed error averaged over the last 2 s (a few gait cycles)
    assert abs(_window_mean(rec, "theta", 2.0) - _window_mean(rec, "theta_ref", 2.0)) < MARGIN * 0.025
    assert abs(_window_mean(rec, "vt", 2.0) - _window_mean(rec, "vt_ref", 2.0)) < MARGIN * 0.0022
    # on its way to the path y = 1 (started at y = 0; measured 0.77 m at 20 s)
    assert 0.6 < _window_mean(rec, "py", 1.0) < 1.1
    assert np.abs(rec["joint_err"][rec.t >= 5.0]).max() < MARGIN * 0.0071 * sc.gait.amplitude


def test_single_robot_on_coulomb_contacts(paper_single):
    sc = paper_single.replace(**TRANSFER, **{"mujoco.friction": "coulomb"})
    rec = simulate(sc, plant="mujoco", duration=15.0)
    assert rec.meta["completed"]
    assert abs(_window_mean(rec, "vt", 3.0) / _window_mean(rec, "vt_ref", 3.0) - 1.0) < MARGIN * 0.012
    assert 0.45 < _window_mean(rec, "py", 1.0) < 1.1    # measured 0.59 m at 15 s


@pytest.mark.slow
def test_paper_triangle_on_mujoco(paper_formation):
    """The goal of the issue: 60 s of the triangle, viscous friction, computed torque."""
    sc = paper_formation.replace(**TRANSFER)
    rec = simulate(sc, plant="mujoco")
    m = compute_metrics(rec)
    assert m["completed"]
    v_d = sc.formation.v_d
    for r in m["robots"]:                   # measured: the largest over the robots
        assert abs(r["final"]["sync_err"]) < MARGIN * 0.0019
        assert abs(r["mean_last_10s"]["vt"] - v_d) < MARGIN * 0.00015
        assert abs(r["mean_last_10s"]["cross_track"]) < MARGIN * 0.014
        assert abs(r["final"]["cross_track"]) < MARGIN * 0.087
        assert r["max_abs"]["joint_err_after_5s"] < MARGIN * 0.0077 * sc.gait.amplitude
