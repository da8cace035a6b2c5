"""The environments' reward, error observations and action bounds, on states set by hand (a
stand-in physics that returns a given state: no plant runs). tests/test_envs.py bounds the
reward in [0, 1] and compares policies; these pin its value.

dm_control's ``tolerance(x, bounds, margin)`` (gaussian, value_at_margin 0.1) is 1 inside the
bounds (inclusive) and 0.1 ** (d / margin)² at a distance d beyond them: 0.1 at d = margin.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from dm_control.utils import rewards
from hypothesis import given, settings
from hypothesis import strategies as st

from snake_mj.core import config as cfg
from snake_mj.envs.tasks import LAMBDA_DOT_MAX, PHI_O_MAX, REWARD_TERMS, Formation, Track, tolerance

from conftest import EXPERIMENTS


class _Physics:
    """What PathTask reads of a SnakePhysics, with the state given."""

    def __init__(self, scenario, **state):
        self.scenario, self.diverged = scenario, None
        self.plant = SimpleNamespace(name="simplified")
        self._state = SimpleNamespace(**{k: np.asarray(v, dtype=float) for k, v in state.items()})

    @property
    def n_robots(self):
        return self.scenario.n_robots

    def nominal_friction(self):
        return {"c_t": self.scenario.robot.c_t, "c_n": self.scenario.robot.c_n}

    def state(self):
        return self._state


@pytest.fixture(scope="module")
def formation() -> cfg.Scenario:
    """The triangle: paths y = 1, 0, -1; offsets d_x = 0, 1, 0; v_d = 0.2 m/s; every pair
    linked with γ = 1, so Γ = [[2, -1, -1], [-1, 2, -1], [-1, -1, 2]]; look-ahead Δ = 2.8 m."""
    return cfg.load(EXPERIMENTS / "paper_formation.toml")


def _hand_state(formation):
    """θ = 0 (so p̄_y = p_y) and:

    - robot 1: p_y = 2.05, cross_track 1.05 m = 1 m (the margin) beyond 0.05: factor 0.1;
      v_t = v_d: 1;
    - robot 2: on its path; v_t = 0.42, speed error 0.22 m/s = 0.2 (the margin) beyond 0.02:
      0.1;
    - robot 3: on its path at v_d: 1, 1.
    p_x = (0.35, 0.65, 0), p_x - d_x = (0.35, -0.35, 0): sync error Γ(p_x - d_x) = (1.05,
    -1.05, 0): factors 0.1, 0.1, 1.
    """
    return _Physics(formation, py=[2.05, 0.0, -1.0], theta=[0.0, 0.0, 0.0],
                    vt=[0.2, 0.42, 0.2], px=[0.35, 0.65, 0.0])


def test_reward_of_a_state_worked_out_by_hand(formation):
    """Track: mean over robots of (cross-track factor · speed factor) = (0.1 + 0.1 + 1) / 3 =
    0.4. Formation multiplies each robot's by its sync factor: (0.1·0.1 + 0.1·0.1 + 1) / 3 =
    0.34."""
    phys = _hand_state(formation)
    e = Formation(random=0).errors(phys)
    np.testing.assert_allclose(e["cross_track"], [1.05, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(e["speed_error"], [0.0, 0.22, 0.0], atol=1e-12)
    np.testing.assert_allclose(e["sync_error"], [1.05, -1.05, 0.0], atol=1e-12)
    assert Track(random=0).get_reward(phys) == pytest.approx(0.4, rel=1e-9)
    assert Formation(random=0).get_reward(phys) == pytest.approx(0.34, rel=1e-9)
    phys.diverged = RuntimeError("diverged")
    assert Track(random=0).get_reward(phys) == 0.0


def test_reward_inside_the_bounds_is_one_and_half_a_margin_out_is_0_1_to_the_quarter(formation):
    """Every robot at cross_track 0.05 m and speed error -0.02 m/s (the bounds, inclusive):
    reward 1. Robot 1 at cross_track 0.55 m (half the 1 m margin beyond 0.05): 0.1 ** 0.25 =
    0.5623, so the mean is (0.5623 + 2) / 3."""
    y = np.array([1.05, 0.05, -0.95])
    on = _Physics(formation, py=y, theta=np.zeros(3), vt=np.full(3, 0.18), px=[0.0, 1.0, 0.0])
    assert Formation(random=0).get_reward(on) == pytest.approx(1.0, rel=1e-12)
    half = _Physics(formation, py=y + [0.5, 0, 0], theta=np.zeros(3), vt=np.full(3, 0.2),
                    px=[0.0, 1.0, 0.0])
    assert Track(random=0).get_reward(half) == pytest.approx((0.1 ** 0.25 + 2) / 3, rel=1e-9)


def test_cross_track_and_heading_errors_by_hand(formation):
    """cross_track = p_y + ε sin θ - y_path with ε = -2 (N-1) c_p / (N m λ2), c_p = (c_n -
    c_t) / (2 l): N = 10, l = 0.14 m, m = 1 kg, c_t = 1, c_n = 3, λ2 = 20: c_p = 2/0.28,
    ε = -18 · (2/0.28) / 200 = -9/14 m. At θ = π/2, p_y = y_path: cross_track = -9/14 m.
    heading_error = θ - θ_los, θ_los = -atan(cross_track / Δ), Δ = 2.8 m: at θ = 0 and
    cross_track 1.4 m, atan(0.5)."""
    phys = _Physics(formation, py=[1.0, 1.4, -1.0], theta=[math.pi / 2, 0.0, 0.0],
                    vt=[0.2, 0.2, 0.2], px=[0.0, 1.0, 0.0])
    e = Track(random=0).errors(phys)
    assert e["cross_track"] == pytest.approx([-9 / 14, 1.4, 0.0], rel=1e-12, abs=1e-15)
    assert e["heading_error"][0] == pytest.approx(math.pi / 2 + math.atan(-9 / 14 / 2.8), rel=1e-12)
    assert e["heading_error"][1] == pytest.approx(math.atan(0.5), rel=1e-12)


def test_action_bounds(formation):
    """Gait-level: φ_o in ±PHI_O_MAX = ±0.05 m, λ̇ in [0, 40] rad/s per robot; joint-level:
    φ_ref in ±(α + 0.05) = ±0.095 m for α = 0.045 m, N - 1 = 9 joints per robot."""
    phys = _hand_state(formation)
    g = Track(random=0).action_spec(phys)
    assert (PHI_O_MAX, LAMBDA_DOT_MAX) == (0.05, 40.0)
    np.testing.assert_array_equal(g.minimum, [[-0.05, 0.0]] * 3)
    np.testing.assert_array_equal(g.maximum, [[0.05, 40.0]] * 3)
    j = Track(random=0, action="joints").action_spec(phys)
    assert j.shape == (3, 9)
    np.testing.assert_allclose(j.maximum, 0.095, rtol=1e-12)
    np.testing.assert_allclose(j.minimum, -0.095, rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(x=st.lists(st.floats(-50, 50), min_size=1, max_size=8),
       term=st.sampled_from(REWARD_TERMS))
def test_the_reward_factor_is_dm_controls_tolerance_bit_for_bit(x, term):
    """tasks.tolerance, one vectorised call for all factors, gives what dm_control's
    ``rewards.tolerance`` (gaussian, value 0.1 at the margin) gives, to the bit."""
    _, b, m = term
    x = np.array(x)
    assert np.array_equal(tolerance(x, b, m), rewards.tolerance(x, bounds=(-b, b), margin=m))
