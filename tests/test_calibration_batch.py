"""The fit's batched candidate runs (snake_mj.analysis.calibration.simulate_experiments).

Experiments that can share a run are simulated as the robots of one simplified-plant run
(OpenLoopGait with per-robot ω, φ_o, α); every robot's record must be, bit for bit, the one
its experiment's own run records, and a failing run must still be named by its experiment.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from snake_mj.analysis import calibration as cal
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import config as cfg
from snake_mj.simulation.runner import RunFailed

from conftest import EXPERIMENTS

DURATION = 3.0


def _single() -> cfg.Scenario:
    return cfg.load(EXPERIMENTS / "paper_single.toml")


def _design() -> list[cal.Experiment]:
    """Three experiments that differ in α, ω and φ_o (the third of two robots, each with its own
    start), and one of another duration (a run of its own)."""
    sc = _single()
    a = sc.gait.amplitude
    two = sc.replace(**{"gait.amplitude": 1.3 * a, "formation.robots": [
        {"id": 1, "y_path": 0.0}, {"id": 2, "y_path": 0.0, "x0": 1.0, "y0": -0.5,
                                   "theta0_deg": 20.0, "vt0": 0.05}]})
    return [cal.Experiment(sc, 10.0, 0.0, DURATION),
            cal.Experiment(sc.replace(**{"gait.amplitude": 0.7 * a}), 6.0, 0.1 * a, DURATION),
            cal.Experiment(two, 8.0, -0.05 * a, DURATION),
            cal.Experiment(sc, 10.0, 0.1 * a, DURATION + 1.0)]


@pytest.fixture
def counted(monkeypatch):
    """The number of simulations the calibration module starts (a list, one entry each)."""
    calls, real = [], cal.simulate

    def simulate(sc, **kw):
        calls.append(sc.n_robots)
        return real(sc, **kw)

    monkeypatch.setattr(cal, "simulate", simulate)
    return calls


def test_one_batched_run_records_what_each_experiment_records_alone(counted):
    design = _design()
    robot = dataclasses.replace(design[0].scenario.robot, c_n=3.7, lambda2=27.0)
    assert cal.batches(design) == [[0, 1, 2], [3]]
    runs = cal.simulate_experiments(design, robot, signals=(*cal.SIGNALS, "phi", "px"))
    assert counted == [4, 1]          # two simulations: the three experiments' 4 robots, then one
    counted.clear()
    for e, rec in zip(design, runs):
        alone = cal.run_experiment(e, robot=robot)
        assert rec.scenario == e.with_robot(robot)
        assert np.array_equal(rec.t, alone.t)
        for name in (*cal.SIGNALS, "phi", "px"):
            assert rec[name].shape == alone[name].shape, name
            assert np.array_equal(rec[name], alone[name]), (e.label, name)
        t, blocks = cal.block_means(rec, e, 1.0)
        t1, blocks1 = cal.block_means(alone, e, 1.0)
        assert np.array_equal(t, t1)
        assert all(np.array_equal(blocks[n], blocks1[n]) for n in cal.SIGNALS)
    assert counted == [1, 1, 2, 1]
    # the experiments really differ (a batch that ignored the per-robot inputs would fail above)
    assert not np.array_equal(runs[0]["vt"], runs[1]["vt"])
    assert not np.array_equal(runs[2]["vt"][:, 0], runs[2]["vt"][:, 1])


def test_experiments_that_cannot_share_a_run_run_apart():
    sc = _single()
    e = cal.Experiment(sc, 10.0, 0.0, DURATION)
    other_dt = cal.Experiment(sc.replace(**{"simulation.dt": 0.02}), 10.0, 0.0, DURATION)
    other_gain = cal.Experiment(sc.replace(**{"gains.k_p": 30.0}), 10.0, 0.0, DURATION)
    faulty = cal.Experiment(sc.replace(faults=[{"kind": "lock", "robot": 1, "joint": 5,
                                                 "start_s": 1.0}]), 10.0, 0.0, DURATION)
    assert cal.batches([e, other_dt, e, other_gain, faulty, faulty]) == [[0, 2], [1], [3], [4],
                                                                          [5]]


def test_a_failing_batch_names_the_experiment_that_fails_alone(monkeypatch):
    """The run of the experiment at ω = 6 rad/s fails (here by a stand-in for a diverging
    plant): the batch fails, and the error names that experiment as its own run would."""
    design = _design()[:3]
    real = cal.simulate

    def simulate(sc, *, controller, **kw):
        if np.any(controller.omega == 6.0):
            raise RunFailed("the simplified state diverged at t = 1.000 s", None)
        return real(sc, controller=controller, **kw)

    monkeypatch.setattr(cal, "simulate", simulate)
    with pytest.raises(cal.CalibrationFailed) as err:
        cal.simulate_experiments(design, design[0].scenario.robot)
    assert str(err.value) == (f"the simplified run {design[1].label} failed: the simplified "
                              "state diverged at t = 1.000 s")
    records = [cal.run_experiment(e) for e in (design[0], design[2])]
    problem = cal._Problem([design[0], design[1]], [records[0], records[0]],
                           design[0].scenario.robot, ("c_n",), {}, 0.0)
    with pytest.raises(cal.CalibrationFailed, match=r"^the model failed at c_t = 1, c_n = 3, "
                       r"λ1 = 0\.5, λ2 = 20: the simplified run α=0\.0315 m, ω=6 rad/s, "
                       r"φ_o=0\.0045 m failed: the simplified state diverged"):
        problem(np.log([3.0]))


def test_open_loop_gait_takes_per_robot_inputs_or_numbers():
    sc = _single().replace(**{"formation.robots": [{"id": 1}, {"id": 2}]})
    gait = OpenLoopGait(sc, omega=[8.0, 10.0], phi_o=0.001, amplitude=np.array([0.03, 0.05]))
    assert np.array_equal(gait.omega, [8.0, 10.0])
    for name, bad in (("omega", [1.0, 2.0, 3.0]), ("phi_o", np.zeros((2, 1))),
                      ("amplitude", [0.1])):
        with pytest.raises(ValueError, match=rf"OpenLoopGait {name}: a number or one per robot"):
            OpenLoopGait(sc, **{"omega": 8.0, name: bad})
