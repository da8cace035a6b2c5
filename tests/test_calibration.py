"""The controller's model ([model]) and the calibration fitter (snake_mj.analysis.calibration).

The fitter is fed data from the *simplified* plant with known, changed parameters (and a little
seeded measurement noise, so the intervals have something to cover) and must recover them;
a design without turning runs must be reported as unable to determine λ1, λ2.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from snake_mj.analysis import calibration as cal
from snake_mj.control.paper import PaperController
from snake_mj.core import config as cfg
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.runner import simulate

from conftest import EXPERIMENTS

TRUTH = {"c_t": 0.8, "c_n": 3.6, "lambda1": 0.6, "lambda2": 28.0}
NOISE = 5e-4
"""Standard deviation of the white noise added to every sample of v_t [m/s] and v_θ [rad/s]."""


def _single() -> cfg.Scenario:
    return cfg.load(EXPERIMENTS / "paper_single.toml")


# ---- what the controller believes vs what the plant is --------------------------------------


def test_the_controller_model_changes_the_controller_not_the_plant():
    sc = _single().replace(**{"simulation.duration": 3.0})
    cal_sc = sc.replace(**{f"model.{k}": v for k, v in TRUTH.items()})
    plant, ctrl = SimplifiedPlant(cal_sc), PaperController(cal_sc)
    assert (plant.model.c_t, plant.model.c_n, plant.model.lambda1, plant.model.lambda2) == \
        (1.0, 3.0, 0.5, 20.0)                           # the plant: [robot]
    assert (ctrl.model.c_t, ctrl.model.c_n, ctrl.model.lambda1, ctrl.model.lambda2) == \
        tuple(TRUTH.values())                          # the controller: [model]
    assert PaperController(sc).model == SimplifiedPlant(sc).model   # defaults: the robot's
    base, believed = simulate(sc), simulate(cal_sc)
    assert not np.array_equal(base["u_lambda"], believed["u_lambda"])
    assert not np.array_equal(base["phi_o_cmd"], believed["phi_o_cmd"])
    # what differs is the controller: under the paper's controller the plant of the
    # calibrated scenario moves exactly as the default one
    same = simulate(cal_sc, controller=PaperController(sc))
    assert all(np.array_equal(base[k], same[k], equal_nan=True) for k in base.signals)


# ---- the fitter -----------------------------------------------------------------------------


def _design(duration: float = 10.0) -> list[cal.Experiment]:
    sc = _single()
    a = sc.gait.amplitude

    def ex(scale, omega, phi_o):
        return cal.Experiment(sc.replace(**{"gait.amplitude": a * scale}), omega, phi_o, duration)

    return [ex(1.0, 10.0, 0.0), ex(0.7, 6.0, 0.1 * a), ex(1.0, 10.0, -0.1 * a)]


def _measure(design, seed: int = 0):
    truth = dataclasses.replace(design[0].scenario.robot, **TRUTH)
    rng = np.random.default_rng(seed)
    records = []
    for e in design:
        rec = cal.run_experiment(e, robot=truth)
        for name in cal.SIGNALS:
            rec.signals[name] = rec.signals[name] + NOISE * rng.standard_normal(rec[name].shape)
        records.append(rec)
    return records


@pytest.fixture(scope="module")
def data():
    design = _design()
    return design, _measure(design)


@pytest.mark.slow
def test_fit_recovers_known_parameters_with_intervals_that_cover_them(data):
    design, records = data
    res = cal.fit(design, records)            # starts from the paper's values (the scenario's)
    assert res.start == {"c_t": 1.0, "c_n": 3.0, "lambda1": 0.5, "lambda2": 20.0}
    assert res.success and res.free == cal.PARAMETERS
    assert res.identifiable.all() and res.condition_number < 1e3
    err = np.log([res.estimate[n] for n in res.free]) - np.log([TRUTH[n] for n in res.free])
    for i, v in enumerate(res.directions):            # every identifiable combination to 1 %
        assert abs(v @ err) < 0.01, res.combination(i)
    for n in cal.PARAMETERS:                           # and each parameter, as all are here
        assert res.determined[n]
        assert res.estimate[n] == pytest.approx(TRUTH[n], rel=0.01), n
        lo, hi = res.interval95[n]
        assert lo < TRUTH[n] < hi, (n, lo, hi)
        assert 0 < res.std_error[n] < 0.01 * TRUTH[n]
    corr = res.correlation
    assert np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)
    assert len(res.experiments) == 3
    for e in res.experiments:       # the fit leaves the noise: block means of N(0, NOISE²)
        assert e.rms["vt"] < NOISE and e.rms["v_theta"] < NOISE
        assert e.predicted["vt"].shape == e.measured["vt"].shape == (len(e.t), 1)
    # the paper's values miss these data by far more than the fit does
    assert res.cost < 1e-3 * _cost_at(design, records, cal.PARAMETERS, res)
    text = "\n".join(res.summary())
    assert "condition number" in text and "not identifiable" not in text


def _cost_at(design, records, free, res) -> float:
    problem = cal._Problem(design, records, design[0].scenario.robot, free, {}, 0.0)
    r = problem(np.log([res.start[n] for n in free]))
    return 0.5 * float(r @ r)


@pytest.mark.slow
def test_a_design_without_turning_cannot_determine_lambda1_lambda2(data):
    design, records = data
    straight = [(e, r) for e, r in zip(design, records) if e.phi_o == 0]
    res = cal.fit([e for e, _ in straight], [r for _, r in straight])
    assert not res.determined["lambda1"] and not res.determined["lambda2"]
    assert res.interval95["lambda1"] == (0.0, np.inf) and res.std_error["lambda2"] == np.inf
    assert res.condition_number > 1e6
    null = res.directions[~res.identifiable]
    assert len(null) == 2
    assert np.allclose(null[:, :2], 0.0, atol=1e-6)   # the lost directions are λ1, λ2 only
    assert res.determined["c_t"] and res.determined["c_n"]
    assert res.estimate["c_t"] == pytest.approx(TRUTH["c_t"], rel=0.01)
    assert res.estimate["c_n"] == pytest.approx(TRUTH["c_n"], rel=0.01)
    assert any("lambda1" in line and "not identifiable" in line for line in res.summary())
    assert len(res.not_identifiable()) == 2


@pytest.mark.slow
def test_fixed_parameters_are_held_reported_and_the_fit_is_deterministic(data):
    design, records = data
    straight = [(e, r) for e, r in zip(design, records) if e.phi_o == 0]
    args = ([e for e, _ in straight], [r for _, r in straight])
    why = "the data cannot separate it (no turning runs)"
    kw = dict(fixed={"lambda1": 0.5, "lambda2": 20.0}, reasons={"lambda1": why, "lambda2": why})
    a, b = cal.fit(*args, **kw), cal.fit(*args, **kw)
    assert a.free == ("c_t", "c_n") and a.estimate["lambda1"] == 0.5
    assert a.identifiable.all() and a.condition_number < 1e3
    assert "lambda1 fixed at 0.5 1/s because the data cannot separate it (no turning runs)" \
        in a.summary()
    assert a.estimate == b.estimate and a.interval95 == b.interval95
    assert np.array_equal(a.singular_values, b.singular_values)
    assert np.array_equal(a.experiments[0].predicted["vt"], b.experiments[0].predicted["vt"])
    assert [x for x in a.summary()] == [x for x in b.summary()]


def test_bad_input_is_one_clear_error():
    sc = _single()
    with pytest.raises(cfg.ConfigError, match=r"experiment omega = -1\.0: allowed range is"):
        cal.Experiment(sc, -1.0)
    e = cal.Experiment(sc, 10.0, 0.0, 1.0)
    with pytest.raises(cfg.ConfigError, match="one record per experiment"):
        cal.fit([e], [])
    with pytest.raises(cfg.ConfigError, match=r"fixed 'c_x': allowed names are c_t, c_n"):
        cal.fit([e], [None], fixed={"c_x": 1.0})
    with pytest.raises(cfg.ConfigError, match=r"fixed c_t = -1\.0: allowed range is \(0, inf\)"):
        cal.fit([e], [None], fixed={"c_t": -1.0})


def test_default_design_spans_amplitude_frequency_and_offset():
    sc = _single()
    design = cal.default_design(sc, omega=10.0)
    assert len({e.amplitude for e in design}) == 3 and len({e.omega for e in design}) == 2
    assert {e.phi_o for e in design} >= {0.0, 0.1 * sc.gait.amplitude}
    assert all(e.scenario.robot == sc.robot for e in design)
