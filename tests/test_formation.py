"""Formation control (section 7) and the paper's triangle (section 8, Figs 8-11).

The law is NOTES.md's corrected (51):
    v_t,ref^j = v_d − g( Σ_i γ_ji ((p_x^j − p_x^i) − d_ji) ),  g(x) = (2a/π) atan(x).
"""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.control.formation import FormationLaw, g_at, g_prime_at
from snake_mj.control.laws import per_robot

from conftest import window, window_max

DECADES = [(0, 10), (10, 20), (20, 30), (30, 40), (40, 50), (50, 60)]
TRIANGLE_OFFSETS = [0.0, 1.0, 0.0]       # D_x: robot 2 leads robots 1 and 3 by 1 m
ALL_LINKED = np.ones((3, 3)) - np.eye(3)


@pytest.fixture
def law() -> FormationLaw:
    return FormationLaw(ALL_LINKED, TRIANGLE_OFFSETS, v_d=0.2, a=0.1)


# --------------------------------------------------------------------------------------------
# The law itself
# --------------------------------------------------------------------------------------------


def test_laplacian_is_the_papers_gamma_55(law):
    gam = np.array([[0.0, 2.0, 0.5], [2.0, 0.0, 1.0], [0.5, 1.0, 0.0]])
    lap = FormationLaw(gam, [0, 0, 0], 0.2, 0.1).laplacian
    np.testing.assert_allclose(lap, [[2.5, -2.0, -0.5], [-2.0, 3.0, -1.0], [-0.5, -1.0, 1.5]])
    for lp in (lap, law.laplacian):
        np.testing.assert_allclose(lp.sum(1), 0.0, atol=1e-15)     # Γ v1 = 0
        np.testing.assert_allclose(lp, lp.T)
        eig = np.sort(np.linalg.eigvalsh(lp))
        assert abs(eig[0]) < 1e-12 and eig[1] > 1e-6               # zero eigenvalue, simple


def test_sync_error_definition(law):
    px = np.array([0.3, 1.7, -0.2])
    d = np.array(TRIANGLE_OFFSETS)
    expected = [sum(ALL_LINKED[j, i] * ((px[j] - px[i]) - (d[j] - d[i])) for i in range(3))
                for j in range(3)]
    np.testing.assert_allclose(law.sync_error(px), expected, atol=1e-15)


def test_in_formation_every_robot_gets_v_d(law):
    for c in (0.0, 3.7, -12.0):
        px = np.array(TRIANGLE_OFFSETS) + c
        v_ref, v_ref_dot, sync = law.reference(px, np.full(3, 0.2))
        np.testing.assert_allclose(sync, 0.0, atol=1e-12)
        np.testing.assert_allclose(v_ref, 0.2, atol=1e-12)
        np.testing.assert_allclose(v_ref_dot, 0.0, atol=1e-12)   # moving together keeps it


def test_a_robot_ahead_of_its_slot_is_slowed_down(law):
    """The sign NOTES.md corrects: with the printed '+' the formation would diverge."""
    px = np.array([0.5, 1.0, 0.0])             # robot 1 is 0.5 m ahead of its slot
    v_ref, _, sync = law.reference(px, np.zeros(3))
    assert sync[0] > 0 and v_ref[0] < 0.2
    assert v_ref[1] > 0.2 and v_ref[2] > 0.2    # the others are behind it, so they speed up
    px = np.array([0.0, 0.0, 0.0])             # robot 2 starts 1 m behind its slot
    v_ref, _, sync = law.reference(px, np.zeros(3))
    assert sync[1] == pytest.approx(-2.0) and v_ref[1] > 0.2
    assert v_ref[0] < 0.2 and v_ref[2] < 0.2


