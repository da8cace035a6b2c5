"""What each fault kind does to a closed-loop run: inactive outside its window, seeded draws
(same seed identical, another seed another draw with the same statistics) and the measured
effect in the expected direction and order of size, on both plants where the kind has meaning
(the plant-side kinds through the plants' fault API: docs/plant_faults.md)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_equal_to_rounding

import snake_mj
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import config as cfg
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.runner import RunFailed


@pytest.fixture(scope="module")
def triangle(experiments_dir):
    return snake_mj.load(experiments_dir / "paper_formation.toml")


def run(sc, faults, *, duration=30.0, seed=0, plant="simplified"):
    data = cfg.to_dict(sc)
    data["faults"], data["simulation"]["seed"] = faults, seed
    return snake_mj.simulate(cfg.from_dict(data), plant=plant, duration=duration)


def rms(r, name, since):
    w = r.t >= since - 1e-9
    return float(np.sqrt(np.mean(r[name][w] ** 2)))


@pytest.fixture(scope="module")
def healthy(triangle):
    return {30.0: run(triangle, []), 60.0: run(triangle, [], duration=60.0)}


def test_a_fault_is_inactive_before_its_window_and_a_measurement_fault_stops_at_its_end(triangle, healthy):
    r0 = healthy[30.0]
    r = run(triangle, [{"kind": "noise", "field": "theta", "sigma": 0.1, "start_s": 10.0, "end_s": 20.0}])
    before, during, after = r.t < 10.0 - 1e-9, (r.t >= 10.0 - 1e-9) & (r.t < 20.0 - 1e-9), r.t >= 20.0 - 1e-9
    for name in r0.signals:
        np.testing.assert_array_equal(r[name][before], r0[name][before], err_msg=name)
    assert not np.array_equal(r["theta"][after], r0["theta"][after])
    np.testing.assert_array_equal(r["fault_active"][:, 0], during)
    noise = r["measured_theta"] - r["theta"]
    assert np.all(noise[~during] == 0) and np.all(noise[during] != 0)
    assert r.meta["faults"][0]["sigma"] == 0.1 and r.meta["seed"] == 0


@pytest.mark.slow
def test_same_seed_identical_other_seed_another_draw_with_the_same_statistics(triangle):
    faults = [{"kind": "noise", "field": "theta", "sigma": 0.05},
              {"kind": "drop", "probability": 0.2}, {"kind": "jitter", "max_s": 0.005}]
    a, b, c = (run(triangle, faults, duration=20.0, seed=s) for s in (7, 7, 8))
    assert set(a.signals) == set(b.signals)
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    na, nc = a["measured_theta"] - a["theta"], c["measured_theta"] - c["theta"]
    assert not np.allclose(na, nc)
    for n in (na, nc):
        assert abs(n.std() / 0.05 - 1) < 0.05 and abs(n.mean()) < 0.005
    assert abs(rms(a, "vt_err", 10.0) / rms(c, "vt_err", 10.0) - 1) < 0.3


def test_heading_noise_raises_the_rms_heading_error_in_proportion_to_sigma(triangle, healthy):
    base = rms(healthy[60.0], "heading_err", 40.0)
    excess = []
    for sigma in (0.05, 0.1):
        r = run(triangle, [{"kind": "noise", "field": "theta", "sigma": sigma, "start_s": 30.0}],
                duration=60.0)
        excess.append(np.sqrt(rms(r, "heading_err", 40.0) ** 2 - base ** 2))
    assert excess[0] > 2 * base                 # noise dominates the healthy error
    assert 1.6 < excess[1] / excess[0] < 2.4    # in proportion to sigma


def test_a_heading_bias_shifts_the_mean_heading_error_by_minus_the_bias(triangle):
    r = run(triangle, [{"kind": "bias", "field": "theta", "value": 0.05}], duration=60.0)
    mean = r["heading_err"][r.t >= 50.0].mean(0)
    np.testing.assert_allclose(mean, -0.05, rtol=0.1)


def test_an_estimate_delay_lags_the_tangential_position_and_raises_the_heading_error(triangle, healthy):
    pt, he = [rms(healthy[60.0], "pt_err", 50.0)], [rms(healthy[60.0], "heading_err", 50.0)]
    for k in (5, 10, 15):
        r = run(triangle, [{"kind": "delay", "periods": k}], duration=60.0)
        pt.append(rms(r, "pt_err", 50.0))
        he.append(rms(r, "heading_err", 50.0))
        # the controller's p_t,ref follows the p_t it reads: k periods at v_d behind
        assert abs(pt[-1] / (k * 0.01 * 0.2) - 1) < 0.15
    assert pt == sorted(pt) and he == sorted(he)
    with pytest.raises(RunFailed):   # 0.18 s of delay: the loop goes unstable
        run(triangle, [{"kind": "delay", "periods": 18}], duration=60.0)


def test_dropped_updates_degrade_speed_tracking_monotonically(triangle, healthy):
    errs = [rms(healthy[30.0], "vt_err", 20.0)]
    for p in (0.1, 0.2, 0.4):
        errs.append(rms(run(triangle, [{"kind": "drop", "probability": p}]), "vt_err", 20.0))
    assert errs == sorted(errs) and errs[-1] > 1.5 * errs[0]


@pytest.mark.slow
def test_control_period_jitter_degrades_speed_tracking_with_its_size(triangle, healthy):
    errs = [rms(healthy[30.0], "vt_err", 20.0)]
    for m in (0.003, 0.009):
        errs.append(rms(run(triangle, [{"kind": "jitter", "max_s": m}]), "vt_err", 20.0))
    assert errs == sorted(errs) and errs[-1] > 1.1 * errs[0]


def test_a_stopped_robot_leaves_the_others_within_the_bound_of_g(triangle):
    a, v_d = triangle.formation.a, triangle.formation.v_d
    r = run(triangle, [{"kind": "stop", "robot": 2, "start_s": 20.0}], duration=60.0)
    after = r.t >= 20.0
    others = r["vt_ref"][:, [0, 2]]
    assert np.all(others > v_d - a - 1e-9) and np.all(others < v_d + a + 1e-9)
    assert np.all(r["vt"][r.t >= 30.0][:, [0, 2]] > 0.5 * (v_d - a))    # they keep going
    late = r.t >= 50.0
    assert np.all(np.abs(r["px"][late, 0] - r["px"][late, 2]) < 0.05)   # and keep together
    assert r["px"][-1, 1] - r["px"][after, 1][0] < 0.3                   # robot 2 stands
    assert np.all(r["phi_dot_ref"][after, 1] == 0)                        # its gait frozen
    assert r["sync_err"][-1, 1] < -5.0                                    # far behind


@pytest.mark.slow
def test_a_heading_bias_shifts_the_mean_heading_error_on_mujoco_too(triangle):
    r0 = run(triangle, [], duration=30.0, plant="mujoco")
    r = run(triangle, [{"kind": "bias", "field": "theta", "value": 0.1}], duration=30.0, plant="mujoco")
    w = r.t >= 20.0
    shift = r["heading_err"][w].mean(0) - r0["heading_err"][w].mean(0)
    np.testing.assert_allclose(shift, -0.1, rtol=0.05)


@pytest.mark.slow
def test_mujoco_jitter_is_quantised_to_the_physics_step(triangle):
    r0 = run(triangle, [], duration=3.0, plant="mujoco")
    r = run(triangle, [{"kind": "jitter", "max_s": 0.0009}], duration=3.0, plant="mujoco")
    for name in r0.signals:   # below one 1 ms step: no delay at all
        np.testing.assert_array_equal(r[name], r0[name], err_msg=name)
    r = run(triangle, [{"kind": "jitter", "max_s": 0.009}], duration=3.0, plant="mujoco")
    assert not np.array_equal(r["px"], r0["px"])


# -- plant-side kinds: the physically expected effect, on both plants ------------------------------
# Open loop (the gait at a fixed ω, control.paper.OpenLoopGait) shows what a fault does to the
# gait; closed loop, the speed loop holds v_t and answers with λ̇. MuJoCo checks run one snake
# (the default scenario) for a few seconds; on MuJoCo φ is the estimator's (joint_map).

OMEGA = 11.0   # [rad/s] the open-loop gait frequency


def open_loop(sc, faults, *, duration, plant="simplified", actuation=None, **robot):
    data = cfg.to_dict(sc)
    data["faults"] = faults
    data["robot"].update(robot)
    if actuation:
        data["mujoco"]["actuation"] = actuation
    s = cfg.from_dict(data)
    return snake_mj.simulate(s, controller=OpenLoopGait(s, omega=OMEGA), plant=plant, duration=duration)


def mean_since(r, name, since):
    return r[name][r.t >= since - 1e-9].mean(0)


def joint_rms(r, since, *, err=True):
    """(R, N-1) rms of φ - φ_ref (err) or of φ_ref over t >= since."""
    w = r.t >= since - 1e-9
    x = r["phi"][w] - r["phi_ref"][w] if err else r["phi_ref"][w]
    return np.sqrt(np.mean(x ** 2, axis=0))


def joint_law_gain(g, *, omega=OMEGA, k_p=20.0, k_d=5.0):
    """|φ / φ_ref| at ω of φ̈ = g (φ̈_ref - k_d ė - k_p e) (a gain loss on the simplified plant)."""
    return abs(g * (k_p - omega ** 2 + 1j * omega * k_d) / (g * k_p - omega ** 2 + 1j * g * omega * k_d))


@pytest.fixture(scope="module")
def one():
    """One snake (the default scenario): the MuJoCo checks."""
    return cfg.from_dict({})


@pytest.fixture(scope="module")
def healthy_ol(triangle, one):
    """The fault-free open-loop run of (plant, duration, actuation), simulated once."""
    cache = {}

    def get(plant, duration, actuation=None):
        key = (plant, duration, actuation)
        if key not in cache:
            sc = triangle if plant == "simplified" else one
            cache[key] = open_loop(sc, [], duration=duration, plant=plant, actuation=actuation)
        return cache[key]
    return get


def test_a_locked_joint_lowers_vt_at_a_fixed_gait_frequency_and_the_speed_loop_answers(triangle, healthy_ol):
    h = healthy_ol("simplified", 30.0)
    r = open_loop(triangle, [{"kind": "lock", "joint": 5, "start_s": 0.0}], duration=30.0)
    np.testing.assert_array_equal(r["phi"][:, :, 4], np.broadcast_to(r["phi"][0, :, 4], r["phi"][:, :, 4].shape))
    assert np.all(r["v_phi"][1:, :, 4] == 0)                     # held exactly, from the lock on
    q = mean_since(r, "vt", 20.0) / mean_since(h, "vt", 20.0)
    # 8 of 9 joints still bend; the model's thrust sums products of neighbouring joints, of
    # which the middle joint is in two of eight: a loss of order a quarter (measured 0.65)
    assert np.all((q > 0.5) & (q < 0.85))
    # closed loop: v_t ∝ ω at a fixed amplitude, so the speed loop holds v_d at λ̇ / q
    c0, c = run(triangle, [], duration=40.0), run(triangle, [{"kind": "lock", "joint": 5}], duration=40.0)
    ratio = mean_since(c, "lambda_dot", 30.0) / mean_since(c0, "lambda_dot", 30.0)
    np.testing.assert_allclose(ratio, 1 / q, rtol=0.03)          # measured 0.5 %
    np.testing.assert_allclose(mean_since(c, "vt", 30.0), 0.2, atol=0.002)


@pytest.mark.slow
def test_a_locked_joint_on_mujoco_is_held_and_slows_the_gait_less_than_on_the_model(one, healthy_ol):
    h = healthy_ol("mujoco", 5.0)
    r = open_loop(one, [{"kind": "lock", "joint": 5, "start_s": 1.0}], duration=5.0, plant="mujoco")
    lock = r["phi"][r.t >= 1.0 - 1e-9][0, 0, 4]
    assert np.abs(r["phi"][r.t >= 1.1, 0, 4] - lock).max() < 1e-5    # a brake (measured 3e-7 m)
    q = mean_since(r, "vt", 3.0)[0] / mean_since(h, "vt", 3.0)[0]
    assert 0.8 < q < 0.99                                            # one of 9 joints (measured 0.94)


def test_a_gain_loss_scales_the_gait_amplitude_by_the_joint_laws_gain_and_vt_by_its_square(triangle, healthy_ol):
    h = healthy_ol("simplified", 30.0)
    amp0 = joint_rms(h, 20.0, err=False)
    for g in (0.8, 0.5):
        r = open_loop(triangle, [{"kind": "gain_loss", "gain": g}], duration=30.0)
        H = joint_law_gain(g)                                        # 0.81, 0.50
        amp = np.sqrt(np.mean(r["phi"][r.t >= 20.0] ** 2, axis=0)) / amp0
        np.testing.assert_allclose(amp, H, rtol=0.01)               # measured 0.2-0.6 %
        # the averaged model's v_t goes with the amplitude squared
        np.testing.assert_allclose(mean_since(r, "vt", 20.0) / mean_since(h, "vt", 20.0), H ** 2, rtol=0.01)


@pytest.mark.slow
def test_a_gain_loss_on_mujoco_shrinks_the_gait_about_as_the_joint_law_says(one, healthy_ol):
    h = healthy_ol("mujoco", 5.0)
    r = open_loop(one, [{"kind": "gain_loss", "gain": 0.5}], duration=5.0, plant="mujoco")
    amp = np.sqrt(np.mean(r["phi"][r.t >= 3.0] ** 2) / np.mean(h["phi_ref"][h.t >= 3.0] ** 2))
    # computed torque scales M ū + b, not ū: the joint law's |H| = 0.50 to the order (measured 0.54)
    np.testing.assert_allclose(amp, joint_law_gain(0.5), rtol=0.15)
    q = mean_since(r, "vt", 3.0)[0] / mean_since(h, "vt", 3.0)[0]
    assert 0.8 * amp ** 2 < q < 1.3 * amp ** 2                      # measured 1.15 amp²


def test_a_ground_patch_of_higher_c_t_halves_the_open_loop_speed_and_doubles_the_closed_loop_frequency(
        triangle, healthy, healthy_ol):
    patch = {"kind": "ground", "x_min": 1.0, "x_max": 100.0, "y_min": -5.0, "y_max": 5.0, "c_t": 2.0, "c_n": 4.0}
    h = healthy_ol("simplified", 30.0)
    r = open_loop(triangle, [patch], duration=30.0)
    u = open_loop(triangle, [], duration=30.0, c_t=2.0, c_n=4.0)
    np.testing.assert_array_equal(r["ground_patch"][1:, :, 0], np.where(r["px"][:-1] >= 1.0, 0, -1))
    assert np.all(r["px"][r.t >= 10.0] > 1.0)                      # on the patch from t < 10 s
    # on it the robot moves as on uniform ground of its coefficients (m / c_t = 0.5 s later),
    # and the gait's speed goes with (c_n - c_t) / c_t: 2 nominal, 1 on the patch
    np.testing.assert_allclose(mean_since(r, "vt", 20.0), mean_since(u, "vt", 20.0), rtol=1e-6)
    np.testing.assert_allclose(mean_since(r, "vt", 20.0) / mean_since(h, "vt", 20.0), 0.5, rtol=0.01)
    # closed loop: the speed loop holds v_t and answers with twice the frequency on a band
    band = {**patch, "x_min": 2.0, "x_max": 3.0}
    c, c0 = run(triangle, [band]), healthy[30.0]
    for k in range(3):
        on = (c["px"][:, k] > 2.3) & (c["px"][:, k] < 3.0)          # after 1.5 s on the band
        assert on.sum() > 200
        ratio = c["lambda_dot"][on, k].mean() / c0["lambda_dot"][on, k].mean()
        np.testing.assert_allclose(ratio, 2.0, rtol=0.05)          # measured 1.98-2.01
        assert np.abs(c["vt"][on, k] - c0["vt"][on, k]).max() < 0.01


@pytest.mark.slow
def test_a_ground_patch_on_mujoco_acts_per_link_and_slows_the_gait(one, healthy_ol):
    patch = {"kind": "ground", "x_min": -100.0, "x_max": 100.0, "y_min": -100.0, "y_max": 100.0,
             "c_t": 2.0, "c_n": 4.0}
    h = healthy_ol("mujoco", 5.0)
    r = open_loop(one, [patch], duration=5.0, plant="mujoco")
    u = open_loop(one, [], duration=5.0, plant="mujoco", c_t=2.0, c_n=4.0)
    for name in u.signals:   # a patch under every link is that ground (per-link coefficients:
        assert_equal_to_rounding(r[name], u[name], err_msg=name)   # another branch, to rounding)
    q = mean_since(r, "vt", 3.0)[0] / mean_since(h, "vt", 3.0)[0]
    assert 0.4 < q < 0.7     # (c_n - c_t) / c_t halves: 0.5 on the model, measured 0.55 here
    half = open_loop(one, [{**patch, "x_min": 0.2}], duration=2.0, plant="mujoco")
    on, x = half["ground_patch"][:, 0] == 0, half["link_pose"][:, 0, :, 0]
    assert 0 < on.sum() < on.size
    wrong = on != (x >= 0.2)  # decided at each period's start: off only within a period's travel
    assert np.all(np.abs(x[wrong] - 0.2) < 0.005)


def test_a_push_moves_the_robot_sideways_by_the_impulse_over_its_normal_friction(triangle, healthy_ol):
    # Δv_n = J / (N m), decaying at c_n / m: a displacement J / (N c_n) = 0.167 m for 5 N s
    h = healthy_ol("simplified", 14.0)
    r = open_loop(triangle, [{"kind": "push", "robot": 1, "start_s": 10.0, "impulse_y_ns": 5.0}], duration=14.0)
    np.testing.assert_allclose(r["py"][-1, 0] - h["py"][-1, 0], 5.0 / (10 * 3.0), rtol=1e-3)
    np.testing.assert_allclose(r["theta"], h["theta"], rtol=0, atol=1e-12)   # at the CM: no turn
    np.testing.assert_allclose(r["py"][:, 1:], h["py"][:, 1:], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_push_on_mujoco_moves_the_snake_sideways_by_the_impulse_over_its_normal_friction(one, healthy_ol):
    h = healthy_ol("mujoco", 3.0)
    r = open_loop(one, [{"kind": "push", "start_s": 1.0, "impulse_y_ns": 0.5}], duration=3.0, plant="mujoco")
    k = np.searchsorted(r.t, 2.0)
    np.testing.assert_allclose(r["py"][k, 0] - h["py"][k, 0], 0.5 / (10 * 3.0), rtol=0.1)   # measured +1 %


def test_a_push_is_recovered_within_40_s(triangle, healthy):
    # 5 N s across robot 1 at t = 20 s: J / (N c_n) = 0.17 m sideways within 1 s; the LOS law's
    # time constant is about look_ahead / v_d = 14 s, so 40 s later the offset is a small part of it
    r = run(triangle, [{"kind": "push", "robot": 1, "start_s": 20.0, "impulse_y_ns": 5.0}], duration=60.0)
    h = healthy[60.0]
    off = np.abs(r["cross_track"][:, 0] - h["cross_track"][:, 0])
    assert np.all(off[r.t < 20.0 - 1e-9] == 0)
    kick = off[(r.t >= 20.0) & (r.t < 30.0)].max()
    assert 0.8 * 5.0 / 30.0 < kick < 1.2 * 5.0 / 30.0              # measured 1.07 (the heading transient)
    assert off[-1] < 0.2 * kick
    assert r["fault_active"][:, 0].sum() == 1   # one control period


@pytest.mark.slow
def test_a_limp_joint_diverges_under_computed_torque_and_flops_under_servos(one, healthy_ol):
    # computed torque keeps asking the limp joint for its law's acceleration: with τ_j = 0 one
    # mode of the joints' error has no restoring force and is driven (docs/plant_faults.md)
    with pytest.raises(RunFailed, match="joint torque") as failed:
        open_loop(one, [{"kind": "limp", "joint": 5, "start_s": 1.0}], duration=4.0, plant="mujoco")
    assert 1.0 < failed.value.record.t[-1] < 3.0             # measured 1.15 s after the start
    h = healthy_ol("mujoco", 4.0, "servo")
    r = open_loop(one, [{"kind": "limp", "joint": 5, "start_s": 1.0}], duration=4.0, plant="mujoco",
                  actuation="servo")
    err, err0, ref = joint_rms(r, 3.0)[0], joint_rms(h, 3.0)[0], joint_rms(h, 3.0, err=False)[0]
    assert err[4] > 0.5 * ref[4] and err[4] > 100 * err0[4]   # it no longer follows (measured 4 ref)
    q = mean_since(r, "vt", 3.0)[0] / mean_since(h, "vt", 3.0)[0]
    assert q < 0.5                                            # measured 0.20


@pytest.mark.slow
def test_a_torque_limit_above_the_joints_peak_changes_nothing_and_below_it_lags_the_joint(one, healthy_ol):
    # healthy, joint 5's |τ| peaks at 8.9 N m after the first 0.5 s of this gait
    # (python experiments/faults/peak_torque.py)
    h = healthy_ol("mujoco", 4.0)
    above = open_loop(one, [{"kind": "torque_limit", "joint": 5, "limit_nm": 12.0, "start_s": 1.0}],
                      duration=4.0, plant="mujoco")
    for name in h.signals:   # a limit never reached: the fault-free run, to rounding
        assert_equal_to_rounding(above[name], h[name], err_msg=name)
    errs = [joint_rms(h, 3.0)[0, 4]]
    for limit in (8.0, 6.0):
        r = open_loop(one, [{"kind": "torque_limit", "joint": 5, "limit_nm": limit, "start_s": 1.0}],
                      duration=4.0, plant="mujoco")
        errs.append(joint_rms(r, 3.0)[0, 4])
    assert errs == sorted(errs) and errs[1] > 50 * errs[0]    # measured 1.4e-4, 0.046, 0.137 m


PLANT_KINDS = [("simplified", {"kind": "lock", "joint": 5}), ("simplified", {"kind": "gain_loss", "gain": 0.5}),
               ("simplified", {"kind": "ground", "x_min": -9.0, "x_max": 9.0, "y_min": -9.0, "y_max": 9.0,
                               "c_t": 2.0, "c_n": 4.0}),
               ("simplified", {"kind": "push", "robot": 2, "force_y_n": 5.0}),
               ("mujoco", {"kind": "lock", "joint": 5}), ("mujoco", {"kind": "gain_loss", "gain": 0.5}),
               ("mujoco", {"kind": "ground", "x_min": -9.0, "x_max": 9.0, "y_min": -9.0, "y_max": 9.0,
                           "c_t": 2.0, "c_n": 4.0}),
               ("mujoco", {"kind": "push", "force_y_n": 5.0}), ("mujoco", {"kind": "limp", "joint": 5}),
               ("mujoco", {"kind": "torque_limit", "joint": 5, "limit_nm": 2.0})]


@pytest.mark.parametrize("plant,entry", [pytest.param(p, e, marks=[pytest.mark.slow] if p == "mujoco" else [])
                                         for p, e in PLANT_KINDS], ids=[f"{p}-{e['kind']}" for p, e in PLANT_KINDS])
def test_every_plant_side_kind_is_inactive_before_its_window_and_acts_in_it(triangle, one, plant, entry):
    sc, t0 = (triangle, 1.0) if plant == "simplified" else (one, 0.5)
    r0 = run(sc, [], duration=t0 + 0.5, plant=plant)
    try:
        r = run(sc, [{**entry, "start_s": t0}], duration=t0 + 0.5, plant=plant)
    except RunFailed as failed:   # a limp joint under computed torque diverges (above)
        r = failed.record
    n = len(r.t)
    before = r.t < t0 - 1e-9
    assert before.sum() == round(t0 / 0.01) < n             # t = 0 .. t0 - dt
    for name in r0.signals:   # to rounding: a lock runs MuJoCo's lockable scene, another model
        assert_equal_to_rounding(r[name][before], r0[name][:n][before], err_msg=name)
    assert not np.array_equal(r["phi"], r0["phi"][:n])      # it acts in its window
    np.testing.assert_array_equal(r["fault_active"][:, 0], r.t >= t0 - 1e-9)


def test_quantised_heading_is_read_on_the_grid(triangle):
    r = run(triangle, [{"kind": "quantise", "field": "theta", "step": 0.02, "robot": 3}], duration=5.0)
    q = r["measured_theta"][:, 2] / 0.02
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    np.testing.assert_array_equal(r["measured_theta"][:, :2], r["theta"][:, :2])


def test_the_record_metrics_and_recording_say_which_faults_act(triangle, tmp_path):
    from snake_mj.analysis.metrics import compute_metrics
    from snake_mj.presentation.rrd import read_scalars, write_rrd
    from snake_mj.simulation.record import RunRecord
    r = run(triangle, [{"kind": "bias", "field": "vt", "value": 0.01, "start_s": 1.0, "end_s": 2.0},
                       {"kind": "stop", "robot": 1, "start_s": 2.5}], duration=3.0, seed=5)
    assert r["fault_active"].shape == (len(r.t), 2) and r["fault_active"].dtype == bool
    m = compute_metrics(r)
    assert m["seed"] == 5 and [f["kind"] for f in m["faults"]] == ["bias", "stop"]
    assert m["faults"][0] == {"index": 0, "kind": "bias", "start_s": 1.0, "end_s": 2.0, "robot": 0,
                              "joint": 0, "field": "vt", "value": 0.01}
    r.save(tmp_path / "timeseries.npz")
    back = RunRecord.load(tmp_path / "timeseries.npz")
    np.testing.assert_array_equal(back["fault_active"], r["fault_active"])
    np.testing.assert_array_equal(back["measured_vt"], r["measured_vt"])
    assert back.scenario.faults == r.scenario.faults
    path = write_rrd(r, tmp_path / "run.rrd", scene=False)
    for i, kind in enumerate(("bias", "stop")):
        _, _, on = read_scalars(path, f"faults/{i}_{kind}")
        np.testing.assert_array_equal(on, r["fault_active"][:, i].astype(float))


CORE_KINDS = [{"kind": "noise", "field": "vt", "sigma": 0.01}, {"kind": "bias", "field": "py", "value": 0.1},
              {"kind": "quantise", "field": "theta", "step": 0.05}, {"kind": "delay", "periods": 5},
              {"kind": "drop", "probability": 0.3}, {"kind": "jitter", "max_s": 0.005},
              {"kind": "stop", "robot": 2}]


@pytest.mark.parametrize("entry", CORE_KINDS, ids=[e["kind"] for e in CORE_KINDS])
def test_every_core_kind_is_inactive_before_its_window_and_acts_in_it(triangle, entry):
    r0 = run(triangle, [], duration=4.0)
    r = run(triangle, [{**entry, "start_s": 2.0, "end_s": 3.0}], duration=4.0)
    before = r.t < 2.0 - 1e-9
    for name in r0.signals:
        np.testing.assert_array_equal(r[name][before], r0[name][before], err_msg=name)
    assert not np.array_equal(r["px"], r0["px"])          # it acts in its window
    np.testing.assert_array_equal(r["fault_active"][:, 0], (r.t >= 2.0 - 1e-9) & (r.t < 3.0 - 1e-9))
    after = r.t >= 3.0 - 1e-9
    for name in ("vt", "py", "theta"):                    # stateless: the estimate is true again
        if f"measured_{name}" in r.signals:
            np.testing.assert_array_equal(r[f"measured_{name}"][after], r[name][after])


class CallLog(SimplifiedPlant):
    """The simplified plant with the plant-side fault API as a log of calls (no physics): what
    the runtime asks of a plant, independent of the plants' implementation."""

    def __init__(self, scenario):
        super().__init__(scenario)
        self.calls = []

    def _log(self, name, **values):
        self.calls.append((round(self.time, 9), name, {k: (v.copy() if isinstance(v, np.ndarray) else v)
                                                       for k, v in values.items()}))

    def set_actuator_faults(self, *, gain, limit, limp):
        self._log("actuators", gain=gain, limit=limit, limp=limp)

    def lock_joints(self, locked):
        self._log("lock", locked=locked)

    def set_ground_patches(self, patches):
        self._log("ground", patches=list(patches))

    def ground_patch_of(self):
        return np.full((self.x.shape[0], 1), -1)

    def set_push(self, force, link):
        self._log("push", force=force, link=link)


