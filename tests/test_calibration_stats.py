"""The calibration fitter's statistics, residuals and the study's design, on values worked out
by hand (no simulation, no fit): the standard errors and intervals from a known Jacobian,
the central differences on a quadratic, the residual scaling and block means on a synthetic
record, and the calibration study's steady means, errors, operating frequency and held-out
set with the MuJoCo probe replaced by a constant speed.

The slow tests of tests/test_calibration.py fit real simulations and check bounds
(``0 < se < 0.01 θ``, ``lo < truth < hi``) that a unit or factor error passes; these pin
the numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from snake_mj.analysis import calibration as cal
from snake_mj.core import config as cfg
from snake_mj.studies import calibrate as study

from conftest import EXPERIMENTS

PHI = (1 + math.sqrt(5)) / 2          # the golden ratio


def _single() -> cfg.Scenario:
    return cfg.load(EXPERIMENTS / "paper_single.toml")


# ---- standard errors, intervals, correlation, identifiability -------------------------------


def test_statistics_of_a_known_jacobian():
    """J = [[1, 0], [1, 1], [0, 0], [0, 0]] (m = 4 residuals, F = 2 free), r = (1, 1, 1, 1),
    at θ = (2, 4), i.e. x = log θ:

    - s² = r·r / (m - F) = 4 / 2 = 2;
    - JᵀJ = [[2, 1], [1, 1]], (JᵀJ)⁻¹ = [[1, -1], [-1, 2]], cov(log θ) = s² (JᵀJ)⁻¹ =
      [[2, -2], [-2, 4]]: se(log θ) = (√2, 2), correlation -2 / (√2 · 2) = -1/√2;
    - se(θ) = θ se(log θ) = (2√2, 8) [the parameter's unit, not log units];
    - 95 % interval exp(log θ ± z se(log θ)), z = Φ⁻¹(0.975) = 1.95996...;
    - eigenvalues of JᵀJ: (3 ± √5)/2 = φ², 1/φ², so σ = (φ, 1/φ) and cond = φ²;
    - threshold 0.1: σ_min/σ_max = 1/φ² = 0.382 >= 0.1, both identifiable and determined.
    """
    J = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    r = np.ones(4)
    x = np.log([2.0, 4.0])
    s = cal._statistics(J, r, x, ("c_t", "c_n"), 0.1)
    assert s["residual_variance"] == pytest.approx(2.0, rel=1e-12)
    assert s["std_error"]["c_t"] == pytest.approx(2 * math.sqrt(2), rel=1e-12)
    assert s["std_error"]["c_n"] == pytest.approx(8.0, rel=1e-12)
    z = norm.ppf(0.975)
    assert s["interval95"]["c_t"] == pytest.approx(
        (2 * math.exp(-z * math.sqrt(2)), 2 * math.exp(z * math.sqrt(2))), rel=1e-12)
    assert s["interval95"]["c_n"] == pytest.approx((4 * math.exp(-2 * z), 4 * math.exp(2 * z)),
                                                   rel=1e-12)
    np.testing.assert_allclose(s["correlation"], [[1, -1 / math.sqrt(2)], [-1 / math.sqrt(2), 1]],
                               rtol=1e-12)
    np.testing.assert_allclose(s["singular_values"], [PHI, 1 / PHI], rtol=1e-12)
    assert s["condition_number"] == pytest.approx(PHI ** 2, rel=1e-12)
    assert s["identifiable"].tolist() == [True, True]
    assert s["determined"] == {"c_t": True, "c_n": True}


def test_the_identifiability_threshold_is_relative_to_the_largest_singular_value():
    """J = diag(10, 1) (m = 3 with a zero row), r = (1, 1, 1), x = 0 (θ = 1), threshold 0.5:
    σ = (10, 1), σ_min/σ_max = 0.1 < 0.5, so the second direction (c_n alone) is not
    identifiable though σ_min = 1 >= 0.5 (an absolute threshold would keep it). c_t stays
    determined: s² = 3 / (3 - 2) = 3, se(log c_t) = √3 / 10; c_n gets se = inf, interval
    (0, inf) and NaN correlations."""
    J = np.array([[10.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    s = cal._statistics(J, np.ones(3), np.zeros(2), ("c_t", "c_n"), 0.5)
    assert s["identifiable"].tolist() == [True, False]
    assert s["determined"] == {"c_t": True, "c_n": False}
    assert s["residual_variance"] == pytest.approx(3.0, rel=1e-12)
    assert s["std_error"]["c_t"] == pytest.approx(math.sqrt(3) / 10, rel=1e-12)
    assert s["std_error"]["c_n"] == math.inf and s["interval95"]["c_n"] == (0.0, math.inf)
    assert np.isnan(s["correlation"][1]).all() and s["correlation"][0, 0] == pytest.approx(1.0)
    assert s["condition_number"] == pytest.approx(10.0, rel=1e-12)


def test_central_jacobian_is_exact_on_a_quadratic():
    """f(x) = (x0², x0 x1, 3 x1) at (3, 2): ∂f/∂x = [[6, 0], [2, 3], [0, 3]]. Central
    differences (f(x + h e_j) - f(x - h e_j)) / (2h) are exact on a quadratic (to rounding),
    for any step h."""
    def f(x):
        return np.array([x[0] ** 2, x[0] * x[1], 3 * x[1]])

    for h in (1e-3, 0.5):
        np.testing.assert_allclose(cal._central_jacobian(f, np.array([3.0, 2.0]), h),
                                   [[6, 0], [2, 3], [0, 3]], rtol=1e-9, atol=1e-9)


# ---- block means and the residuals ----------------------------------------------------------


class _Record:
    """What block_means reads of a RunRecord: scenario, t, record[name]."""

    def __init__(self, scenario, signals):
        self.scenario = scenario
        n = len(next(iter(signals.values())))
        self.t = np.arange(n) * scenario.simulation.dt
        self.signals = signals

    def __getitem__(self, name):
        return self.signals[name]


def _four_sample_experiment():
    """An experiment whose gait period is 4 control periods: ω = 2π / (4 dt), dt = 0.01 s."""
    sc = _single()
    return cal.Experiment(sc, 2 * math.pi / (4 * sc.simulation.dt), 0.0, 1.0), sc


def test_window_and_block_means():
    """ω = 2π/(4 dt): one gait period is 4 samples. v_t = (0, 2, 0, 2, 2, 4, 2, 4, 9) [m/s]
    over 9 samples: 2 whole blocks, means (1, 3), block-centre times (1.5 dt, 5.5 dt); the
    9th sample is no block's. After burn_in = 4 dt, one block: (3,)."""
    e, sc = _four_sample_experiment()
    assert cal.window(e) == 4
    vt = np.array([0, 2, 0, 2, 2, 4, 2, 4, 9], dtype=float)[:, None]
    rec = _Record(sc, {"vt": vt, "v_theta": np.zeros_like(vt)})
    t, m = cal.block_means(rec, e, 0.0)
    np.testing.assert_allclose(t, [0.015, 0.055], rtol=1e-12)
    np.testing.assert_allclose(m["vt"], [[1.0], [3.0]])
    t, m = cal.block_means(rec, e, 4 * sc.simulation.dt)
    np.testing.assert_allclose(m["vt"], [[3.0]])


def test_residuals_are_scaled_by_the_signal_rms_floor_and_the_number_of_blocks():
    """Measured block means v_t = (1, 3), v_θ = (0, 0): the scales are rms v_t = √((1 + 9)/2)
    = √5 m/s and, v_θ being 0 here, the floor 1e-3 rad/s. With predicted v_t = (2, 3), v_θ =
    (1e-3, 0) the residuals are (pred - meas) / scale / √B, B = 2 blocks:
    v_t: (1/√5/√2, 0); v_θ: (1/√2, 0)."""
    e, sc = _four_sample_experiment()
    vt = np.array([0, 2, 0, 2, 2, 4, 2, 4], dtype=float)[:, None]
    rec = _Record(sc, {"vt": vt, "v_theta": np.zeros_like(vt)})
    p = cal._Problem([e], [rec], sc.robot, cal.PARAMETERS, {}, 0.0)
    assert p.scales == {"vt": pytest.approx(math.sqrt(5), rel=1e-12), "v_theta": 1e-3}
    pred = [{"vt": np.array([[2.0], [3.0]]), "v_theta": np.array([[1e-3], [0.0]])}]
    np.testing.assert_allclose(p.residuals_of(pred),
                               [1 / math.sqrt(10), 0.0, 1 / math.sqrt(2), 0.0], rtol=1e-12)


# ---- the calibration study: steady means, errors, the design --------------------------------


def test_steady_is_the_mean_over_whole_periods_in_the_last_half():
    """10 samples, period 4: the last half is 5 samples, holding one whole period: the mean
    of the last 4 samples (6, 7, 8, 9) = 7.5 (the last two periods, 2..9, would give 5.5)."""
    e, sc = _four_sample_experiment()
    rec = _Record(sc, {"vt": np.arange(10, dtype=float)})
    assert study.steady(rec, e, "vt") == 7.5


def test_error_is_relative_to_the_measurement():
    """(pred - meas) / meas in %: pred 0.09, meas 0.1 -> -10 %; a turning rate of the other
    sign: pred -0.3, meas -0.2 -> +50 % (the model turns more); meas 0: no error."""
    assert study._error(0.09, 0.1) == pytest.approx(-10.0, rel=1e-12)
    assert study._error(-0.3, -0.2) == pytest.approx(50.0, rel=1e-12)
    assert study._error(1.0, 0.0) is None


def test_design_operating_frequency_and_held_out_set(monkeypatch):
    """The probe (at PROBE_OMEGA snapped to dt = 0.01 s: 2π/(0.01 · round(62.83)) = 2π/0.63)
    moves at a constant 0.05 m/s; v_d = 0.2 m/s, so ω0 = ω_probe · v_d / v_t = 4 ω_probe =
    39.89 rad/s, snapped: period 2π/39.89/0.01 = 15.75 -> 16 samples, ω0 = 2π/0.16 = 39.27.
    The fit set is FIT_POINTS and the held-out set HELD_OUT_POINTS around it, none of the
    held-out experiments in the fit set; those at α0 (the first two) are the goal's."""
    sc = _single()
    monkeypatch.setattr(cal, "run_experiment",
                        lambda e, plant="simplified", robot=None: _Record(
                            e.scenario, {"vt": np.full(2400, 0.05)}))
    d = study.calibration_design(sc)
    assert d.probe_vt == pytest.approx(0.05, rel=1e-12)
    assert d.omega0 == pytest.approx(2 * math.pi / 0.16, rel=1e-12)
    alpha, phi = sc.gait.amplitude, 0.1 * sc.gait.amplitude

    def points(es):
        return [(e.amplitude / alpha, e.omega, e.phi_o / phi) for e in es]

    def expected(pts):
        return [(a, study.snap(d.omega0 * w, 0.01), p) for a, w, p in pts]

    np.testing.assert_allclose(points(d.fit), expected(study.FIT_POINTS), rtol=1e-12)
    np.testing.assert_allclose(points(d.held_out), expected(study.HELD_OUT_POINTS), rtol=1e-12)
    fit = {(round(a, 9), round(w, 9), round(p, 9)) for a, w, p in points(d.fit)}
    assert not fit & {(round(a, 9), round(w, 9), round(p, 9)) for a, w, p in points(d.held_out)}
    assert [d.goal(e) for e in d.held_out] == [True, True, False, False]
    assert [(e.phi_o != 0) for e in d.held_out] == [False, True, False, True]
