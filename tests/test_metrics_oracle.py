"""Direct oracles for the derived signals and the metrics: values computed by hand from a
known state or a known signal, not from another run of the same code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.analysis.metrics import WINDOW_S, compute_metrics
from snake_mj.simulation.derived import derive
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import simulate
from snake_mj.core.interface import JointCommand


def _triangle():
    robots = [{"id": 1, "y_path": 1.0, "offset_x": 0.0}, {"id": 2, "y_path": 0.0, "offset_x": 1.0},
              {"id": 3, "y_path": -1.0, "offset_x": 0.0}]
    return cfg.Scenario().replace(**{"formation.robots": robots})


def test_transformed_position_and_cross_track_by_hand():
    """The paper's defaults: c_p = (c_n - c_t)/(2l) = 2/0.28, ε = -2(N-1)c_p/(N m λ2) = -0.642857 m."""
    sc = _triangle()
    eps = -2 * 9 * (2.0 / 0.28) / (10 * 1.0 * 20.0)
    assert eps == pytest.approx(-0.6428571428571429)
    theta = np.array([[0.3, -0.2, 1.0]])
    px, py = np.array([[2.0, 3.0, -1.0]]), np.array([[1.2, 0.1, -0.7]])
    vn, v_theta = np.array([[0.01, -0.02, 0.0]]), np.array([[0.5, 0.0, -1.0]])
    zero = np.zeros_like(theta)
    signals = {"theta": theta, "px": px, "py": py, "vn": vn, "v_theta": v_theta, "vt": zero,
               "pt": zero}
    d = derive(sc, signals)
    for j, y_path in enumerate((1.0, 0.0, -1.0)):
        th = theta[0, j]
        assert d["pbar_x"][0, j] == pytest.approx(px[0, j] + eps * (math.cos(th) - 1.0), abs=1e-15)
        assert d["pbar_y"][0, j] == pytest.approx(py[0, j] + eps * math.sin(th), abs=1e-15)
        assert d["vbar_n"][0, j] == pytest.approx(vn[0, j] + eps * v_theta[0, j], abs=1e-15)
        assert d["cross_track"][0, j] == pytest.approx(py[0, j] + eps * math.sin(th) - y_path, abs=1e-15)
    # robot 1: 1.2 - 0.642857 sin 0.3 - 1 = 0.0100227 (p_y alone would say 0.2)
    assert d["cross_track"][0, 0] == pytest.approx(0.0100227, abs=1e-6)


def test_synchronisation_error_by_hand():
    """sync_err_j = Σ_i γ_ji ((p_x^j - p_x^i) - (D_xj - D_xi)) with γ = 1 for every pair."""
    sc = _triangle()
    px = np.array([[2.0, 3.5, 1.0]])
    zero = np.zeros_like(px)
    d = derive(sc, {"theta": zero, "px": px, "py": zero, "vn": zero, "v_theta": zero,
                    "vt": zero, "pt": zero})
    D = (0.0, 1.0, 0.0)
    for j in range(3):
        want = sum((px[0, j] - px[0, i]) - (D[j] - D[i]) for i in range(3) if i != j)
        assert d["sync_err"][0, j] == pytest.approx(want, abs=1e-15)
    assert d["sync_err"][0].tolist() == pytest.approx([0.5, 2.0, -2.5])


def _synthetic(t, **signals) -> RunRecord:
    """A one-robot record whose signals are the given functions of t (others zero)."""
    sc = cfg.Scenario()
    cols = {k: np.asarray(f(t), dtype=float)[:, None] for k, f in signals.items()}
    names = ("px", "py", "theta", "vt", "vt_ref", "lambda_dot", "phi_o", "cross_track", "pt_err",
             "sync_err", "joint_err", "heading_err", "vt_err")
    full = {n: cols.get(n, np.zeros((len(t), 1))) for n in names}
    return RunRecord(sc, "simplified", t, full, {"wall_s": 1.0})