def test_g_is_bounded_by_a_odd_and_increasing(law):
    a = law.a

    def g(x):                           # g and g' of (51) elementwise: the kernels themselves
        return per_robot(g_at, x, shared=(a,))

    def g_prime(x):
        return per_robot(g_prime_at, x, shared=(a,))
    x = np.concatenate([np.linspace(-50, 50, 2001), [-1e12, 1e12]])
    gx = g(x)
    assert np.all(np.abs(gx) < a)
    assert np.abs(gx[-2:]).min() == pytest.approx(a, rel=1e-9)   # tends to ±a
    assert g(np.array([0.0]))[0] == 0.0
    assert np.all(np.diff(gx[:-2]) > 0)
    np.testing.assert_allclose(g(-x), -gx)
    assert g_prime(np.array([0.0]))[0] == pytest.approx(2 * a / np.pi)
    h = 1e-6
    xs = np.array([-2.0, 0.0, 0.3, 5.0])
    np.testing.assert_allclose(g_prime(xs), (g(xs + h) - g(xs - h)) / (2 * h), rtol=1e-7)
    v_ref, _, _ = law.reference(np.array([100.0, -100.0, 0.0]), np.zeros(3))
    assert np.all(np.abs(v_ref - law.v_d) < a)                    # v_ref ∈ (v_d − a, v_d + a)


def test_v_ref_dot_matches_a_finite_difference(law):
    rng = np.random.default_rng(4)
    for _ in range(5):
        px0, pxd = rng.normal(0, 1.5, 3), rng.normal(0.2, 0.1, 3)
        _, v_ref_dot, _ = law.reference(px0, pxd)
        h = 1e-6
        vp = law.reference(px0 + h * pxd, pxd)[0]
        vm = law.reference(px0 - h * pxd, pxd)[0]
        np.testing.assert_allclose(v_ref_dot, (vp - vm) / (2 * h), rtol=1e-6, atol=1e-10)


