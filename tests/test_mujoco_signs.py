"""Numbering and sign conventions, the same on both plants.

- a constant positive joint offset φ_o turns the robot counter-clockwise (θ increases), as
  the simplified model's (7) says; JointMap.SIGN is chosen so MuJoCo agrees;
- the gait (10) with λ̇ = ω > 0 drives the robot towards its head (v_t > 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import window_mean
from snake_mj.core import config as cfg
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import joint_map
from snake_mj.simulation.runner import simulate

DURATION = 6.0


class OffsetGait(OpenLoopGait):
    """The open-loop gait with a constant joint offset φ_o [m] added to the reference."""

    def __init__(self, scenario, *, omega: float, phi_o: float):
        super().__init__(scenario, omega=omega)
        self.phi_o = phi_o

    def step(self, t, state):
        out = super().step(t, state)
        out.command.phi_ref[:] += self.phi_o
        return out


@pytest.fixture(scope="module")
def scenario():
    return cfg.Scenario().replace(**{"formation.robots": [{"id": 1, "vt0": 0.0}]})


@pytest.fixture(scope="module")
def runs(scenario):
    out = {}
    for plant in ("simplified", "mujoco"):
        for phi_o in (-0.01, 0.0, 0.01):
            out[plant, phi_o] = simulate(scenario, plant=plant, duration=DURATION,
                                         controller=OffsetGait(scenario, omega=8.0, phi_o=phi_o))
    return out


def test_joint_map_sign_is_the_measured_one():
    assert joint_map.SIGN == 1.0
    jm = joint_map.JointMap(length=0.14)
    assert jm.to_q(0.014) == pytest.approx(0.1) and jm.to_phi(0.1) == pytest.approx(0.014)


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_positive_offset_turns_counter_clockwise(runs, plant):
    """θ (mean over the last second, the gait's own heading sway averaged out) increases for
    φ_o > 0 and decreases for φ_o < 0, by clearly more than the straight gait drifts."""
    straight = window_mean(runs[plant, 0.0], "theta", 1.0)
    left = window_mean(runs[plant, 0.01], "theta", 1.0)
    right = window_mean(runs[plant, -0.01], "theta", 1.0)
    assert abs(straight) < 0.1
    assert left > straight + 0.15
    assert right < straight - 0.15


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_gait_moves_towards_the_head(runs, plant):
    rec = runs[plant, 0.0]
    assert window_mean(rec, "vt", 3.0) > 0.05
    assert rec["px"][-1, 0] - rec["px"][0, 0] > 0.2          # head points along +x at θ = 0


def test_both_plants_turn_the_same_way(runs):
    for phi_o in (-0.01, 0.01):
        d = [window_mean(runs[p, phi_o], "theta", 1.0) - window_mean(runs[p, 0.0], "theta", 1.0)
             for p in ("simplified", "mujoco")]
        assert np.sign(d[0]) == np.sign(d[1]) == np.sign(phi_o)