def test_plant_faults_are_applied_at_their_window_edges_with_combined_values(triangle):
    faults = [{"kind": "gain_loss", "robot": 1, "joint": 2, "gain": 0.5, "start_s": 0.5, "end_s": 1.0},
              {"kind": "gain_loss", "robot": 1, "gain": 0.8, "start_s": 0.7},
              {"kind": "lock", "robot": 3, "joint": 9, "start_s": 0.3},
              {"kind": "push", "robot": 2, "impulse_x_ns": 0.5, "start_s": 0.2, "link": 4},
              {"kind": "ground", "x_min": 0.0, "x_max": 1.0, "y_min": -1.0, "y_max": 1.0, "c_t": 2.0, "c_n": 5.0}]
    sc = cfg.from_dict({**cfg.to_dict(triangle), "faults": faults})
    plant = CallLog(sc)
    r = snake_mj.simulate(sc, plant=plant, duration=1.5)
    calls = [(t, name) for t, name, _ in plant.calls]
    assert calls == [(0.0, "ground"), (0.2, "push"), (0.21, "push"), (0.3, "lock"),
                     (0.5, "actuators"), (0.7, "actuators"), (1.0, "actuators")]
    by = {(t, name): v for t, name, v in plant.calls}
    patch = by[0.0, "ground"]["patches"][0]
    assert patch.friction == {"c_t": 2.0, "c_n": 5.0} and (patch.x_max, patch.y_min) == (1.0, -1.0)
    push = by[0.2, "push"]
    np.testing.assert_array_equal(push["force"], [[0, 0], [0.5 / 0.01, 0], [0, 0]])
    assert push["link"][1] == 3 and push["link"][0] == 4    # 1-based link 4; default: the middle
    assert not by[0.21, "push"]["force"].any()
    locked = by[0.3, "lock"]["locked"]
    assert locked.sum() == 1 and locked[2, 8]
    g = by[0.7, "actuators"]["gain"]
    assert g[0, 1] == 0.5 * 0.8 and g[0, 0] == 0.8 and np.all(g[1:] == 1)
    assert np.all(by[1.0, "actuators"]["gain"][0] == 0.8)
    assert np.all(np.isinf(by[0.5, "actuators"]["limit"])) and not by[0.5, "actuators"]["limp"].any()
    assert r["ground_patch"].shape == (len(r.t), 3, 1)
