"""The soft start of v_t,ref (``[startup]``, beyond the paper; docs/transfer_envelope.md,
"Soft start").

- the ramp kernel: value and derivative as the formula gives them by hand, for both shapes;
  it ends exactly at T and is (51) itself from then on;
- off (T = 0, the default) the controller's output is the plain law's, bit for bit, whatever
  the other [startup] keys say;
- in the controller: v_t,ref and v̇_t,ref are the ramp of (51)'s values, from the robot's initial
  speed or 0, and (51) bit for bit from T on;
- the N = 7 triangle on MuJoCo (viscous, 1 ms): without a soft start it diverges within the first
  second (start-up runaway), with T = 10 s it completes 60 s and transfers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from snake_mj.analysis.envelope import judge, transfers
from snake_mj.analysis.metrics import flatten
from snake_mj.control.formation import FormationLaw, soft_start_at
from snake_mj.control.paper import PaperController, PaperParams
from snake_mj.core import config
from snake_mj.plants import make_plant

# The kernel's own parameter type: a compiled kernel cached with a type of this test module
# in its signature would make every later process that loads the cache fail to import it.
_ZERO = PaperParams(**dict.fromkeys(PaperParams._fields, 0.0))
COSINE = _ZERO._replace(ramp_time=10.0, ramp_cosine=1.0)
LINEAR = _ZERO._replace(ramp_time=10.0, ramp_cosine=0.0)


def Ramp(*, ramp_time: float, ramp_cosine: float) -> PaperParams:
    """The kernel's parameters with this soft start (the rest zero: soft_start_at reads none)."""
    return _ZERO._replace(ramp_time=ramp_time, ramp_cosine=ramp_cosine)
V0, LAW, LAW_DOT = 0.1, 0.25, -0.02     # v_0, v_(51) [m/s], v̇_(51) [m/s²]


@pytest.mark.parametrize("t, s, ds", [
    (0.0, 0.0, 0.0),                             # s(u) = (1 - cos πu)/2, s'(u) = (π/2) sin πu
    (2.5, (1 - math.sqrt(0.5)) / 2, math.pi / 2 * math.sqrt(0.5)),
    (5.0, 0.5, math.pi / 2),
    (7.5, (1 + math.sqrt(0.5)) / 2, math.pi / 2 * math.sqrt(0.5)),
])
def test_cosine_ramp_and_its_derivative_by_hand(t, s, ds):
    v, v_dot = soft_start_at(t, V0, LAW, LAW_DOT, COSINE)
    assert v == pytest.approx(V0 + s * (LAW - V0), abs=1e-15)
    # the ramp's own derivative, (π/2) sin(πu) (v_(51) - v_0) / T, plus s v̇_(51)
    assert v_dot == pytest.approx(s * LAW_DOT + ds * (LAW - V0) / 10.0, abs=1e-15)


def test_cosine_ramp_at_mid_time_in_numbers():
    """T = 10 s, t = 5 s: v = 0.1 + 0.5·0.15 = 0.175 m/s, v̇ = 0.5·(-0.02) + (π/2)·0.15/10."""
    v, v_dot = soft_start_at(5.0, V0, LAW, LAW_DOT, COSINE)
    assert v == pytest.approx(0.175, abs=1e-15)
    assert v_dot == pytest.approx(-0.01 + 0.015 * math.pi / 2, abs=1e-15)


@pytest.mark.parametrize("t", [0.0, 1.0, 4.0, 9.99])
def test_linear_ramp_and_its_derivative_by_hand(t):
    v, v_dot = soft_start_at(t, V0, LAW, LAW_DOT, LINEAR)
    assert v == pytest.approx(V0 + t / 10.0 * (LAW - V0), abs=1e-15)
    assert v_dot == pytest.approx(t / 10.0 * LAW_DOT + (LAW - V0) / 10.0, abs=1e-15)


@pytest.mark.parametrize("p", [COSINE, LINEAR], ids=["cosine", "linear"])
def test_the_ramp_ends_exactly_at_T_and_is_the_law_after(p):
    for t in (10.0, 10.01, 60.0):
        assert soft_start_at(t, V0, LAW, LAW_DOT, p) == (LAW, LAW_DOT)
    just_before = soft_start_at(math.nextafter(10.0, 0.0), V0, LAW, LAW_DOT, p)
    assert just_before != (LAW, LAW_DOT)
    assert just_before[0] == pytest.approx(LAW, abs=1e-12)


def test_off_is_the_law_itself():
    off = Ramp(ramp_time=0.0, ramp_cosine=1.0)
    for t in (0.0, 0.5, 30.0):
        assert soft_start_at(t, V0, LAW, LAW_DOT, off) == (LAW, LAW_DOT)


def _closed_loop(sc, periods):
    """The controller's signals over ``periods`` on the simplified plant, and (51) on the same
    states (FormationLaw.reference)."""
    plant = make_plant(sc, "simplified")
    state = plant.reset()
    ctl, law = PaperController(sc), FormationLaw.from_scenario(sc)
    ctl.reset(state)
    out = []
    for k in range(periods):
        c, s = np.cos(state.theta), np.sin(state.theta)
        plain = law.reference(state.px, state.vt * c - state.vn * s)
        step = ctl.step(k * sc.simulation.dt, state)
        out.append((step, plain))
        plant.step(step.command, sc.simulation.dt)
        state = plant.state()
    return out


