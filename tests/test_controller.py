"""The paper's single-robot maneuvering controller (sections 4-6) against the paper's claims.

- building blocks: gait (10) and its derivatives, joint law (12), LOS (14) and its
  derivatives, static compensator (17), reference filter (19), δ̇2 derivative, (28)-(35);
- singular cases of (17) (v_t → 0) and (29) (δ1 → 0) are guarded, never NaN;
- closed loop: heading error follows (18) on the constraint manifold; V3 of (33) decreases as
  (36) says and p̃_t, ṽ_t → 0; λ̇ converges to a positive constant (Fig 6); |φ_o| ≤ α
  (Remark 1); the cross-track error converges to zero (section 6.2, Fig 9).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
from scipy.linalg import expm

from snake_mj.core import config
from snake_mj.control.filters import (dirty_advance_at, dirty_coefficients, dirty_derivative_at,
                                      reference_accel_at, reference_advance_at,
                                      reference_coefficients, reference_jerk_at)
from snake_mj.control.formation import FormationLaw, soft_start_at
from snake_mj.control.gait import gait_phases, gait_reference, gait_vectors
from snake_mj.control.laws import per_robot
from snake_mj.core.interface import joint_control
from snake_mj.control.guidance import los_heading_at, static_compensator_at
from snake_mj.control.paper import PaperController, PaperParams, paper_params
from snake_mj.control.speed import compensator_input_at, speed_terms_at
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.core.interface import ReducedState

from conftest import window, window_max

DECADES = [(0, 10), (10, 20), (20, 30), (30, 40), (40, 50), (50, 60)]


def _params(sc: config.Scenario | None = None, **changes) -> PaperParams:
    """The controller's parameter set for ``sc`` (the defaults) with ``changes``."""
    sc = sc or config.Scenario()
    p = paper_params(sc, SimplifiedModel.from_config(sc.controller_model()),
                     FormationLaw.from_scenario(sc))
    return p._replace(**{k: float(v) for k, v in changes.items()})


# --------------------------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------------------------


