"""Setup and checks shared by several test modules: small scenarios and MuJoCo plants, the
open-loop gait on both plants, last-window means, and the closed-loop convergence assertions
that the computed-torque (test_mujoco_closed_loop) and servo (test_mujoco_servo) runs share.

Imported as ``from helpers import ...`` (tests/ has no __init__.py; pytest puts it on sys.path,
as for badcontrollers.py). Fixtures stay in conftest.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from snake_mj.analysis.metrics import compute_metrics
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import config as cfg
from snake_mj.plants.mujoco import MujocoPlant
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import simulate


# -- setup ----------------------------------------------------------------------------------------


def robots(n_robots: int) -> list[dict]:
    """``formation.robots`` for n robots: ids 1..n on the paths y = 0, 1, ..., n - 1 [m]."""
    return [{"id": i + 1, "y_path": float(i)} for i in range(n_robots)]


def scenario(n_robots: int = 1, **changes) -> cfg.Scenario:
    """The default scenario with ``robots(n_robots)`` and the dotted-key ``changes``."""
    return cfg.Scenario().replace(**{"formation.robots": robots(n_robots), **changes})


def mujoco_plant(n_robots: int = 1, **changes) -> MujocoPlant:
    """A MuJoCo plant of ``scenario(n_robots, **changes)``."""
    return MujocoPlant(scenario(n_robots, **changes))


def gait_on_both_plants(sc: cfg.Scenario, *, omega: float = 8.0,
                        duration: float = 4.0) -> tuple[RunRecord, dict[str, RunRecord]]:
    """The open-loop gait at ω [rad/s] for ``duration`` [s]: the simplified plant's run, and
    the MuJoCo runs by friction model ("viscous", "coulomb")."""
    ref = simulate(sc, plant="simplified", controller=OpenLoopGait(sc, omega=omega),
                   duration=duration)
    runs = {}
    for friction in ("viscous", "coulomb"):
        s = sc.replace(**{"mujoco.friction": friction})
        runs[friction] = simulate(s, plant="mujoco", controller=OpenLoopGait(s, omega=omega),
                                  duration=duration)
    return ref, runs


def run_gait_command(out: Path, config: Path, *flags: str) -> dict:
    """``snake-mj gait CONFIG FLAGS --out OUT --quiet``: asserts exit code 0 and returns
    gait.json."""
    from snake_mj.cli import main

    assert main(["gait", str(config), *flags, "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "gait.json").read_text())


# -- signals --------------------------------------------------------------------------------------


def window_mean(rec: RunRecord, name: str, seconds: float, robot: int = 0) -> float:
    """Mean of signal ``name`` of one robot over the last ``seconds`` [s] of the run."""
    return float(rec[name][rec.t >= rec.t[-1] - seconds, robot].mean())


# -- closed-loop convergence ----------------------------------------------------------------------


def assert_single_robot_converges(rec: RunRecord, *, heading: float, speed: float,
                                  py: tuple[float, float], joint_err: float) -> None:
    """One robot in closed loop (viscous friction): the run completed; heading error |θ - θ_ref|
    [rad] and speed error |v_t - v_t,ref| [m/s] of the last-2 s means below ``heading``,
    ``speed``; the last-1 s mean of p_y [m] inside the open interval ``py``; |joint error| after
    5 s below ``joint_err`` x the gait amplitude."""
    assert rec.meta["completed"]
    assert abs(window_mean(rec, "theta", 2.0) - window_mean(rec, "theta_ref", 2.0)) < heading
    assert abs(window_mean(rec, "vt", 2.0) - window_mean(rec, "vt_ref", 2.0)) < speed
    assert py[0] < window_mean(rec, "py", 1.0) < py[1]
    amplitude = rec.scenario.gait.amplitude
    assert np.abs(rec["joint_err"][rec.t >= 5.0]).max() < joint_err * amplitude


def assert_single_robot_moves_on_coulomb(rec: RunRecord, *, speed_ratio: float,
                                         py: tuple[float, float]) -> None:
    """One robot on Coulomb contacts: the run completed; the last-3 s means satisfy
    |v_t / v_t,ref - 1| < ``speed_ratio``; the last-1 s mean of p_y [m] inside ``py``."""
    assert rec.meta["completed"]
    assert abs(window_mean(rec, "vt", 3.0) / window_mean(rec, "vt_ref", 3.0) - 1.0) < speed_ratio
    assert py[0] < window_mean(rec, "py", 1.0) < py[1]


def assert_formation_reached(rec: RunRecord, *, sync_err: float, vt: float,
                             cross_track_mean: float, cross_track_final: float,
                             joint_err: float) -> None:
    """Every robot of a formation run (compute_metrics): the run completed; |final sync error|
    < ``sync_err`` [m]; |last-10 s mean v_t - v_d| < ``vt`` [m/s]; |last-10 s mean cross-track
    error| < ``cross_track_mean`` [m]; |final cross-track error| < ``cross_track_final`` [m];
    max |joint error| after 5 s < ``joint_err`` x the gait amplitude."""
    m = compute_metrics(rec)
    assert m["completed"]
    v_d, amplitude = rec.scenario.formation.v_d, rec.scenario.gait.amplitude
    for r in m["robots"]:
        assert abs(r["final"]["sync_err"]) < sync_err
        assert abs(r["mean_last_10s"]["vt"] - v_d) < vt
        assert abs(r["mean_last_10s"]["cross_track"]) < cross_track_mean
        assert abs(r["final"]["cross_track"]) < cross_track_final
        assert r["max_abs"]["joint_err_after_5s"] < joint_err * amplitude


def decode_video(path) -> tuple[dict, np.ndarray]:
    """(metadata {"fps" [1/s], "size" (W, H) [px], "n_frames"}, frames (T, H, W, 3) uint8) of
    an MP4, read by ``mediapy.read_video`` with the encoder's ffmpeg
    (:func:`snake_mj.presentation.notebook.use_project_ffmpeg`)."""
    import mediapy

    from snake_mj.presentation.notebook import use_project_ffmpeg
    use_project_ffmpeg()
    video = mediapy.read_video(path)
    m = video.metadata
    return {"fps": m.fps, "size": (m.shape[1], m.shape[0]), "n_frames": m.num_images}, \
        np.asarray(video)



# -- rows committed on another machine ------------------------------------------------------------

CROSS_MACHINE_RTOL = 1e-5
"""Relative tolerance for a metric re-run here against a row committed on another machine.
MuJoCo and libm round differently across CPUs: between the committed envelope and fault
sweeps (an Intel Xeon) and their re-runs on an AMD EPYC, the largest relative difference of a
completed run's metric was 5.0e-7 (a final sample of λ̇ on MuJoCo), most are below 1e-8; this
bound leaves a factor of 20. Points at a stability limit amplify rounding without bound and
are not compared (docs/cross_machine.md, measured by ``experiments/platform_spread.py``)."""
CROSS_MACHINE_ATOL = 1e-12
"""Absolute floor [SI units] for metrics that are zero up to rounding (the mean φ_o of the
robot on y = 0 is 2e-18 on one machine and -6e-19 on the other)."""


def committed_row_differences(row: dict, old: dict, *, skip, period_s: float) -> list[str]:
    """Where a sweep row re-run on this machine differs from the committed row ``old`` by more
    than machines differ: status and failure signal exactly; a failure time by at most one
    control period ``period_s`` [s]; the numbers of a completed run to CROSS_MACHINE_RTOL /
    CROSS_MACHINE_ATOL. A failed run's numbers are not compared: a diverging trajectory
    amplifies rounding without bound (measured: a simplified run that diverged at the same
    34.5 s on both machines ended with sync errors of -9e170 and +1.5e171). Same-machine
    determinism is tested bit for bit elsewhere (test_sweep_engine)."""
    import math
    import re

    diffs = []
    for k in ("status", "failure_signal", "completed"):
        if row.get(k) != old.get(k):
            diffs.append(f"{k}: {old.get(k)!r} -> {row.get(k)!r}")
    t_new, t_old = row.get("failure_time_s"), old.get("failure_time_s")
    if (t_new is None) != (t_old is None) or (
            t_new is not None and abs(t_new - t_old) > period_s * (1 + 1e-9)):
        diffs.append(f"failure_time_s: {t_old} -> {t_new} (more than one period, {period_s} s)")
    if diffs:
        return diffs
    numbers = row["status"] == "completed"
    number = re.compile(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?")
    for k, v in row.items():
        o = old.get(k)
        if k in skip or k in ("status", "failure_signal", "completed", "failure_time_s"):
            continue
        if k not in old:   # a column added after the table was committed (outcome, ...)
            continue
        if isinstance(v, float) and isinstance(o, float):
            if numbers and not (math.isclose(v, o, rel_tol=CROSS_MACHINE_RTOL,
                                             abs_tol=CROSS_MACHINE_ATOL)
                                or (math.isnan(v) and math.isnan(o))):
                diffs.append(f"{k}: {o!r} -> {v!r}")
        elif isinstance(v, str) and isinstance(o, str) and k == "failure":
            if number.sub("#", v) != number.sub("#", o):   # its time is checked above
                diffs.append(f"{k}: {o!r} -> {v!r}")
        elif v != o:
            diffs.append(f"{k}: {o!r} -> {v!r}")
    return diffs


ROUNDING = 1e-15
"""Relative size of the differences two kernel branches may leave in the same numbers."""


def assert_equal_to_rounding(actual, desired, err_msg: str = "") -> None:
    """``actual`` equals ``desired`` to :data:`ROUNDING` of each signal's size (its largest
    magnitude over time, per column), not bit for bit: the healthy settings of a fault run
    through another kernel branch (a faulted period, per-link coefficients, a lockable scene)
    than the fault-free run, and two branches may round differently (the compiler may
    reassociate or fuse each one's arithmetic its own way)."""
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    assert actual.shape == desired.shape, f"{err_msg}: shape {actual.shape} != {desired.shape}"
    scale = np.abs(desired).max(axis=0) if desired.size and desired.ndim else np.abs(desired)
    diff = np.abs(actual - desired)
    bad = ~(diff <= ROUNDING * (scale + np.abs(desired)))
    bad &= ~(np.isnan(actual) & np.isnan(desired))
    if bad.any():
        worst = tuple(int(i) for i in np.unravel_index(np.argmax(np.where(bad, diff, -1.0)), diff.shape))
        raise AssertionError(f"{err_msg}: {int(bad.sum())} of {diff.size} values differ by more "
                             f"than {ROUNDING:g} of the signal's size; at {worst}: "
                             f"{actual[worst]!r} != {desired[worst]!r}")