def test_the_law_alone_reaches_the_formation():
    """Theorem 3 without the robots' dynamics (p̃_t = 0 in (54)): ṗ_x = v_ref(p_x) converges
    exponentially to p̂_x → c·1 (robot 2 1 m ahead of robots 1 and 3, all at v_d). Near the
    formation (54) is ṗ̂ = −g'(0) Γ p̂, so the rate is g'(0) times Γ's nonzero eigenvalue
    (2a/π · 3 ≈ 0.19 /s for the triangle, γ = 1)."""
    law = FormationLaw(ALL_LINKED, TRIANGLE_OFFSETS, 0.2, 0.1)
    px, dt = np.zeros(3), 0.01
    norms = {}
    for k in range(1, 6001):
        px = px + dt * law.reference(px, np.zeros(3))[0]
        if k in (3000, 6000):
            norms[k * dt] = np.abs(law.sync_error(px)).max()
    v_ref, _, sync = law.reference(px, np.zeros(3))
    rate = np.log(norms[30.0] / norms[60.0]) / 30.0
    assert rate == pytest.approx(2 * law.a / np.pi * 3.0, rel=0.01)
    assert np.abs(sync).max() < 1e-4
    assert px[1] - px[0] == pytest.approx(1.0, abs=1e-4)
    assert px[0] - px[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(v_ref, 0.2, atol=1e-5)


# --------------------------------------------------------------------------------------------
# The triangle of section 8 on the simplified plant (60 s)
# --------------------------------------------------------------------------------------------


def test_triangle_scenario_is_the_papers(paper_formation):
    robots = paper_formation.formation.robots
    assert [rb.y_path for rb in robots] == [1.0, 0.0, -1.0]
    d = [rb.offset_x for rb in robots]
    assert (d[0] - d[1], d[0] - d[2], d[1] - d[2]) == (-1.0, 0.0, 1.0)     # d12, d13, d23
    assert all((rb.x0, rb.y0, rb.theta0_deg, rb.vt0) == (0.0, 0.0, 0.0, 0.1) for rb in robots)
    assert paper_formation.formation.v_d == 0.2


def test_reference_velocities_return_to_v_d(formation_run):
    """Fig 8: each v_t,ref starts away from v_d (robot 2 behind its slot speeds up, robots 1, 3
    ahead of theirs slow down) and converges back to v_d (measured |v_ref − v_d| ≤ 1.1e-4 m/s
    over the last 10 s, from up to 0.07 m/s)."""
    rec = formation_run
    vd = rec.scenario.formation.v_d
    v0 = rec["vt_ref"][0]
    assert v0[1] > vd and v0[0] < vd and v0[2] < vd
    dev = np.abs(rec["vt_ref"] - vd)
    late = dev[window(rec, 50.0)].max(0)
    assert np.all(late < 1e-3 * vd * 2.5)            # 0.25 % of v_d
    assert np.all(late < 0.01 * dev.max(0))
    # and the robots follow their references: v_t → v_t,ref
    assert np.abs(rec["vt_err"][window(rec, 50.0)]).max() < 5e-4


def test_synchronisation_errors_converge_to_zero(formation_run):
    """Fig 10: the argument of g in (51) goes to zero, from (1, −2, 1) m at t = 0.
    Window peaks decrease; the last 10 s stay under 0.2 % of the initial error (measured
    1.7e-3 m for robot 2, 8.6e-4 m for robots 1 and 3)."""
    rec = formation_run
    np.testing.assert_allclose(rec["sync_err"][0], [1.0, -2.0, 1.0], atol=1e-12)
    for j in range(3):
        peaks = window_max(rec, "sync_err", DECADES, robot=j)
        assert all(b < a for a, b in zip(peaks, peaks[1:])), (j, peaks)
        assert peaks[-1] < 0.002 * peaks[0]


def test_triangle_geometry_is_reached(formation_run):
    """Fig 11 / (56): p̂_x → c·1 — robot 2 ends 1 m ahead of robots 1 and 3, which are level;
    the robots lie on y = 1, 0, −1."""
    rec = formation_run
    px, py = rec["px"][-1], rec["py"][-1]
    assert px[1] - px[0] == pytest.approx(1.0, abs=5e-3)
    assert px[1] - px[2] == pytest.approx(1.0, abs=5e-3)
    np.testing.assert_allclose(py, [1.0, 0.0, -1.0], atol=0.03)
    assert px.min() > 10.0                         # the formation moved ≈ v_d · 60 s


def test_robots_1_and_3_converge_to_their_paths(formation_run):
    """Figs 7, 9: robots 1 and 3 start 1 m off their paths and converge (window peaks
    decreasing after the first 10 s; last window under 3 % of the initial offset, measured
    2.6 %); robot 2 starts on its path and stays on it."""
    rec = formation_run
    for j in (0, 2):
        peaks = window_max(rec, "cross_track", DECADES, robot=j)
        assert abs(rec["cross_track"][0, j]) == pytest.approx(1.0)
        assert all(b < a for a, b in zip(peaks[1:], peaks[2:])), (j, peaks)
        assert peaks[-1] < 0.03
    assert np.abs(rec["cross_track"][:, 1]).max() < 1e-9
    # mirror symmetry of the set-up: robots 1 and 3 converge alike (to within the gait's
    # phase asymmetry)
    np.testing.assert_allclose(rec["cross_track"][:, 0], -rec["cross_track"][:, 2], atol=5e-3)


def test_every_robot_reaches_the_maneuvering_manifold(formation_run):
    """Objectives I, II, IV for every robot of the formation (Theorem 2 per robot)."""
    rec = formation_run
    late = window(rec, 50.0)
    assert np.abs(rec["joint_err"][late]).max() < 2e-4          # 0.4 % of α (Taylor residual)
    assert np.abs(rec["heading_err"][late]).max() < 1e-3
    assert np.abs(rec["pt_err"][late]).max() < 2e-3
    ld = rec["lambda_dot"][late]
    assert ld.min() > 0 and np.ptp(ld, axis=0).max() < 0.002 * ld.mean()
    alpha = rec.scenario.gait.amplitude
    assert np.abs(rec["phi_o"]).max() <= alpha and np.abs(rec["phi_o_cmd"]).max() <= alpha
    assert not rec["vt_guard"].any() and not rec["delta1_guard"].any()