def test_gait_reference_derivatives_are_consistent():
    """φ_ref (10) and its derivatives for λ(t) = λ0 + λ̇0 t + ½ λ̈ t² (λ̈ held) and a cubic φ_o:
    compare with finite differences of φ_ref(t) itself."""
    alpha, phases = 0.045, gait_phases(9, math.radians(40))
    lam0, ld0, ldd = 0.7, 9.0, 3.0
    po = np.array([0.01, -0.02, 0.5, 4.0])    # φ_o, φ̇_o, φ̈_o, φ⃛_o at t = 0

    def ref_at(t):
        lam = np.array([lam0 + ld0 * t + 0.5 * ldd * t * t])
        S, _ = gait_vectors(lam, alpha, phases)
        return S + (po[0] + po[1] * t + po[2] * t * t / 2 + po[3] * t**3 / 6)

    S, C = gait_vectors(np.array([lam0]), alpha, phases)
    r, rd, rdd, rddd = gait_reference(S, C, np.array([ld0]), np.array([ldd]), *(np.array([v]) for v in po))
    np.testing.assert_allclose(r, ref_at(0.0), atol=1e-15)
    h = 1e-4          # central differences err by h²/6 · f⁽³⁾ ≈ 1e-8 (f⁽³⁾ ≈ α λ̇³ ≈ 33 m/s³)
    f = [ref_at(k * h) for k in (-1, 0, 1)]
    np.testing.assert_allclose(rd, (f[2] - f[0]) / (2 * h), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(rdd, (f[2] - 2 * f[1] + f[0]) / h**2, rtol=1e-5, atol=1e-6)
    h = 1e-3
    f = [ref_at(k * h) for k in (-2, -1, 0, 1, 2)]
    # λ⃛ = 0 makes the third derivative −3 λ̇ λ̈ α sin − λ̇³ α cos + φ⃛_o exactly
    np.testing.assert_allclose(rddd, (f[4] - 2 * f[3] + 2 * f[1] - f[0]) / (2 * h**3), rtol=1e-3, atol=1e-4)


def test_joint_law_12_gives_13():
    """ū of (12) inserted in (6): φ̃̈ = ū − φ̈_ref = −K_d φ̃̇ − K_p φ̃."""
    rng = np.random.default_rng(0)
    phi, v_phi, ref, ref_d, ref_dd = (rng.normal(size=(2, 9)) for _ in range(5))
    u = joint_control(phi, v_phi, ref, ref_d, ref_dd, 20.0, 5.0)
    np.testing.assert_allclose(u - ref_dd, -5.0 * (v_phi - ref_d) - 20.0 * (phi - ref), atol=1e-12)


def test_los_heading_and_its_derivatives():
    """θ_ref = −atan(e/Δ) (14); θ̇_ref, θ̈_ref against finite differences along e(t)."""
    d = 2.8
    def e_of(t):
        return 1.3 - 0.2 * t + 0.05 * t * t

    def theta_of(t):
        return -np.arctan(e_of(t) / d)
    t0, h = 0.4, 1e-4
    e, ed, edd = e_of(t0), -0.2 + 0.1 * t0, 0.1
    p = _params(look_ahead=d)
    th, thd, thdd = per_robot(los_heading_at, np.array([e]), np.array([ed]), np.array([edd]), p=p)
    assert th[0] == pytest.approx(-math.atan(e / d))
    assert thd[0] == pytest.approx((theta_of(t0 + h) - theta_of(t0 - h)) / (2 * h), rel=1e-7)
    assert thdd[0] == pytest.approx((theta_of(t0 + h) - 2 * theta_of(t0) + theta_of(t0 - h)) / h**2,
                                    rel=1e-5)
    # points towards the path: positive cross-track error → negative heading, and |θ_ref| < π/2
    assert los_heading_at(5.0, 0.0, 0.0, p)[0] < 0
    assert abs(los_heading_at(1e9, 0.0, 0.0, p)[0]) < math.pi / 2


KW = dict(lambda1=0.5, lambda2=20.0, n_links=10, k_theta=0.1, vt_min=0.05)
PK = _params(**KW)


def test_static_compensator_turns_15_into_18():
    """Inserting φ_o of (17) into the right-hand side of (15) leaves −λ1 θ̃̇ − k_θ θ̃."""
    rng = np.random.default_rng(3)
    err, thd, thdd, s_sum = (rng.normal(0, 0.1, 5) for _ in range(4))
    vt = rng.uniform(0.06, 0.4, 5)
    phi_o, guarded = per_robot(static_compensator_at, err, thd, thdd, vt, s_sum, p=PK)
    assert not guarded.any()
    l1, l2 = KW["lambda1"], KW["lambda2"]
    err_dot = rng.normal(0, 0.1, 5)
    rhs_15 = -l1 * err_dot - l1 * thd + l2 / 9 * vt * s_sum + l2 * vt * phi_o - thdd
    np.testing.assert_allclose(rhs_15, -l1 * err_dot - KW["k_theta"] * err, atol=1e-12)


@pytest.mark.parametrize("vt", [0.0, -0.1, 1e-300, -5.0])
def test_static_compensator_guard_at_small_or_negative_vt(vt):
    phi_o, guarded = static_compensator_at(0.2, 0.01, 0.0, vt, 0.0, PK)
    assert guarded
    assert np.isfinite(phi_o)
    # the guarded value is (17) evaluated at v_t = vt_min (same sign as for a slow forward snake)
    ref, _ = static_compensator_at(0.2, 0.01, 0.0, KW["vt_min"], 0.0, PK)
    assert phi_o == pytest.approx(ref)


def _state(n_robots=1, k=9, **over):
    base = dict(phi=np.zeros((n_robots, k)), v_phi=np.zeros((n_robots, k)),
                theta=np.zeros(n_robots), v_theta=np.zeros(n_robots), px=np.zeros(n_robots),
                py=np.zeros(n_robots), vt=np.full(n_robots, 0.1), vn=np.zeros(n_robots),
                pt=np.zeros(n_robots))
    base.update({key: np.asarray(v, dtype=float) for key, v in over.items()})
    return ReducedState(**base)


def _all_finite(out):
    cmd = out.command
    arrays = [cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref, cmd.phi_dddot_ref]
    arrays += [np.asarray(v, dtype=float) for v in out.signals.values()]
    return all(np.isfinite(a).all() for a in arrays)


@pytest.mark.parametrize("vt", [0.0, -0.2, 1e-12])
def test_controller_guard_v_t_zero_or_negative(paper_single, vt):
    """(17) divides by v_t: a state with v_t = 0 or < 0 gives finite φ_o and vt_guard."""
    ctl = PaperController(paper_single)
    state = _state(vt=[vt], py=[0.3], theta=[0.2])
    ctl.reset(state)
    for k in range(3):                       # and it stays finite over several periods
        out = ctl.step(k * 0.01, state)
        assert bool(out.signals["vt_guard"][0])
        assert _all_finite(out)
        assert np.isfinite(out.command.accel(0.0, state.phi, state.v_phi)).all()


def test_controller_guard_delta1_zero(paper_single):
    """(29) divides by δ1 = ηC. With a zero gait amplitude S = C = 0, so δ1 = 0 exactly: the
    guard keeps δ2 finite and reports delta1_guard."""
    sc = paper_single.replace(**{"gait.amplitude": 0.0})
    ctl = PaperController(sc)
    state = _state()
    ctl.reset(state)
    for k in range(3):
        out = ctl.step(k * 0.01, state)
        assert bool(out.signals["delta1_guard"][0])
        assert abs(out.signals["delta1"][0]) == pytest.approx(sc.filter.delta1_min)
        assert np.isfinite(out.signals["delta2"][0])
        assert _all_finite(out)


class _SpeedTerms(NamedTuple):
    """What :func:`~snake_mj.control.speed.speed_terms_at` returns, by name."""
    pt_err: np.ndarray
    vt_err: np.ndarray
    z1: np.ndarray
    delta1: np.ndarray
    delta2: np.ndarray
    guarded: np.ndarray


def test_speed_terms_definitions_and_delta1_guard():
    """δ1 = ηC with η = −(c_p/(N m)) Φ_refᵀ A D̄, z1 = ṽ_t + k_z0 p̃_t (24); δ1 → 0 guarded."""
    mdl = SimplifiedModel.from_config(config.RobotConfig())
    phases = gait_phases(9, math.radians(40))
    S, C = gait_vectors(np.array([0.3, 1.7]), 0.045, phases)
    phi_ref = S + np.array([0.002, -0.001])[:, None]
    common = dict(pt=np.array([1.0, 2.0]), pt_ref=np.array([1.1, 1.9]), vt=np.array([0.15, 0.25]),
                  vn=np.array([0.01, -0.02]), vt_ref=np.array([0.2, 0.2]),
                  vt_ref_dot=np.array([0.0, 0.01]), phi_o_dot=np.array([0.001, 0.0]))
    p = _params(m=mdl.m, n_links=mdl.n, c_t=mdl.c_t, c_p=mdl.c_p, k_z0=5.0, k_z1=0.5,
                delta1_min=1e-4)

    def speed_terms(phi_ref, C):
        c = common
        return _SpeedTerms(*per_robot(speed_terms_at, c["pt"], c["pt_ref"], c["vt"], c["vn"],
                                      c["vt_ref"], c["vt_ref_dot"], phi_ref, C, c["phi_o_dot"],
                                      shared=(mdl.A_Dbar,), p=p))
    st = speed_terms(phi_ref, C)
    eta = -(mdl.c_p / (mdl.n * mdl.m)) * phi_ref @ mdl.A_Dbar
    np.testing.assert_allclose(st.delta1, (eta * C).sum(-1))
    np.testing.assert_allclose(st.z1, (common["vt"] - 0.2) + 5.0 * (common["pt"] - common["pt_ref"]))
    assert not st.guarded.any()
    # (28) with λ̇ = δ2 (z2 = 0): the bracket of (28) becomes −(c_t/m + k_z1) z1
    pt_err, vt_err = st.pt_err, st.vt_err
    bracket = (pt_err - mdl.c_t / mdl.m * st.z1 - mdl.c_t / mdl.m * common["vt_ref"]
               + mdl.c_t / mdl.m * 5.0 * pt_err
               + 2 * mdl.c_p / (mdl.n * mdl.m) * common["vn"] * phi_ref.sum(-1)
               + st.delta1 * st.delta2 + eta.sum(-1) * common["phi_o_dot"]
               - common["vt_ref_dot"] + 5.0 * vt_err)
    np.testing.assert_allclose(bracket, -(mdl.c_t / mdl.m + 0.5) * st.z1, atol=1e-12)
    # δ1 → 0
    zero = speed_terms(np.zeros_like(phi_ref), C)
    assert zero.guarded.all()
    np.testing.assert_allclose(np.abs(zero.delta1), 1e-4)
    assert np.isfinite(zero.delta2).all()


def test_compensator_input_35():
    u, z2 = compensator_input_at(0.1, 0.02, 10.0, 12.0, 0.5, _params(k_z2=0.1))
    assert z2 == pytest.approx(-2.0)
    assert u == pytest.approx(-0.1 * 0.02 + 0.5 - 0.1 * (-2.0))


def test_reference_filter_19_is_exact_under_zero_order_hold():
    """The φ_o filter advances (19) exactly over dt with its input held; ÿ, y⃛ consistent."""
    w, z, dt = 4.0, 1.0, 0.01
    coef = reference_coefficients(w, z, dt)
    a = np.array([[0, 1], [-w * w, -2 * z * w]])
    b = np.array([0.0, w * w])
    r, y, y_dot = 0.02, 0.0, 0.0
    for _ in range(100):
        y, y_dot = reference_advance_at(y, y_dot, r, *coef)
    big = np.zeros((3, 3))
    big[:2, :2], big[:2, 2] = a, b
    x = (expm(big * 1.0) @ np.array([0.0, 0.0, 0.02]))[:2]
    assert y == pytest.approx(x[0], rel=1e-10)
    assert y_dot == pytest.approx(x[1], rel=1e-10)
    y_ddot = reference_accel_at(y, y_dot, r, w, z)
    assert y_ddot == pytest.approx((a @ x + b * 0.02)[1], rel=1e-10)
    assert reference_jerk_at(y_dot, y_ddot, w, z) == pytest.approx((a @ (a @ x + b * 0.02))[1],
                                                                   rel=1e-10)
    for _ in range(2000):
        y, y_dot = reference_advance_at(y, y_dot, r, *coef)
    assert y == pytest.approx(0.02, rel=1e-9)      # unit DC gain


@pytest.mark.parametrize("dt, tau", [(0.01, 0.1), (0.002, 0.01), (0.01, 0.02)])
def test_dirty_derivative_is_exact_for_a_sampled_ramp(dt, tau):
    """The δ̇2 estimate of (35) must not be biased: for a sampled ramp its steady value is the
    slope (a 1/τ gain would overestimate by ≈ 1 + dt/(2τ), which slowed z2 in (36))."""
    gain, decay = dirty_coefficients(tau, dt)
    x_f, slope = 0.0, 3.0
    for k in range(int(20 * tau / dt) + 50):
        x = slope * k * dt
        est = dirty_derivative_at(x, x_f, gain)
        x_f = dirty_advance_at(x, x_f, decay)
    assert est == pytest.approx(slope, rel=1e-9)


class _Assembled:
    """The paper controller's period assembled in Python from the laws' kernels tested above,
    each applied robot by robot (:func:`per_robot`; the pre-compilation ``PaperController.step``):
    the oracle for the compiled kernel's wiring."""

    def __init__(self, sc, state):
        self.sc, self.mdl, n = sc, SimplifiedModel.from_config(sc.robot), state.n_robots
        self.y_path = np.array([rb.y_path for rb in sc.formation.robots])
        self.law = FormationLaw.from_scenario(sc)
        self.p = _params(sc)
        self.phases = gait_phases(sc.robot.n_links - 1, sc.gait.phase_shift)
        dt = sc.simulation.dt
        self.po_coef = reference_coefficients(sc.filter.omega_n, sc.filter.damping, dt)
        self.th_coef = reference_coefficients(sc.guidance.derivative_filter_omega, 1.0, dt)
        self.d2_gain, self.d2_decay = dirty_coefficients(sc.filter.delta2_tau, dt)
        self.po, self.po_dot = np.zeros(n), np.zeros(n)
        self.th, self.th_dot = np.zeros(n), np.zeros(n)
        self.d2_lag = np.zeros(n)
        self.lam, self.lam_dot, self.pt_ref = np.zeros(n), np.zeros(n), np.array(state.pt)
        self.v0 = np.array(state.vt) if sc.startup.ramp_from == "initial" else np.zeros(n)
        self.periods = 0
        self.first = True

    def step(self, st):
        sc, mdl, p, dt = self.sc, self.mdl, self.p, self.sc.simulation.dt
        flt, fo = sc.filter, sc.guidance.derivative_filter_omega
        c, s = np.cos(st.theta), np.sin(st.theta)
        e = st.py + mdl.eps * s - self.y_path
        zero = 0 * e
        if sc.guidance.reference_derivatives == "model":
            vbar_n = st.vn + mdl.eps * st.v_theta
            vt_dot = mdl.tangential_accel(st.vt, st.vn, st.phi.sum(-1), mdl.coupling(st.phi, st.v_phi))
            e_ddot = (vt_dot * s + mdl.vbar_n_rate(st.v_theta, vbar_n) * c
                      + st.v_theta * (st.vt * c - vbar_n * s))
            th, thd, thdd = per_robot(los_heading_at, e, st.vt * s + vbar_n * c, e_ddot, p=p)
            los = th
        else:
            los = per_robot(los_heading_at, e, zero, zero, p=p)[0]
            if self.first:
                self.th, self.th_dot = los.copy(), np.zeros_like(los)
            th, thd = self.th, self.th_dot
            thdd = per_robot(reference_accel_at, th, thd, los, shared=(fo, 1.0))
        S, C = gait_vectors(self.lam, sc.gait.amplitude, self.phases)
        cmd, guard = per_robot(static_compensator_at, st.theta - th, thd, thdd, st.vt,
                               S.sum(-1), p=p)
        po, pod = self.po, self.po_dot
        podd = per_robot(reference_accel_at, po, pod, cmd, shared=(flt.omega_n, flt.damping))
        vt_ref, vt_ref_dot, _ = self.law.reference(st.px, st.vt * c - st.vn * s)
        vt_ref, vt_ref_dot = per_robot(soft_start_at, self.periods * dt, self.v0, vt_ref,
                                       vt_ref_dot, p=p)
        t = _SpeedTerms(*per_robot(speed_terms_at, st.pt, self.pt_ref, st.vt, st.vn, vt_ref,
                                   vt_ref_dot, S + po[:, None], C, pod, shared=(mdl.A_Dbar,),
                                   p=p))
        if self.first:
            self.d2_lag = t.delta2.copy()
        d2_dot = per_robot(dirty_derivative_at, t.delta2, self.d2_lag, shared=(self.d2_gain,))
        u, z2 = per_robot(compensator_input_at, t.z1, t.delta1, self.lam_dot, t.delta2, d2_dot,
                          p=p)
        jerk = per_robot(reference_jerk_at, pod, podd, shared=(flt.omega_n, flt.damping))
        refs = gait_reference(S, C, self.lam_dot, u, po, pod, podd, jerk)
        sig = {"theta_ref": th, "theta_ref_dot": thd, "theta_los": los, "vt_ref": vt_ref,
               "vt_ref_dot": vt_ref_dot, "pt_ref": self.pt_ref, "lambda": self.lam,
               "lambda_dot": self.lam_dot, "u_lambda": u, "phi_o": po, "phi_o_cmd": cmd,
               "delta1": t.delta1, "delta2": t.delta2, "z1": t.z1, "z2": z2,
               "vt_guard": guard, "delta1_guard": t.guarded}
        self.lam = self.lam + self.lam_dot * dt + 0.5 * u * dt * dt
        self.lam_dot, self.pt_ref = self.lam_dot + u * dt, self.pt_ref + vt_ref * dt
        self.po, self.po_dot = per_robot(reference_advance_at, po, pod, cmd, shared=self.po_coef)
        self.d2_lag = per_robot(dirty_advance_at, t.delta2, self.d2_lag, shared=(self.d2_decay,))
        self.th, self.th_dot = per_robot(reference_advance_at, th, thd, los, shared=self.th_coef)
        self.first, self.periods = False, self.periods + 1
        return refs, sig


@pytest.mark.parametrize("mode, ramp", [("filter", 0.0), ("model", 0.0), ("filter", 0.2)])
def test_compiled_period_is_the_laws_assembled(paper_formation, mode, ramp):
    """PaperController's one compiled call per period gives what the law functions give when
    assembled in Python, over 40 periods of the triangle on the plant's own state arrays (a
    rounding-level difference: sums in another order), with the same signals, dtypes and order;
    also with a soft start ([startup], 0.2 s: it ends within the 40 periods)."""
    from snake_mj.plants import make_plant

    sc = paper_formation.replace(**{"guidance.reference_derivatives": mode,
                                    "startup.ramp_time": ramp})
    plant = make_plant(sc, "simplified")
    state = plant.reset()
    ctl, ref = PaperController(sc), _Assembled(sc, state)
    ctl.reset(state)
    for k in range(40):
        out = ctl.step(k * sc.simulation.dt, state)
        refs, sig = ref.step(state)
        assert list(out.signals) == list(sig)
        for name, v in sig.items():
            assert out.signals[name].dtype == v.dtype, name
            np.testing.assert_allclose(out.signals[name], v, rtol=1e-12, atol=1e-14, err_msg=name)
        cmd = out.command
        for got, want in zip((cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref, cmd.phi_dddot_ref), refs):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        assert (cmd.k_p, cmd.k_d) == (sc.gains.k_p, sc.gains.k_d)
        plant.step(cmd, sc.simulation.dt)
        state = plant.state()
    assert np.abs(out.signals["lambda_dot"]).min() > 1.0      # the loop did move


def test_mismatched_lengths_raise_instead_of_reading_past_an_array(paper_single):
    """Compiled loops do not check bounds: the wrappers refuse arrays of different lengths
    (as the numpy laws' broadcasting did) rather than read or write past one."""
    one, two = np.zeros(1), np.zeros(2)
    with pytest.raises(ValueError):
        per_robot(los_heading_at, two, one, np.zeros(3), p=_params())
    with pytest.raises(ValueError):
        per_robot(compensator_input_at, two, two, np.zeros(3), two, two, p=_params())
    S, C = gait_vectors(two, 0.045, gait_phases(9, 0.7))
    with pytest.raises(ValueError):
        gait_reference(S, C, np.zeros(3), two, two, two, two, two)
    with pytest.raises(ValueError):
        FormationLaw(np.ones((3, 3)) - np.eye(3), [0.0, 1.0, 0.0], 0.2, 0.1).reference(two, two)
    ctl = PaperController(paper_single)                  # one robot, 9 joints
    with pytest.raises(ValueError, match="2 robots"):
        ctl.step(0.0, _state(n_robots=2))
    with pytest.raises(ValueError, match="5 joints"):
        ctl.step(0.0, _state(k=5))


def test_the_paper_parameters_reach_the_kernel_by_name():
    """PaperParams is the one declaration: every [gains] field is in it by itself, each field
    the scenario sets arrives under its own name inside paper_step's kernels (a distinct value
    per field, read back through the kernel's unpack), and a law reads what it needs by name."""
    from dataclasses import fields

    from snake_mj.control import paper
    from snake_mj.core.compiled import njit, pack, unpack

    assert {f.name for f in fields(config.GainsConfig)} <= set(PaperParams._fields)
    sc = config.Scenario().replace(**{"gains.k_theta": 0.37, "gains.k_z2": 0.29,
                                      "guidance.look_ahead": 3.1, "formation.a": 0.07})
    p = _params(sc)
    assert (p.k_theta, p.k_z2, p.look_ahead, p.a) == (0.37, 0.29, 3.1, 0.07)
    distinct = PaperParams(*(float(i + 1) for i in range(len(PaperParams._fields))))

    @njit
    def read_back(vector):
        return unpack(paper.PaperParams, vector)

    assert tuple(read_back(pack(distinct))) == tuple(distinct)
    ctl = PaperController(sc)
    assert np.array_equal(ctl._p, pack(ctl.params)) and ctl.params.k_theta == 0.37
    # a law reads its gains by name from any parameter set that has them
    phi_o, _ = static_compensator_at(0.2, 0.01, 0.0, 0.1, 0.0, p)
    phi_o_k, _ = static_compensator_at(0.2, 0.01, 0.0, 0.1, 0.0, p._replace(k_theta=0.74))
    assert phi_o_k - phi_o == pytest.approx(-0.37 * 0.2 / (p.lambda2 * 0.1))


def test_the_laws_are_the_compiled_kernels():
    """With numba, every law the tests above call runs as the compiled kernel the controller
    uses (no Python copy beside it); without numba, the same functions run as Python."""
    from snake_mj.control import filters, formation, gait, guidance, paper, speed
    from snake_mj.core import compiled

    kernels = [gait.gait_vectors_at, gait.gait_reference_at, gait._gait_vectors,
               gait._gait_reference, guidance.los_angle_at, guidance.los_heading_at,
               guidance.static_compensator_at, speed.speed_terms_at, speed.compensator_input_at,
               formation.g_at, formation.g_prime_at, formation.sync_error_at,
               formation.formation_reference_at, formation._sync_error,
               filters.reference_accel_at, filters.reference_jerk_at,
               filters.reference_advance_at, filters.dirty_derivative_at,
               filters.dirty_advance_at, paper.paper_step]
    assert all(hasattr(k, "py_func") == compiled.enabled() for k in kernels)


# --------------------------------------------------------------------------------------------
# Closed loop: heading (18)
# --------------------------------------------------------------------------------------------

HEADING_T0 = 3.0
"""Start of the (18) comparison window [s]: by then the joint transient of (13) has decayed
to e^{−2.5·3} ≈ 6e-4 of its initial size, i.e. the robot is on the constraint manifold."""
HEADING_TOL = 0.02
"""Allowed deviation from (18), relative to |θ̃(t0)|. On the manifold the only difference
between (15)+(17) and (18) is φ_o − φ_o,cmd, the lag of the reference filter (19): with
ω_n = 60 rad/s it is ≈ 2ψ/ω_n · φ̇_o ≈ 2e-4 m, a forcing λ2 v_t · 2e-4 ≈ 8e-4 rad/s² against
k_θ θ̃ ≈ 0.025 rad/s² at t0; it accounts for the measured 0.7 %. 2 % leaves margin and still
fails for the default ω_n = 4 rad/s (see the control test below)."""


def _heading_deviation(rec, t0=HEADING_T0):
    g, r = rec.scenario.gains, rec.scenario.robot
    err = rec["heading_err"][:, 0]
    err_dot = (rec["v_theta"] - rec["theta_ref_dot"])[:, 0]
    i0 = int(np.searchsorted(rec.t, t0 - 1e-9))
    x0 = np.array([err[i0], err_dot[i0]])
    pred = _solution_18(rec.t[i0:] - rec.t[i0], x0, g.k_theta, r.lambda1)
    return np.abs(err[i0:] - pred).max() / abs(x0[0]), x0


def _solution_18(t, x0, k_theta, lambda1):
    """θ̃(t) of θ̃̈ + λ1 θ̃̇ + k_θ θ̃ = 0 from (θ̃, θ̃̇)(0) = x0, through the eigenvalues."""
    a = np.array([[0.0, 1.0], [-k_theta, -lambda1]])
    w, v = np.linalg.eig(a)
    c = np.linalg.solve(v, x0.astype(complex))
    return (v[0, :] * c * np.exp(np.outer(t, w))).sum(-1).real


def test_heading_error_follows_18_on_the_constraint_manifold(fine_single_run):
    dev, x0 = _heading_deviation(fine_single_run)
    assert abs(x0[0]) > 0.1                 # a real transient to follow (θ̃(3 s) ≈ −0.25 rad)
    assert not fine_single_run["vt_guard"].any()
    assert dev < HEADING_TOL


def test_heading_check_detects_a_slow_reference_filter(single_run):
    """Control for the test above: with the default φ_o filter (ω_n = 4 rad/s) φ_o lags (17)
    by ≈ 0.5 s and the heading error measurably leaves (18) (measured ≈ 8 %)."""
    dev, _ = _heading_deviation(single_run)
    assert dev > HEADING_TOL


def test_heading_error_converges(single_run, offpath_run):
    for rec in (single_run, offpath_run):
        late = np.abs(rec["heading_err"][window(rec, 50.0), 0]).max()
        assert late < 0.01 * np.abs(rec["heading_err"][:, 0]).max()   # measured 0.06 %, 0.1 %


# --------------------------------------------------------------------------------------------
# Closed loop: speed (21)-(36)
# --------------------------------------------------------------------------------------------


def _v3(rec):
    return 0.5 * (rec["pt_err"][:, 0] ** 2 + rec["z1"][:, 0] ** 2 + rec["z2"][:, 0] ** 2)


def _v3_rate_36(rec):
    g, r = rec.scenario.gains, rec.scenario.robot
    return -(g.k_z0 * rec["pt_err"][:, 0] ** 2 + (r.c_t / r.link_mass + g.k_z1) * rec["z1"][:, 0] ** 2
             + g.k_z2 * rec["z2"][:, 0] ** 2)


def test_v3_decreases_as_36_says(fine_single_run):
    """(36): V̇3 = −k_z0 p̃_t² − (c_t/m + k_z1) z1² − k_z2 z2² on the constraint manifold.

    With δ̇2 estimated accurately (τ = 10 ms, dt = 2 ms) V3 never increases after the joint
    transient, and its decrease over each window matches the integral of (36) within 3 %
    (measured: 1.9 % over [3, 5] s, < 0.3 % later). Pointwise equality is not expected: δ̇2
    comes from a dirty derivative, which lags the gait-frequency ripple of δ2."""
    rec = fine_single_run
    v3, rate = _v3(rec), _v3_rate_36(rec)
    after = window(rec, HEADING_T0)
    assert (np.diff(v3[after]) <= 0).all()
    for a, b in [(3, 5), (5, 10), (10, 15), (15, 20)]:
        m = window(rec, a, b)
        drop = v3[m][-1] - v3[m][0]
        integral = np.trapezoid(rate[m], rec.t[m])
        assert drop == pytest.approx(integral, rel=0.03)


def test_z2_decays_at_k_z2(single_run):
    """V3 is dominated by z2 (z2(0) = −δ2(0) ≈ −42 rad/s), whose rate in (36) is k_z2: at the
    default settings z2 decays like e^{−k_z2 t} within 5 %."""
    rec = single_run
    z2, k = np.abs(rec["z2"][:, 0]), rec.scenario.gains.k_z2
    for a, b in [(0, 20), (20, 40), (40, 60)]:
        i, j = (int(np.searchsorted(rec.t, x - 1e-9)) for x in (a, b))
        rate = -math.log(z2[j] / z2[i]) / (b - a)
        assert rate == pytest.approx(k, rel=0.05)


@pytest.mark.parametrize("name", ["pt_err", "vt_err"])
def test_tangential_errors_converge_to_zero(single_run, name):
    """(36) ⇒ (p̃_t, ṽ_t) → 0 exponentially: each 10 s window's peak below the previous one,
    the last one under 2 % of the first (measured: p̃_t 0.075 → 0.0006 m, ṽ_t 0.12 → 7e-5 m/s)."""
    peaks = window_max(single_run, name, DECADES)
    assert all(b < a for a, b in zip(peaks, peaks[1:]))
    assert peaks[-1] < 0.02 * peaks[0]


def test_tangential_velocity_tracks_v_d(single_run):
    rec = single_run
    vd = rec.scenario.formation.v_d
    late = window(rec, 50.0)
    assert np.abs(rec["vt"][late, 0] - vd).max() < 0.005 * vd     # measured 8e-5 m/s = 0.04 %
    assert np.abs(rec["vt_ref"][:, 0] - vd).max() == 0.0                   # one robot: v_ref = v_d


def test_gait_frequency_converges_to_a_positive_constant(single_run):
    """Fig 6: λ̇ converges to a positive constant."""
    rec = single_run
    ld = rec["lambda_dot"][:, 0]
    last, prev = ld[window(rec, 50.0)], ld[window(rec, 40.0, 50.0)]
    assert last.min() > 0
    assert np.ptp(last) < 0.002 * last.mean()               # measured 0.08 %
    assert abs(last.mean() - prev.mean()) < 0.002 * last.mean()
    assert np.ptp(ld[window(rec, 10.0, 20.0)]) > 5 * np.ptp(last)  # it did settle


def test_no_guard_is_needed_in_the_papers_scenario(single_run, offpath_run):
    for rec in (single_run, offpath_run):
        assert not rec["vt_guard"].any()
        assert not rec["delta1_guard"].any()
        assert rec["vt"][:, 0].min() > rec.scenario.guidance.vt_min


# --------------------------------------------------------------------------------------------
# Remark 1: |φ_o| ≤ α
# --------------------------------------------------------------------------------------------


def test_phi_o_within_alpha_in_the_papers_scenario(single_run):
    """Remark 1 / Fig 6. Here even the raw static compensator stays within α throughout
    (measured max |φ_o,cmd| = 0.021 m, filtered 0.012 m, α = 0.045 m), and φ_o → 0."""
    rec = single_run
    alpha = rec.scenario.gait.amplitude
    assert np.abs(rec["phi_o"][:, 0]).max() <= alpha
    assert np.abs(rec["phi_o_cmd"][:, 0]).max() <= alpha
    assert np.abs(rec["phi_o"][window(rec, 50.0), 0]).max() < 0.01 * alpha


@pytest.mark.parametrize("mode", ["filter", "model"])
def test_phi_o_ultimately_bounded_by_alpha(offpath_run, offpath_run_model, mode):
    """Remark 1 claims an *ultimate* bound. Started 30° away from the path with θ̇_ref, θ̈_ref
    from the model, the raw command (17) exceeds α during the first half second (measured
    peak 0.055 m = 1.22 α, back within α by t = 0.48 s); with the θ_ref reference filter (the
    default) it peaks at 0.041 m. In both, the filtered φ_o that the joints receive stays
    within α and after 1 s both are within α for the rest of the run."""
    rec = offpath_run if mode == "filter" else offpath_run_model
    assert rec.scenario.guidance.reference_derivatives == mode
    alpha = rec.scenario.gait.amplitude
    raw = np.abs(rec["phi_o_cmd"][:, 0])
    if mode == "model":
        assert raw.max() > alpha                        # the honest part: it does overshoot
    assert raw[window(rec, 1.0)].max() <= alpha
    assert np.abs(rec["phi_o"][:, 0]).max() <= alpha
    assert np.abs(rec["phi_o"][window(rec, 50.0), 0]).max() < 0.01 * alpha


# --------------------------------------------------------------------------------------------
# Geometric task: cross-track error → 0
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["single_run", "offpath_run"])
def test_cross_track_converges_to_zero(request, which):
    """Section 6.2 / Fig 9: p̄_y → y_path. Paper scenario (1 m off) and a robot 0.5 m off its
    path headed 30° away. After the first 20 s each 10 s window's peak is below the previous
    one; the last is below 6 % of the initial offset (measured 2.4 % and 3.8 %)."""
    rec = request.getfixturevalue(which)
    peaks = window_max(rec, "cross_track", DECADES)
    e0 = abs(rec["py"][0, 0] - rec.scenario.formation.robots[0].y_path)
    assert e0 >= 0.5
    assert all(b < a for a, b in zip(peaks[1:], peaks[2:]))
    assert peaks[-1] < 0.06 * e0
    py_final = rec["py"][-1, 0]
    assert abs(py_final - rec.scenario.formation.robots[0].y_path) < 0.05
    assert rec["px"][-1, 0] > 10.0          # while moving along the path at ≈ v_d