def test_window_statistics_on_a_run_longer_than_the_window():
    """A 30 s ramp x = t: over the last 10 s the mean is 25, the rms sqrt((30³ - 20³)/30)."""
    assert WINDOW_S == 10.0
    t = np.arange(0, 30.0 + 1e-9, 0.01)
    rec = _synthetic(t, cross_track=lambda t: t, heading_err=lambda t: t, vt=lambda t: 0.2 + 0.0 * t,
                     lambda_dot=lambda t: np.where(t >= 20.0, 7.0, 100.0),
                     joint_err=lambda t: np.where(t < 5.0, 1.0, 0.001 * np.sin(t) ** 2))
    r = compute_metrics(rec)["robots"][0]
    w = t >= 20.0 - 1e-9
    assert r["mean_last_10s"]["cross_track"] == pytest.approx(25.0, abs=1e-9)
    assert r["rms_last_10s"]["heading_err"] == pytest.approx(math.sqrt(np.mean(t[w] ** 2)), abs=1e-9)
    assert r["rms_last_10s"]["heading_err"] == pytest.approx(math.sqrt((30**3 - 20**3) / 30.0), abs=1e-2)
    assert r["mean_last_10s"]["lambda_dot"] == 7.0          # nothing before the window leaks in
    assert r["final"]["cross_track"] == pytest.approx(30.0)
    assert r["max_abs"]["joint_err_after_5s"] == pytest.approx(0.001, rel=1e-3)  # the 1.0 before 5 s is out
    assert r["mean_last_10s"]["vt"] == pytest.approx(0.2)


def test_pt_on_the_simplified_plant_is_the_exact_integral_of_a_decaying_speed():
    """A straight snake with its joints held at zero: v̇_t = -(c_t/m) v_t, so
    p_t(t) = v0 (m/c_t)(1 - exp(-c_t t / m)); with c_t/m = 1 1/s the speed falls by e in 1 s."""
    sc = cfg.Scenario().replace(**{"formation.robots": [{"id": 1, "vt0": 0.1}]})
    rec = simulate(sc, plant="simplified", controller=_Hold(sc), duration=3.0)
    exact = 0.1 * (1.0 - np.exp(-rec.t))
    assert np.allclose(rec["vt"][:, 0], 0.1 * np.exp(-rec.t), rtol=1e-9)
    assert np.allclose(rec["pt"][:, 0], exact, rtol=1e-8, atol=1e-12)


def test_pt_on_mujoco_is_the_trapezoidal_integral_of_a_decaying_speed():
    """The same slide on MuJoCo (viscous): p_t integrates the sampled v_t with the trapezoid
    rule, exact to (c_t dt / m)² / 12 ≈ 1e-5 relative here, where the rectangle rule would be
    off by c_t dt / (2 m) = 0.5 %. The distance the centre of mass travelled differs from the
    exact integral by MuJoCo's own first-order stepping, c_t h / (2 m) = 0.05 % at h = 1 ms."""
    sc = cfg.Scenario().replace(**{"formation.robots": [{"id": 1, "vt0": 0.1}]})
    rec = simulate(sc, plant="mujoco", controller=_Hold(sc), duration=2.0)
    vt, pt, px = rec["vt"][:, 0], rec["pt"][:, 0], rec["px"][:, 0]
    assert vt[-1] < 0.2 * vt[0]                                          # the speed varies
    travelled = px - px[0]
    assert np.allclose(pt[1:], travelled[1:], rtol=1e-3)
    trapezoid = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(rec.t) * (vt[1:] + vt[:-1]))])
    assert np.allclose(pt, trapezoid, rtol=1e-12, atol=1e-15)
    assert pt[-1] == pytest.approx(0.1 * (1.0 - math.exp(-2.0)), rel=2e-3)  # MuJoCo's own stepping


class _Hold:
    """Joints held straight (φ_ref = 0): no gait, the body slides."""

    def __init__(self, scenario):
        self.gains = scenario.gains
        self.k = scenario.robot.n_links - 1

    def reset(self, state):
        pass

    def step(self, t, state):
        from snake_mj.control.base import ControlOutput
        z = np.zeros((state.n_robots, self.k))
        return ControlOutput(JointCommand(z, z, z, z, self.gains.k_p, self.gains.k_d), {})
