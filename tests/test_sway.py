"""The heading sway (robot.sway_sin, robot.sway_cos; docs/calibration.md): the wave features read
the gait's sine and cosine amplitudes, the simplified plant reports θ + k·φ and nothing else
changes, and the fitter recovers known gains from the simplified plant's own runs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import snake_mj
from snake_mj.analysis import calibration as cal
from snake_mj.analysis import sway
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core.config import ConfigError
from snake_mj.core.interface import InitialState
from snake_mj.core.simplified_model import gait_phases, sway_weights, wave_features
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.studies.calibrate import calibration_design

from conftest import EXPERIMENTS

SINGLE = EXPERIMENTS / "paper_single.toml"
KNOWN = {"sway_sin": -1.0, "sway_cos": -2.97}
"""About what MuJoCo's 10-link snake shows (docs/calibration.md)."""


@settings(max_examples=50, deadline=None)
@given(lam=st.floats(-50, 50), alpha=st.floats(0.001, 0.2), phi_o=st.floats(-0.05, 0.05),
       n_joints=st.sampled_from([9, 18]))
def test_the_features_of_a_whole_wave_gait_are_its_sine_and_cosine(lam, alpha, phi_o, n_joints):
    """(N-1) δ a multiple of 2π (9 joints at 40°, 18 at 40°: 360°, 720°): F φ = (α sin λ,
    α cos λ), whatever φ_o."""
    ph = gait_phases(n_joints, math.radians(40))
    phi = alpha * np.sin(lam + ph) + phi_o
    assert wave_features(ph) @ phi == pytest.approx([alpha * math.sin(lam), alpha * math.cos(lam)],
                                                    abs=1e-12)


def test_the_weights_are_the_gains_on_the_features():
    ph = gait_phases(5, math.radians(30))
    F = wave_features(ph)
    assert np.allclose(sway_weights(ph, 2.0, -0.5), 2.0 * F[0] - 0.5 * F[1], rtol=0, atol=1e-15)
    assert np.allclose(F.sum(axis=1), 0.0, atol=1e-15)       # a joint offset never sways


def test_the_plant_reports_the_sway_and_nothing_else_changes():
    """Open loop (the gait does not read the state): the swaying plant's θ - k·φ and v_θ - k·v_φ
    are the plain plant's to rounding, every other signal bit for bit."""
    sc = snake_mj.load(SINGLE).replace(**{"simulation.duration": 6.0})
    swaying = sc.replace(**{f"robot.{k}": v for k, v in KNOWN.items()})
    gait = lambda s: OpenLoopGait(s, omega=8.0, phi_o=0.002)   # noqa: E731
    plain = snake_mj.simulate(sc, plant="simplified", controller=gait(sc), link_poses=False)
    sw = snake_mj.simulate(swaying, plant="simplified", controller=gait(swaying), link_poses=False)
    k = sway_weights(gait_phases(9, sc.gait.phase_shift), **KNOWN)
    phi, v_phi = np.asarray(sw["phi"]), np.asarray(sw["v_phi"])
    assert np.allclose(np.asarray(sw["theta"]) - phi @ k, plain["theta"], rtol=0, atol=1e-13)
    assert np.allclose(np.asarray(sw["v_theta"]) - v_phi @ k, plain["v_theta"], rtol=0, atol=1e-13)
    assert np.ptp(np.asarray(sw["theta"])[-200:]) > 10 * np.ptp(np.asarray(plain["theta"])[-200:])
    for name in ("phi", "v_phi", "px", "py", "vt", "vn", "pt"):
        assert np.array_equal(sw[name], plain[name]), name


def test_reset_to_an_initial_state_reads_it_back_with_the_sway():
    sc = snake_mj.load(SINGLE).replace(**{f"robot.{k}": v for k, v in KNOWN.items()})
    plant = SimplifiedPlant(sc)
    rng = np.random.default_rng(3)
    phi, v_phi = rng.normal(0, 0.03, (1, 9)), rng.normal(0, 0.1, (1, 9))
    init = InitialState(theta=np.array([0.4]), v_theta=np.array([0.1]), px=np.array([1.0]),
                        py=np.array([-0.5]), vt=np.array([0.12]), vn=np.array([0.01]),
                        phi=phi, v_phi=v_phi)
    s = plant.reset(init)
    for name in ("theta", "v_theta", "px", "py", "vt", "vn", "phi", "v_phi"):
        assert np.allclose(getattr(s, name), getattr(init, name), rtol=0, atol=1e-15), name


def test_the_sway_keys_are_declared_with_unit_and_range():
    sc = snake_mj.load(SINGLE)
    assert (sc.robot.sway_sin, sc.robot.sway_cos) == (0.0, 0.0)        # the paper's model
    with pytest.raises(ConfigError, match=r"robot.sway_cos.*allowed range is \[-1000, 1000\]"):
        sc.replace(**{"robot.sway_cos": 5000.0})


@pytest.mark.slow
def test_the_fit_recovers_known_gains_from_the_simplified_plant():
    """Synthetic recovery (the issue: within 1 %): the calibration's fit runs, on the simplified
    plant with known gains, give them back; a plant without sway gives under 0.1 % of the
    known amplitude (the model's own heading hardly moves with a whole-wave gait)."""
    design = calibration_design(snake_mj.load(SINGLE), duration=8.0)
    base = design.fit[0].scenario.robot
    for truth in (KNOWN, {"sway_sin": 0.7, "sway_cos": 1.6}):
        robot = dataclasses.replace(base, **truth)
        records = [cal.run_experiment(e, robot=robot) for e in design.fit]
        fit = sway.fit_sway(design.fit, records, burn_in=2.0)
        for n, v in truth.items():
            assert fit.estimate[n] == pytest.approx(v, rel=1e-2), n
        assert fit.identifiable and fit.explained > 0.999
    none = sway.fit_sway(design.fit, [cal.run_experiment(e) for e in design.fit], burn_in=2.0)
    assert none.amplitude < 1e-3 * math.hypot(*KNOWN.values())