@pytest.mark.parametrize("mode", ["model", "filter"])
def test_cross_track_decay_rate_on_the_path_following_manifold(single_run_model, single_run, mode):
    """On Γ2 (θ = θ_ref, v_t = v_d) with small e, (14), (38) and (9) give
    ė = −v_d e/Δ + v̄_n,  v̄_n ≈ (X/Y) θ̇_ref ≈ −(X/Y) ė/Δ  ⇒  e ∝ exp(−v_d t/(Δ + X/Y)).
    The paper's (43) bounds v̄_n as a disturbance; here it speeds convergence by
    Δ/(Δ + X/Y) ≈ 1.24 (X < 0). With θ_ref = the LOS heading ("model") the measured decay
    rate over [30, 60] s is within 5 % of the prediction; the θ_ref reference filter (the
    default, ω = 2 rad/s, a lag of 2/ω = 1 s) steers by an older, larger heading and
    converges faster still (measured 0.0932/s against 0.0883/s): within 10 %, and faster."""
    rec = single_run_model if mode == "model" else single_run
    assert rec.scenario.guidance.reference_derivatives == mode
    mdl = SimplifiedModel.from_config(rec.scenario.robot)
    vd, d = rec.scenario.formation.v_d, rec.scenario.guidance.look_ahead
    predicted = vd / (d + mdl.X / mdl.Y)
    e = np.abs(rec["cross_track"][:, 0])
    i, j = (int(np.searchsorted(rec.t, x - 1e-9)) for x in (30.0, 60.0))
    measured = -math.log(e[j] / e[i]) / (rec.t[j] - rec.t[i])
    assert measured == pytest.approx(predicted, rel=0.05 if mode == "model" else 0.10)
    if mode == "filter":
        assert measured > predicted
    assert measured > 1.1 * vd / d                      # not the plain LOS rate v_d/Δ
