"""The simplified model (paper eqs 1-9, NOTES.md) and the simplified plant.

Checked against the paper's definitions, not against recorded numbers:

- the constant matrices A, D, D̄ and the coefficients c_p, ε, X, Y;
- the right-hand side of the packed model against NOTES.md's equations written out here;
- the p̄ / v̄_n transformation: algebraically, and along a closed-loop trajectory by finite
  differences (d v̄_n/dt = X v_θ − Y v̄_n has no ēᵀφ term, d v_n/dt has one);
- ēᵀS ≡ 0 for N = 10, δ = 40° (NOTES.md);
- the joint errors follow (13) exactly up to the reference's Taylor extension.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from snake_mj.core import config
from snake_mj.control.gait import gait_phases, gait_vectors
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core.simplified_model import SimplifiedModel, addition_matrix, difference_matrix, pack
from snake_mj.simulation.runner import simulate

from conftest import window


@pytest.fixture(scope="module")
def model() -> SimplifiedModel:
    return SimplifiedModel.from_config(config.RobotConfig())


# --------------------------------------------------------------------------------------------
# Constant matrices and coefficients
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 10])
def test_addition_and_difference_matrices(n):
    a, d = addition_matrix(n), difference_matrix(n)
    assert a.shape == d.shape == (n - 1, n)
    for i in range(n - 1):
        for j in range(n):
            assert a[i, j] == (1.0 if j in (i, i + 1) else 0.0)
            assert d[i, j] == (1.0 if j == i else -1.0 if j == i + 1 else 0.0)


def test_small_matrices_literally():
    np.testing.assert_array_equal(addition_matrix(4), [[1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 1, 1]])
    np.testing.assert_array_equal(difference_matrix(4), [[1, -1, 0, 0], [0, 1, -1, 0], [0, 0, 1, -1]])


@pytest.mark.parametrize("n", [2, 5, 10, 25])
def test_dbar_is_a_right_inverse_of_d(n):
    d = difference_matrix(n)
    dbar = d.T @ np.linalg.inv(d @ d.T)
    assert dbar.shape == (n, n - 1)
    np.testing.assert_allclose(d @ dbar, np.eye(n - 1), atol=1e-12)
    # D̄ maps into the complement of e (D e = 0): eᵀ D̄ = 0, so D̄ D is the projector I - e eᵀ/N
    np.testing.assert_allclose(np.ones(n) @ dbar, 0.0, atol=1e-12)
    np.testing.assert_allclose(dbar @ d, np.eye(n) - np.ones((n, n)) / n, atol=1e-12)
    mdl = SimplifiedModel.from_config(config.RobotConfig(n_links=n))
    np.testing.assert_allclose(mdl.A_Dbar, addition_matrix(n) @ dbar, atol=1e-12)


def test_coefficients_follow_the_papers_formulas(model):
    r = config.RobotConfig()
    n, l, m, ct, cn, l1, l2 = (r.n_links, r.link_length, r.link_mass, r.c_t, r.c_n,
                               r.lambda1, r.lambda2)
    c_p = (cn - ct) / (2 * l)
    eps = -2 * (n - 1) * c_p / (n * m * l2)
    assert model.c_p == pytest.approx(c_p, rel=1e-14)
    assert model.eps == pytest.approx(eps, rel=1e-14)
    assert model.X == pytest.approx(eps * (cn / m - l1), rel=1e-14)
    assert model.Y == pytest.approx(cn / m, rel=1e-14)
    # signs the paper states: c_p > 0 (c_n > c_t), hence ε < 0 and, since c_n/m > λ1, X < 0
    assert model.c_p > 0 and model.eps < 0 and model.X < 0 and model.Y > 0


def test_coefficients_scale_with_parameters():
    """ε ∝ c_p / λ2 and Y = c_n/m respond to the parameters (not constants)."""
    base = SimplifiedModel.from_config(config.RobotConfig())
    other = SimplifiedModel.from_config(config.RobotConfig(lambda2=40.0, link_mass=2.0, c_n=5.0))
    c_p = (5.0 - 1.0) / (2 * 0.14)
    assert other.eps == pytest.approx(-2 * 9 * c_p / (10 * 2.0 * 40.0))
    assert other.Y == pytest.approx(2.5)
    assert other.eps != pytest.approx(base.eps)


@pytest.mark.parametrize("n, delta_deg", [(10, 40.0), (7, 60.0), (5, 90.0)])
def test_gait_sum_vanishes_when_the_phases_close_a_circle(n, delta_deg):
    """NOTES: (N-1)δ = 360° ⇒ ēᵀS ≡ 0 (and ēᵀC ≡ 0) for every λ: the gait alone never turns."""
    phases = gait_phases(n - 1, math.radians(delta_deg))
    lam = np.concatenate([np.linspace(-2 * np.pi, 2 * np.pi, 1001),
                          np.random.default_rng(0).uniform(-100, 100, 200)])
    S, C = gait_vectors(lam, 0.045, phases)
    assert S.shape == (lam.size, n - 1)
    np.testing.assert_allclose(S.sum(-1), 0.0, atol=1e-15)
    np.testing.assert_allclose(C.sum(-1), 0.0, atol=1e-15)


def test_gait_sum_does_not_vanish_otherwise():
    """Control for the test above: with δ = 30° and N = 10, ēᵀS oscillates with λ."""
    S, _ = gait_vectors(np.linspace(0, 2 * np.pi, 101), 0.045, gait_phases(9, math.radians(30.0)))
    assert np.abs(S.sum(-1)).max() > 0.01


# --------------------------------------------------------------------------------------------
# The right-hand side against NOTES.md's equations
# --------------------------------------------------------------------------------------------


def _random_state(rng, r: int, k: int):
    phi = rng.normal(0, 0.03, (r, k))
    v_phi = rng.normal(0, 0.3, (r, k))
    theta, v_theta = rng.uniform(-3, 3, r), rng.normal(0, 0.2, r)
    px, py = rng.normal(0, 2, r), rng.normal(0, 2, r)
    vt, vn, pt = rng.uniform(-0.1, 0.4, r), rng.normal(0, 0.05, r), rng.normal(0, 3, r)
    return phi, v_phi, theta, v_theta, px, py, vt, vn, pt


def test_derivatives_match_the_model_equations(model):
    rng = np.random.default_rng(1)
    k, r = model.n - 1, 4
    phi, v_phi, theta, v_theta, px, py, vt, vn, pt = _random_state(rng, r, k)
    u = rng.normal(0, 1, (r, k))
    x = pack(phi, v_phi, theta, v_theta, px, py, vt, vn, pt)
    assert x.shape == (r, 2 * k + 7)
    dx = model.derivatives(x, u)

    n, m, l1, l2 = model.n, model.m, model.lambda1, model.lambda2
    c_p, ct, cn = (model.c_n - model.c_t) / (2 * model.l), model.c_t, model.c_n
    d = difference_matrix(n)
    a_dbar = addition_matrix(n) @ d.T @ np.linalg.inv(d @ d.T)
    s = phi.sum(-1)
    coupling = np.einsum("ri,ij,rj->r", phi, a_dbar, v_phi)
    np.testing.assert_allclose(dx[:, :k], v_phi)                                   # (1)
    np.testing.assert_allclose(dx[:, k:2 * k], u)                                  # (6)
    np.testing.assert_allclose(dx[:, 2 * k], v_theta)                              # (2)
    np.testing.assert_allclose(dx[:, 2 * k + 1], -l1 * v_theta + l2 / (n - 1) * vt * s)   # (7)
    np.testing.assert_allclose(dx[:, 2 * k + 2], vt * np.cos(theta) - vn * np.sin(theta))  # (4)
    np.testing.assert_allclose(dx[:, 2 * k + 3], vt * np.sin(theta) + vn * np.cos(theta))  # (5)
    np.testing.assert_allclose(dx[:, 2 * k + 4],                                   # (8)
                               -ct / m * vt + 2 * c_p / (n * m) * vn * s - c_p / (n * m) * coupling)
    np.testing.assert_allclose(dx[:, 2 * k + 5], -cn / m * vn + 2 * c_p / (n * m) * vt * s)
    np.testing.assert_allclose(dx[:, 2 * k + 6], vt)                               # (3)


def test_transformation_removes_the_joint_coupling_algebraically(model):
    """d/dt(v_n + ε v_θ) from the untransformed equations equals X v_θ − Y v̄_n for any φ."""
    rng = np.random.default_rng(2)
    k = model.n - 1
    for _ in range(5):
        state = _random_state(rng, 3, k)
        phi, v_phi, theta, v_theta, px, py, vt, vn, pt = state
        dx = model.derivatives(pack(*state), np.zeros((3, k)))
        vbar_dot = dx[:, 2 * k + 5] + model.eps * dx[:, 2 * k + 1]
        _, _, vbar = model.transformed(theta, px, py, vn, v_theta)
        np.testing.assert_allclose(vbar_dot, model.vbar_n_rate(v_theta, vbar), atol=1e-12)
        pbar_y_dot = dx[:, 2 * k + 3] + model.eps * np.cos(theta) * v_theta
        np.testing.assert_allclose(pbar_y_dot, model.pbar_y_rate(theta, vt, vbar), atol=1e-12)
        # and the untransformed v_n does see ēᵀφ: its rate changes when φ does
        dx2 = model.derivatives(pack(phi + 0.01, *state[1:]), np.zeros((3, k)))
        assert np.all(np.abs(dx2[:, 2 * k + 5] - dx[:, 2 * k + 5]) > 1e-4)


def test_transformed_coordinates_definition(model):
    theta, px, py, vn, vth = np.array([0.3]), np.array([1.0]), np.array([-2.0]), np.array([0.01]), np.array([0.2])
    pbx, pby, vbn = model.transformed(theta, px, py, vn, vth)
    eps = model.eps
    assert pbx[0] == pytest.approx(1.0 + eps * (math.cos(0.3) - 1))
    assert pby[0] == pytest.approx(-2.0 + eps * math.sin(0.3))
    assert vbn[0] == pytest.approx(0.01 + eps * 0.2)


# --------------------------------------------------------------------------------------------
# Along a closed-loop trajectory (finite differences of the recorded states)
# --------------------------------------------------------------------------------------------

FD_TOL = 1e-4
"""Tolerance on a central difference of the recorded states [m/s^2 or m/s]. The central
difference at h = 10 ms errs by h²/6 times the third derivative; the states' third derivatives
are O(0.1) here, so the truncation is O(1e-6) (measured ≈ 2e-6 for v̄_n, 4e-7 for p̄_y).
1e-4 leaves margin and is still far below the terms each check discriminates (≥ 1e-2)."""


def _central(x, dt):
    return (x[2:] - x[:-2]) / (2 * dt)


def test_vbar_n_rate_has_no_joint_coupling_along_a_trajectory(single_run, model):
    rec = single_run
    dt = rec.scenario.simulation.dt
    s = {k: rec[k][:, 0] for k in ("vbar_n", "vn", "v_theta", "vt", "theta")}
    phi_sum = rec["phi"][:, 0].sum(-1)
    fd_vbar = _central(s["vbar_n"], dt)
    rhs_vbar = model.vbar_n_rate(s["v_theta"], s["vbar_n"])[1:-1]
    assert np.abs(fd_vbar - rhs_vbar).max() < FD_TOL

    # d v_n/dt does depend on ēᵀφ: it follows the untransformed equation with the coupling term
    fd_vn = _central(s["vn"], dt)
    coupling = (2 * model.c_p / (model.n * model.m) * s["vt"] * phi_sum)[1:-1]
    np.testing.assert_allclose(fd_vn, (-model.Y * s["vn"])[1:-1] + coupling, atol=FD_TOL, rtol=0)
    assert np.abs(coupling).max() > 100 * FD_TOL          # the coupling is really exercised
    # ... so v_n does not obey the transformed law; dropping the coupling is detectable
    assert np.abs(fd_vn - (model.X * s["v_theta"] - model.Y * s["vn"])[1:-1]).max() > 100 * FD_TOL
    assert np.abs(fd_vn - (-model.Y * s["vn"])[1:-1]).max() > 100 * FD_TOL


def test_pbar_y_rate_along_a_trajectory(single_run, model):
    rec = single_run
    dt = rec.scenario.simulation.dt
    th, vt, vn, vbar = (rec[k][:, 0] for k in ("theta", "vt", "vn", "vbar_n"))
    fd = _central(rec["pbar_y"][:, 0], dt)
    np.testing.assert_allclose(fd, model.pbar_y_rate(th, vt, vbar)[1:-1], atol=FD_TOL, rtol=0)
    # v_n instead of v̄_n (the paper's printed (38)) misses ε v_θ cos θ, which is large here
    wrong = (vt * np.sin(th) + vn * np.cos(th))[1:-1]
    assert np.abs(fd - wrong).max() > 100 * FD_TOL
    # while p_y itself obeys (5) with the untransformed v_n
    np.testing.assert_allclose(_central(rec["py"][:, 0], dt), wrong, atol=FD_TOL, rtol=0)


def test_heading_tangential_and_position_equations_along_a_trajectory(single_run, model):
    rec = single_run
    dt = rec.scenario.simulation.dt
    th, vth, vt, vn = (rec[k][:, 0] for k in ("theta", "v_theta", "vt", "vn"))
    phi, v_phi = rec["phi"][:, 0], rec["v_phi"][:, 0]
    phi_sum = phi.sum(-1)
    np.testing.assert_allclose(_central(th, dt), vth[1:-1], atol=FD_TOL, rtol=0)
    np.testing.assert_allclose(_central(vth, dt), model.heading_accel(vth, vt, phi_sum)[1:-1],
                               atol=FD_TOL, rtol=0)
    np.testing.assert_allclose(_central(rec["px"][:, 0], dt),
                               (vt * np.cos(th) - vn * np.sin(th))[1:-1], atol=FD_TOL, rtol=0)
    np.testing.assert_allclose(_central(rec["pt"][:, 0], dt), vt[1:-1], atol=FD_TOL, rtol=0)


def test_tangential_equation_along_a_trajectory(fine_single_run, model):
    """(8). v̇_t carries the propulsion term −(c_p/(N m)) φᵀ A D̄ v_φ, which oscillates at twice
    the gait frequency (≈ 22 rad/s): a central difference at 10 ms would err by (ωh)²/6 ≈ 1 %
    of it, so this check reads the 2 ms run (0.03 %), after the first second's joint transient
    (whose jerks are not resolved by any sampling)."""
    rec = fine_single_run
    dt = rec.scenario.simulation.dt
    vt, vn = rec["vt"][:, 0], rec["vn"][:, 0]
    phi, v_phi = rec["phi"][:, 0], rec["v_phi"][:, 0]
    propulsion = -model.c_p / (model.n * model.m) * model.coupling(phi, v_phi)
    vt_dot = model.tangential_accel(vt, vn, phi.sum(-1), model.coupling(phi, v_phi))
    late = window(rec, 1.0)[1:-1]
    resid = np.abs(_central(vt, dt) - vt_dot[1:-1])[late]
    assert resid.max() < 2e-5
    assert np.abs(propulsion[1:-1][late]).max() > 1000 * resid.max()   # the term is exercised


# --------------------------------------------------------------------------------------------
# Joint errors follow (13)
# --------------------------------------------------------------------------------------------


def analytic_13(t, e0, ed0, k_p, k_d):
    """Solution of φ̃̈ + k_d φ̃̇ + k_p φ̃ = 0 (underdamped, k_d² < 4 k_p), per joint."""
    sigma = k_d / 2
    wd = math.sqrt(k_p - sigma * sigma)
    t = np.asarray(t)[:, None]
    return np.exp(-sigma * t) * (e0 * np.cos(wd * t) + (ed0 + sigma * e0) / wd * np.sin(wd * t))


OMEGA = 10.0


def _open_loop(sc, dt):
    sc = sc.replace(**{"simulation.dt": dt})
    return simulate(sc, controller=OpenLoopGait(sc, omega=OMEGA), duration=5.0)


@pytest.fixture(scope="module")
def open_loop_runs(paper_single):
    return {dt: _open_loop(paper_single, dt) for dt in (0.01, 0.005)}


def _taylor_bound(sc, dt):
    """Size of the deviation from (13) that the reference's third-order Taylor extension makes.

    Each period the plant tracks the cubic extension of φ_ref; the true reference differs at
    τ = dt by α ω⁴ dt⁴/24 in position and α ω⁴ dt³/6 in velocity. Re-basing on the true
    reference every period acts on (13) like a forcing of α ω⁴ dt²/6 at the gait frequency ω,
    whose response is that over |k_p − ω² + i k_d ω|.
    """
    g, a = sc.gains, sc.gait.amplitude
    return a * OMEGA**4 * dt**2 / 6 / abs(complex(g.k_p - OMEGA**2, g.k_d * OMEGA))


def test_joint_errors_follow_13_from_a_known_initial_error(open_loop_runs, paper_single):
    """The plant starts with φ = v_φ = 0, off the manifold: φ̃(0) = −S(0), φ̃̇(0) = −ω C(0)."""
    sc, dt = paper_single, 0.01
    rec = open_loop_runs[dt]
    g = sc.gains
    err = (rec["phi"] - rec["phi_ref"])[:, 0]
    derr = (rec["v_phi"] - rec["phi_dot_ref"])[:, 0]
    S0, C0 = gait_vectors(np.zeros(1), sc.gait.amplitude, gait_phases(9, sc.gait.phase_shift))
    np.testing.assert_allclose(err[0], -S0[0], atol=1e-15)
    np.testing.assert_allclose(derr[0], -OMEGA * C0[0], atol=1e-15)
    pred = analytic_13(rec.t, -S0[0], -OMEGA * C0[0], g.k_p, g.k_d)
    dev = np.abs(err - pred).max()
    # 3x the Taylor-extension estimate (≈ 8e-5 m = 0.2 % of α); the error itself starts at α
    assert dev < 3 * _taylor_bound(sc, dt)
    assert np.abs(err[0]).max() > 100 * dev
    # (13) is exponentially stable: after 5 s only the Taylor residual is left
    assert np.abs(err[window(rec, 4.0)]).max() < 3 * _taylor_bound(sc, dt)


def test_joint_error_deviation_from_13_is_the_taylor_residual(open_loop_runs):
    """Halving dt divides the deviation from (13) by 4 (∝ dt²), as the Taylor-extension
    residual predicts; a modelling error in the plant would not shrink with dt."""
    devs = {}
    for dt, rec in open_loop_runs.items():
        g = rec.scenario.gains
        err = (rec["phi"] - rec["phi_ref"])[:, 0]
        derr = (rec["v_phi"] - rec["phi_dot_ref"])[:, 0]
        devs[dt] = np.abs(err - analytic_13(rec.t, err[0], derr[0], g.k_p, g.k_d)).max()
    assert devs[0.005] / devs[0.01] == pytest.approx(0.25, abs=0.05)


def _deviation_from_13(rec, t1=None):
    g = rec.scenario.gains
    err = (rec["phi"] - rec["phi_ref"])[:, 0]
    derr = (rec["v_phi"] - rec["phi_dot_ref"])[:, 0]
    m = window(rec, 0.0, t1)
    return np.abs(err[m] - analytic_13(rec.t[m], err[0], derr[0], g.k_p, g.k_d)).max()


def test_joint_errors_follow_13_in_closed_loop(paper_single, single_run):
    """With the paper's full controller (λ̈ = u_λ held per period, φ_o through (19)) the
    joint error still obeys (13) from φ̃(0) = −S(0), φ̃̇(0) = 0 (λ = λ̇ = φ_o = 0 at t = 0).

    The deviation is again the Taylor-extension residual: 0.2 % of α at dt = 2 ms, and ∝ dt²
    (25x larger at the default 10 ms, where λ̇ peaks at 18 rad/s during the start)."""
    sc = paper_single.replace(**{"simulation.dt": 0.002})
    rec = simulate(sc, duration=3.0)
    err = (rec["phi"] - rec["phi_ref"])[:, 0]
    derr = (rec["v_phi"] - rec["phi_dot_ref"])[:, 0]
    S0, _ = gait_vectors(np.zeros(1), sc.gait.amplitude, gait_phases(9, sc.gait.phase_shift))
    np.testing.assert_allclose(err[0], -S0[0], atol=1e-15)
    np.testing.assert_allclose(derr[0], 0.0, atol=1e-15)
    fine = _deviation_from_13(rec)
    assert fine < 1e-4                                     # measured ≈ 2.6e-5
    coarse = _deviation_from_13(single_run, 3.0)
    assert 16 < coarse / fine < 36                         # (10 ms / 2 ms)² = 25


def test_euler_integrator_is_first_order_and_close(paper_single):
    """The comparison integrator ("euler") integrates the same equations: over 5 s it stays
    near the RK4/closed-form plant and approaches it as dt shrinks."""
    def final(dt, integ):
        sc = paper_single.replace(**{"simulation.dt": dt, "simulation.integrator": integ})
        rec = simulate(sc, controller=OpenLoopGait(sc, omega=OMEGA), duration=3.0)
        return np.array([rec["px"][-1, 0], rec["py"][-1, 0], rec["vt"][-1, 0]])
    ref = final(0.002, "rk4")
    e1 = np.abs(final(0.002, "euler") - ref).max()
    e2 = np.abs(final(0.001, "euler") - ref).max()
    assert e1 < 1e-2                       # measured 5.0e-3 (px, py in m, v_t in m/s)
    assert 0.4 < e2 / e1 < 0.6             # first order: halving dt halves the error (0.49)


# --------------------------------------------------------------------------------------------
# The simplified plant's compiled period kernel is the model above
# --------------------------------------------------------------------------------------------


def _plant_and_command(paper_formation, rng, **changes):
    from snake_mj.core.interface import JointCommand
    from snake_mj.plants.simplified import SimplifiedPlant
    plant = SimplifiedPlant(paper_formation.replace(**changes))
    r, k = plant.x.shape[0], plant._k
    plant.x = pack(*_random_state(rng, r, k))
    cmd = JointCommand(*(rng.normal(size=(r, k)) * s for s in (0.04, 0.3, 3.0, 30.0)), 20.0, 5.0)
    return plant, cmd


def _fine_rk4(model, x, cmd, dt, n):
    """n classical RK4 steps of the whole packed state under model.derivatives and ū = the
    command's law (12) at each stage time: the reference the plant's closed form must meet."""
    h = dt / n
    for i in range(n):
        tau = i * h
        f = lambda s, y: model.derivatives(y, cmd.accel(s, y[:, :model.n - 1],  # noqa: E731
                                                        y[:, model.n - 1:2 * model.n - 2]))
        a = f(tau, x)
        b = f(tau + h / 2, x + h / 2 * a)
        c = f(tau + h / 2, x + h / 2 * b)
        d = f(tau + h, x + h * c)
        x = x + h / 6 * (a + 2 * (b + c) + d)
    return x


def test_plant_period_is_the_model_under_the_joint_law(paper_formation):
    """One control period of the plant (joints in closed form by (13), body by RK4 on the
    model's rates) against 400 RK4 steps of SimplifiedModel.derivatives under (12): the joints
    agree to rounding, the body to RK4's truncation, which falls as substeps⁻⁴."""
    dt, body = 0.01, {}
    for substeps in (1, 3):
        rng = np.random.default_rng(5)
        plant, cmd = _plant_and_command(paper_formation, rng, **{"simulation.substeps": substeps})
        k = plant._k
        ref = _fine_rk4(plant.model, plant.x.copy(), cmd, dt, 400)   # itself within 3e-15
        x0 = plant.x.copy()
        plant.step(cmd, dt)
        np.testing.assert_allclose(plant.x[:, :2 * k], ref[:, :2 * k], rtol=0, atol=1e-13)
        body[substeps] = np.abs(plant.x[:, 2 * k:] - ref[:, 2 * k:]).max()
        assert np.abs(plant.x - x0)[:, 2 * k:].max() > 1e6 * body[1]   # the step moves the body
    assert body[1] < 1e-9                                  # measured 1.4e-10
    assert 40 < body[1] / body[3] < 160                    # 3⁴ = 81 (measured 81)


def test_plant_divergence_is_reported_as_before(paper_formation):
    """±inf heading at a stage: 'overflow (math domain error)' at t + dt, nothing advanced;
    NaN: 'non-finite value after the step', the time advanced, the state kept."""
    from snake_mj.plants.base import PlantDiverged
    rng = np.random.default_rng(6)
    for integrator in ("rk4", "euler"):
        plant, cmd = _plant_and_command(paper_formation, rng, **{"simulation.integrator": integrator})
        k = plant._k
        for bad, message, t_after in ((np.inf, "overflow (math domain error)", 0.0),
                                      (np.nan, "non-finite value after the step", 0.01)):
            if integrator == "euler" and bad == np.inf:   # Euler: numpy's cos(inf) is NaN
                message, t_after = "non-finite value after the step", 0.01
            plant.time = 0.0
            x = plant.x.copy()
            x[1, 2 * k] = bad
            plant.x = x
            with pytest.raises(PlantDiverged) as info:
                plant.step(cmd, 0.01)
            assert str(info.value) == f"run diverged at t = 0.010 s: simplified state ({message})"
            assert plant.time == t_after and plant.x is x


def test_plant_takes_command_subclasses_and_array_likes(paper_formation):
    """A JointCommand subclass steps the plant with its own ``accel``: one Euler step, or
    ``substeps`` RK4 steps of the model with ū = its accel at each stage (the closed form is
    for a plain JointCommand only: tests/test_joint_law.py); lists and broadcastable arrays
    step it as the (R, N-1) float arrays they stand for."""
    from snake_mj.core.interface import JointCommand

    class Doubled(JointCommand):
        def accel(self, tau, phi, v_phi):
            return 2.0 * super().accel(tau, phi, v_phi)

    rng = np.random.default_rng(7)
    for integrator in ("rk4", "euler"):
        plant, cmd = _plant_and_command(paper_formation, rng, **{"simulation.integrator": integrator})
        x0, k = plant.x.copy(), plant._k
        doubled = Doubled(cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref, cmd.phi_dddot_ref,
                          cmd.k_p, cmd.k_d)

        def step(c):
            plant.x = x0.copy()
            plant.step(c, 0.01)
            return plant.x
        base = step(cmd)
        if integrator == "euler":
            u = doubled.accel(0.0, x0[:, :k], x0[:, k:2 * k])
            np.testing.assert_array_equal(step(doubled), x0 + 0.01 * plant.model.derivatives(x0, u))
            assert np.abs(step(doubled) - base).max() > 1e-4
        else:
            np.testing.assert_allclose(step(doubled), _fine_rk4(plant.model, x0, doubled, 0.01, 1),
                                       rtol=0, atol=1e-14)
            assert np.abs(step(doubled) - base).max() > 1e-4
        as_lists = JointCommand(*(a.tolist() for a in (cmd.phi_ref, cmd.phi_dot_ref,
                                                       cmd.phi_ddot_ref, cmd.phi_dddot_ref)),
                                cmd.k_p, cmd.k_d)
        np.testing.assert_array_equal(step(as_lists), base)
        one = JointCommand(*(np.broadcast_to(a[:1], a.shape).copy() for a in
                             (cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref, cmd.phi_dddot_ref)),
                           cmd.k_p, cmd.k_d)
        row = JointCommand(*(a[:1] for a in (one.phi_ref, one.phi_dot_ref, one.phi_ddot_ref,
                                             one.phi_dddot_ref)), cmd.k_p, cmd.k_d)
        np.testing.assert_array_equal(step(row), step(one))
        bad = JointCommand(*(a[:, :3] for a in (cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref,
                                                cmd.phi_dddot_ref)), cmd.k_p, cmd.k_d)
        with pytest.raises(ValueError):
            step(bad)


def test_the_model_and_the_plant_run_compiled_or_as_the_same_python(paper_formation,
                                                                     experiments_dir):
    """The kernels are numba-compiled when numba is there (snake_mj.core.compiled), and
    SNAKE_MJ_NO_JIT=1 runs the very same functions as Python: the triangle's first second
    agrees to rounding either way."""
    import json
    import os
    import subprocess
    import sys

    from snake_mj.core import compiled, simplified_model
    from snake_mj.plants.simplified import plant as simplified
    for fn in (simplified_model.body_rates, simplified_model.derivatives, simplified.advance):
        assert hasattr(fn, "py_func") == compiled.enabled()
    code = ("import json; from snake_mj.core import config, compiled;"
            "from snake_mj.simulation.runner import simulate;"
            f"r = simulate(config.load({str(experiments_dir / 'paper_formation.toml')!r}), duration=1.0);"
            "print(json.dumps([compiled.enabled(), r['px'][-1].tolist(), r['vt'][-1].tolist()]))")
    env = {**os.environ, "SNAKE_MJ_NO_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    jit, px, vt = json.loads(out.stdout.strip().splitlines()[-1])
    assert jit is False
    rec = simulate(paper_formation, duration=1.0)
    np.testing.assert_allclose(px, rec["px"][-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(vt, rec["vt"][-1], rtol=0, atol=1e-12)