def test_off_the_controller_is_the_plain_law_bit_for_bit(paper_formation):
    """T = 0 (the default): v_t,ref, v̇_t,ref are (51)'s own floats, and every signal and
    command is the same whatever ramp_shape and ramp_from say."""
    sc = paper_formation.replace(**{"simulation.duration": 1.0})
    base = _closed_loop(sc, 30)
    other = _closed_loop(sc.replace(**{"startup.ramp_shape": "linear",
                                       "startup.ramp_from": "zero"}), 30)
    for (a, plain), (b, _) in zip(base, other):
        assert np.array_equal(a.signals["vt_ref"], plain[0])
        assert np.array_equal(a.signals["vt_ref_dot"], plain[1])
        for name in a.signals:
            assert np.array_equal(a.signals[name], b.signals[name]), name
        for x, y in zip((a.command.phi_ref, a.command.phi_dot_ref, a.command.phi_ddot_ref,
                         a.command.phi_dddot_ref),
                        (b.command.phi_ref, b.command.phi_dot_ref, b.command.phi_ddot_ref,
                         b.command.phi_dddot_ref)):
            assert np.array_equal(x, y)


@pytest.mark.parametrize("shape, start", [("cosine", "initial"), ("linear", "zero")])
def test_the_controller_ramps_the_law_then_hands_over_at_T(paper_formation, shape, start):
    """T = 0.2 s (20 periods): period k's v_t,ref is the ramp at k dt of (51)'s value on that
    state, from v_t(0) = 0.1 m/s or from 0; from period 20 on it is (51) bit for bit."""
    sc = paper_formation.replace(**{"simulation.duration": 1.0, "startup.ramp_time": 0.2,
                                    "startup.ramp_shape": shape, "startup.ramp_from": start})
    p = Ramp(ramp_time=0.2, ramp_cosine=float(shape == "cosine"))
    run = _closed_loop(sc, 30)
    v0 = 0.1 if start == "initial" else 0.0
    assert np.array_equal(run[0][0].signals["vt_ref"], np.full(3, v0))
    for k, (step, plain) in enumerate(run):
        want = [soft_start_at(k * 0.01, v0, plain[0][r], plain[1][r], p) for r in range(3)]
        if k >= 20:
            assert np.array_equal(step.signals["vt_ref"], plain[0]), k
            assert np.array_equal(step.signals["vt_ref_dot"], plain[1]), k
        else:
            assert not np.array_equal(step.signals["vt_ref"], plain[0]), k
            np.testing.assert_allclose(step.signals["vt_ref"], [w[0] for w in want], rtol=1e-13)
            np.testing.assert_allclose(step.signals["vt_ref_dot"], [w[1] for w in want],
                                       rtol=1e-12, atol=1e-15)


def test_the_keys_are_declared_validated_and_written_with_the_scenario():
    specs = {s.path: s for s in config.field_specs()}
    assert specs["startup.ramp_time"].unit == "s"
    assert (specs["startup.ramp_time"].default, specs["startup.ramp_shape"].default,
            specs["startup.ramp_from"].default) == (0.0, "cosine", "initial")
    with pytest.raises(config.ConfigError, match=r"startup\.ramp_time"):
        config.Scenario().replace(**{"startup.ramp_time": -1.0})
    with pytest.raises(config.ConfigError, match=r"startup\.ramp_shape"):
        config.Scenario().replace(**{"startup.ramp_shape": "step"})
    text = config.dumps_toml(config.Scenario().replace(**{"startup.ramp_time": 10.0}))
    assert "[startup]" in text and "ramp_time = 10.0" in text


# --------------------------------------------------------------------------------------------
# The N = 7 triangle on MuJoCo, viscous, 1 ms: runaway without, transfers with
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def n7_runs(paper_formation, tmp_path_factory):
    """experiments/paper_formation.toml with robot.n_links = 7, 60 s on MuJoCo (viscous, 1 ms),
    written by snake_mj.run: metrics.json and scenario.toml of T = 0 and T = 10 s."""
    import snake_mj

    sc = paper_formation.replace(**{"robot.n_links": 7})
    assert (sc.mujoco.friction, sc.mujoco.timestep, sc.simulation.duration) == ("viscous", 0.001, 60.0)
    out = {}
    for T in (0.0, 10.0):
        d = tmp_path_factory.mktemp(f"n7_T{T:g}")
        snake_mj.run(sc.replace(**{"startup.ramp_time": T}), out=d, plant="mujoco",
                     outputs=snake_mj.OutputOptions(rrd=False, video=False, figures=False))
        out[T] = (json.loads((d / "metrics.json").read_text()),
                  config.load(d / "scenario.toml"))
    return out


def _row(metrics):
    return {**flatten(metrics), "completed": metrics["completed"], "v_d": 0.2}


def test_n7_without_soft_start_runs_away_at_start_up(n7_runs):
    metrics, sc = n7_runs[0.0]
    assert sc.startup.ramp_time == 0.0
    assert metrics["completed"] is False
    assert metrics["failure_time_s"] < 2.0              # measured 0.943 s
    assert metrics["failure_signal"] == "joint torque"
    assert not transfers(_row(metrics))


def test_n7_with_a_10_s_soft_start_completes_and_transfers(n7_runs):
    metrics, sc = n7_runs[10.0]
    assert (sc.startup.ramp_time, sc.startup.ramp_shape, sc.startup.ramp_from) == \
        (10.0, "cosine", "initial")
    assert metrics["completed"] is True and metrics["duration_s"] == 60.0
    assert metrics["failure_time_s"] is None
    verdict = judge(_row(metrics))
    assert verdict == {"completed": True, "sync_err": True, "cross_track": True, "vt": True}
    # the brief's numbers: final sync error < 0.15 m, mean v_t within 5 % of v_d, every robot
    assert metrics["formation"]["max_abs_sync_err_final"] < 0.15
    for rb in metrics["robots"]:
        assert abs(rb["mean_last_10s"]["vt"] - 0.2) / 0.2 < 0.05, rb["id"]
