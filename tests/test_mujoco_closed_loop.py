"""The paper's controller, unchanged, in closed loop with the MuJoCo plant.

Transfer setting: θ̇_ref and θ̈_ref from the θ_ref reference filter
(``guidance.reference_derivatives = "filter"``, the default). docs/transfer.md says, with
numbers from experiments/readme_numbers.py, why the "model" derivatives leave robots 1 and 3
of the triangle far off their paths on MuJoCo.
"""

from __future__ import annotations

import pytest

from helpers import (assert_formation_reached, assert_single_robot_converges,
                     assert_single_robot_moves_on_coulomb)
from snake_mj.simulation.runner import simulate

TRANSFER = {"guidance.reference_derivatives": "filter"}
MARGIN = 3.0
"""Test limits are MARGIN x the value measured on this tree (stated beside each), so that a
change that makes the closed loop several times worse fails, while platform differences
(docs/regression.md: far below 1 %) do not."""


def test_single_robot_converges_in_heading_and_speed(paper_single):
    sc = paper_single.replace(**TRANSFER)
    rec = simulate(sc, plant="mujoco", duration=20.0)
    # heading error and speed error averaged over the last 2 s (a few gait cycles); on its
    # way to the path y = 1 (started at y = 0; measured 0.77 m at 20 s)
    assert_single_robot_converges(rec, heading=MARGIN * 0.025, speed=MARGIN * 0.0022,
                                  py=(0.6, 1.1), joint_err=MARGIN * 0.0071)


def test_single_robot_on_coulomb_contacts(paper_single):
    sc = paper_single.replace(**TRANSFER, **{"mujoco.friction": "coulomb"})
    rec = simulate(sc, plant="mujoco", duration=15.0)
    assert_single_robot_moves_on_coulomb(rec, speed_ratio=MARGIN * 0.012,
                                         py=(0.45, 1.1))    # measured 0.59 m at 15 s


@pytest.mark.slow
def test_paper_triangle_on_mujoco(paper_formation):
    """The goal of the issue: 60 s of the triangle, viscous friction, computed torque."""
    rec = simulate(paper_formation.replace(**TRANSFER), plant="mujoco")
    # measured: the largest over the robots
    assert_formation_reached(rec, sync_err=MARGIN * 0.0019, vt=MARGIN * 0.00015,
                             cross_track_mean=MARGIN * 0.014, cross_track_final=MARGIN * 0.087,
                             joint_err=MARGIN * 0.0077)
