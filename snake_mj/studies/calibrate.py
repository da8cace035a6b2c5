"""The calibration study (``snake-mj calibrate``): identify the simplified model from the MuJoCo
snake around a scenario's operating point and write a scenario whose controller believes it.

:func:`calibration_design` builds open-loop experiments (:mod:`snake_mj.analysis.calibration`)
on one robot made from the scenario's (its ``[robot]``, gait, gains, ``[mujoco]``; one
robot on a straight start, as ``experiments/paper_single.toml``). The operating gait frequency
ω0 is the one at which the MuJoCo snake moves at the formation's v_d (one straight run at
:data:`PROBE_OMEGA`, v_t taken proportional to ω). The *fit* set spans frequency (0.6-1.4 ω0)
and joint offset (±φ_o, φ_o = 0.1 α) at the operating amplitude α; the *held-out* set is a
straight and a turning run at (α, ω0) that the fit never sees, and two runs at 0.7 α and
1.3 α that show how far the model's α² law carries (not part of the goal).

:func:`run_calibration` runs them on MuJoCo and fits the simplified model with
:func:`snake_mj.analysis.calibration.fit` on the runs after a burn-in (steady gaits): the
time scales c_t and λ1 are held at the scenario's ``[robot]`` values (the paper's), as the
data cannot separate them from c_n and λ2 (:data:`PRIOR_REASON`), so c_n and λ2 are fitted;
a direction of the fit still not identifiable holds one more parameter (reported). It
predicts the held-out runs with the paper's and the calibrated parameters (steady v_t and
turning rate v_θ: means over the last whole gait periods in the last half), fits the
heading sway to the same runs (:mod:`snake_mj.analysis.sway`), checks the closed loop
(:mod:`snake_mj.studies.calibrate_closed_loop`) and writes, through :class:`~snake_mj.core.output_dir.OutputDir`,
``calibrated.toml`` (the input scenario with ``[model]`` set to the fit, ``[robot]``
unchanged), ``calibration.json``, ``calibration.md`` and ``figures/calibration_heldout.png``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snake_mj.analysis import calibration as cal
from snake_mj.analysis import sway as sw
from snake_mj.core import config as cfg
from snake_mj.core.output_dir import MANIFEST, OutputDir, write_json, write_text
from snake_mj.presentation.figures.calibration import plot_heldout
from snake_mj.studies.calibrate_closed_loop import MIN_DURATION_S, closed_loop_check
from snake_mj.studies.calibrate_report import LABELS, markdown

log = logging.getLogger(__name__)

PLANT = "mujoco"
DURATION_S = 24.0
"""Simulated time of one experiment [s] (default)."""
BURN_IN_S = 10.0
"""Start-up skipped before the block means of the fit [s] (a quarter of the run for runs
shorter than 24 s): five of the paper model's slowest time constant (1/λ1 = 2 s), so the fit sees
steady gaits (the start-up is not the model's: :data:`PRIOR_REASON`)."""
PROBE_OMEGA = 10.0
"""Gait frequency [rad/s] of the run that locates the operating frequency ω0."""
PROBE_MIN_S = 4.0
"""The probe runs at least this long [s], whatever the experiments' duration: a shorter run
is not steady yet, and ω0 (with the shortest duration the design allows) would move with it."""
PHI_FRACTION = 0.1
"""φ_o of the turning runs as a fraction of the amplitude α."""
FIT_POINTS = ((1.0, 0.6, 0.0), (1.0, 0.8, 0.0), (1.0, 1.2, 0.0), (1.0, 1.4, 0.0),
              (1.0, 1.0, 1.0), (1.0, 0.6, -1.0), (1.0, 1.4, 1.0), (1.0, 1.0, 0.5))
"""(α / α0, ω / ω0, φ_o / (0.1 α0)) of the fit experiments."""
HELD_OUT_POINTS = ((1.0, 1.0, 0.0), (1.0, 1.0, -0.75), (0.7, 1.0, 0.0), (1.3, 1.0, 0.5))
"""The same for the held-out experiments; those at α0 are the goal's."""
THRESHOLD = 1e-2
"""σ/σ_max below which a direction counts as not identifiable (passed to the fitter). Ten
times the fitter's default: on MuJoCo data a direction below 0.01 has a 95 % interval that
spans a factor of about 3 or more (c_t and c_n, λ1 and λ2 then correlate at ±1.000): the
data do not determine it in practice, and a controller should not believe a value chosen by
the noise and the model error."""
PRIOR_FIXED = ("c_t", "lambda1")
"""Held at the scenario's values in every calibration (:data:`PRIOR_REASON`)."""
PRIOR_REASON = (
    "the data cannot separate the time scales c_t and λ1 from c_n and λ2: the fit sees the "
    "runs after a {burn_in:g} s burn-in, where the model's steady speed depends on c_n/c_t and "
    "its steady turning rate on λ2/λ1 only, so c_t (the tangential time constant m/c_t) and "
    "λ1 (the heading one) are not determined; keeping the start-up instead does not determine "
    "them either (MuJoCo's start-up is not the model's first-order response: on "
    "experiments/paper_formation.toml with a 1 s burn-in and all four free, c_t and c_n "
    "correlate at +1.000, λ1 and λ2 at +1.000, and the 95 % intervals of c_t and λ1 span "
    "factors of about 9 and 25), and a fit along such a direction wanders until the model "
    "stiffens and diverges. So c_t and λ1 are held at the scenario's (paper) values and only "
    "the ratios c_n/c_t and λ2/λ1 are fitted")
FIX_ORDER = ("c_t", "lambda1", "c_n", "lambda2")
"""Which parameter of a direction the data cannot determine is held first: the time scales
(c_t sets the tangential time constant m/c_t, λ1 the heading one), which show only in
transients, before the ratios c_n/c_t and λ2/λ1 that set the steady speeds and turning rates."""
FIGURE = "figures/calibration_heldout.png"
FILES = ["calibrated.toml", "calibration.json", "calibration.md", FIGURE]


def single_robot(scenario: cfg.Scenario) -> cfg.Scenario:
    """One robot from ``scenario``'s (same robot, gait, gains, MuJoCo plant, control period),
    starting at the origin on a straight heading with the default v_t(0), every sample
    recorded."""
    robot = {"id": 1}
    return scenario.replace(**{"name": f"{scenario.name}-calibration", "formation.robots": [robot],
                               "formation.gamma": 1.0, "simulation.record_every": 1})


@dataclass(frozen=True)
class Design:
    """The experiments of a calibration: ``fit`` and ``held_out`` (those at the operating
    amplitude are ``goal``), around ``omega0`` [rad/s], ``phi_o`` [m] at amplitude ``alpha`` [m]."""

    alpha: float
    omega0: float
    phi_o: float
    probe_vt: float
    """Steady v_t [m/s] of the probe run at PROBE_OMEGA."""
    fit: tuple[cal.Experiment, ...]
    held_out: tuple[cal.Experiment, ...]

    def goal(self, e: cal.Experiment) -> bool:
        return math.isclose(e.amplitude, self.alpha)


def snap(omega: float, dt: float) -> float:
    """``omega`` [rad/s] moved to the nearest frequency whose period is a whole number of
    control periods ``dt`` [s] (block means and steady means then span whole periods)."""
    return 2 * math.pi / (dt * max(2, round(2 * math.pi / (omega * dt))))


def steady(record, e: cal.Experiment, name: str) -> float:
    """Mean of ``name`` over the last whole gait periods that fit in the run's last half
    (at least one): the gait's sway averages out."""
    x = np.asarray(record[name], dtype=float)
    n_w = cal.window(e)
    k = max(1, (len(x) // 2) // n_w)
    return float(np.mean(x[len(x) - k * n_w:]))


def default_burn_in(duration: float) -> float:
    """What the fit skips of a run of ``duration`` [s] by default: :data:`BURN_IN_S`, a quarter
    of runs shorter than 24 s."""
    return BURN_IN_S if duration >= 2.4 * BURN_IN_S else duration / 4


def shortest_duration(omega: float, dt: float, burn_in: float | None = None) -> float:
    """The shortest experiment duration [s] (whole control periods ``dt``) that leaves a whole
    gait period at ``omega`` [rad/s] after the burn-in (``burn_in`` [s], or None:
    :func:`default_burn_in` of that duration): what the fit's block means need."""
    period = 2 * math.pi / omega
    n_w = max(1, int(round(period / dt)))
    k = max(1, math.ceil(period / dt - 1e-9))
    while True:
        d = k * dt
        b = default_burn_in(d) if burn_in is None else burn_in
        if (k + 1 - math.ceil(b / dt - 1e-9)) // n_w >= 1:
            return d
        k += 1


def calibration_design(scenario: cfg.Scenario, *, duration: float = DURATION_S,
                       burn_in: float | None = None) -> Design:
    """The design around ``scenario``'s operating point (module docstring); runs the probe
    (for ``duration``, at least :data:`PROBE_MIN_S`). ``duration`` shorter than the slowest experiment
    needs (:func:`shortest_duration` with ``burn_in``) is a ConfigError naming --duration and
    the range this scenario allows (known once the probe has found ω0)."""
    base = single_robot(scenario)
    alpha = base.gait.amplitude
    if alpha <= 0:
        raise cfg.ConfigError(f"gait.amplitude = {alpha!r}: calibration needs a gait, allowed "
                              "range is (0, inf)")
    dt = base.simulation.dt
    omega = snap(PROBE_OMEGA, dt)
    probe = cal.Experiment(base, omega, 0.0, max(duration, PROBE_MIN_S))
    vt = steady(cal.run_experiment(probe, plant=PLANT), probe, "vt")
    if not vt > 0:
        raise cfg.ConfigError(f"{scenario.name}: the MuJoCo snake does not move forward on the "
                              f"gait (steady v_t = {vt:.3g} m/s at {PROBE_OMEGA:g} rad/s)")
    omega0 = snap(probe.omega * scenario.formation.v_d / vt, dt)
    slowest = min(snap(omega0 * w, dt) for _, w, _ in FIT_POINTS + HELD_OUT_POINTS)
    shortest = shortest_duration(slowest, dt, burn_in)
    if duration < shortest - 1e-9:
        high = cfg.field_range("simulation.duration").high
        raise cfg.ConfigError(
            f"--duration = {duration:g}: allowed range is [{shortest:g}, {high:g}] for "
            f"{scenario.name} (each experiment needs a whole gait period after the burn-in; the "
            f"slowest, at {slowest:.3g} rad/s, has a period of {2 * math.pi / slowest:.3g} s)")
    phi = PHI_FRACTION * alpha

    def make(points):
        return tuple(cal.Experiment(base.replace(**{"gait.amplitude": alpha * a}),
                                    snap(omega0 * w, dt), phi * p, duration) for a, w, p in points)

    return Design(alpha, omega0, phi, vt, make(FIT_POINTS), make(HELD_OUT_POINTS))


# --------------------------------------------------------------------------------------------


def fit_with_fixing(design: Design, records, *, burn_in: float) -> tuple[cal.CalibrationResult,
                                                                          list[dict]]:
    """Fit the parameters the data can separate; hold the others at the scenario's values.

    The time scales (:data:`PRIOR_FIXED`) are held from the start (:data:`PRIOR_REASON`).
    Then the rest is fitted, and while a direction of the fit's Jacobian is not identifiable,
    a parameter with weight >= 0.3 in it (the first in :data:`FIX_ORDER`) is held too and the
    fit repeated. Returns the last fit and one entry per fitting round."""
    base = design.fit[0].scenario.robot
    fixed = {n: float(getattr(base, n)) for n in PRIOR_FIXED}
    reasons = {n: PRIOR_REASON.format(burn_in=burn_in) for n in PRIOR_FIXED}
    rounds: list[dict] = []
    while True:
        res = cal.fit(design.fit, records, fixed=fixed, reasons=reasons, burn_in=burn_in,
                      threshold=THRESHOLD)
        weak = np.flatnonzero(~res.identifiable)
        rounds.append({"free": list(res.free), "singular_values": res.singular_values.tolist(),
                       "not_identifiable": res.not_identifiable()})
        if weak.size == 0 or len(res.free) == 1:
            return res, rounds
        i = int(weak[-1])                                  # the weakest direction
        w = dict(zip(res.free, np.abs(res.directions[i])))
        name = next(n for n in FIX_ORDER if w.get(n, 0.0) >= 0.3)
        rel = res.singular_values[i] / res.singular_values[0]
        fixed[name] = float(getattr(base, name))
        reasons[name] = (f"the data cannot separate it: at the fit the direction "
                         f"{res.combination(i)} of the scaled Jacobian has σ/σ_max = {rel:.2g} "
                         f"< {THRESHOLD:g}, so {name} is held at the scenario's (paper) value "
                         "and the combinations the data determine are fitted")


def _error(pred: float, meas: float) -> float | None:
    """(pred − meas) / meas [%]: negative when the model predicts less (in magnitude, for
    a turning rate of either sign) than was measured."""
    return None if meas == 0 else 100.0 * (pred - meas) / meas


def held_out_errors(design: Design, records, models: dict) -> list[dict[str, Any]]:
    """Per held-out experiment: measured steady v_t, v_θ and each model's prediction and
    error [%] (the v_θ error only for turning runs); block means for the figure too. Each
    model predicts the held-out runs in one simplified run
    (:func:`~snake_mj.analysis.calibration.simulate_experiments`)."""
    rows = []
    predictions = {name: cal.simulate_experiments(design.held_out, robot, (*cal.SIGNALS, "phi"))
                   for name, robot in models.items()}
    for j, (e, rec) in enumerate(zip(design.held_out, records)):
        meas = {s: steady(rec, e, s) for s in cal.SIGNALS}
        row: dict[str, Any] = {"label": e.label, "amplitude": e.amplitude, "omega": e.omega,
                               "phi_o": e.phi_o, "goal": design.goal(e), "turning": e.phi_o != 0,
                               "measured": meas, "models": {}}
        t, blocks = cal.block_means(rec, e, 0.0)
        row["blocks"] = {"t": t, "measured": blocks}
        n = min(len(rec.t), 2 * cal.window(e))   # the last two gait periods [samples]
        row["phi"] = {"t": np.asarray(rec.t[-n:]), "measured": rec.get("phi")[-n:, 0, 0]}
        for name in models:
            prec = predictions[name][j]
            row["phi"][name] = prec.get("phi")[-n:, 0, 0]
            pred = {s: steady(prec, e, s) for s in cal.SIGNALS}
            row["models"][name] = {
                "steady": pred, "vt_error_pct": _error(pred["vt"], meas["vt"]),
                "v_theta_error_pct": _error(pred["v_theta"], meas["v_theta"]) if e.phi_o else None}
            row["blocks"][name] = cal.block_means(prec, e, 0.0)[1]
        rows.append(row)
    return rows


@dataclass
class CalibrationStudy:
    """What :func:`run_calibration` found and wrote."""

    design: Design
    result: cal.CalibrationResult
    data: dict[str, Any]
    """``calibration.json``'s content."""
    calibrated: cfg.Scenario
    out: Path
    files: list[Path] = field(default_factory=list)

    def summary(self) -> list[str]:
        """Plain-text lines for the CLI: each parameter, paper and calibrated; each held-out
        run's errors; the files written."""
        data, lines = self.data, []
        for n in data["parameters"]:
            how = "fixed" if n in data["fixed"] else "fitted"
            lines.append(f"{n:8s} paper {data['paper'][n]:8.4g}  calibrated "
                         f"{data['estimate'][n]:8.4g}  ({how})")
        for h in data["held_out"]:
            errs = []
            for who in ("paper", "calibrated"):
                m = h["models"][who]
                e = f"v_t {_pct(m['vt_error_pct'])}"
                if h["turning"]:
                    e += f", v_θ {_pct(m['v_theta_error_pct'])}"
                errs.append(f"{who}: {e}")
            tag = "" if h["goal"] else " (other amplitude)"
            lines.append(f"held out {h['label']}{tag}: " + "; ".join(errs))
        sway = data["sway"]
        lines.append("heading sway " + ", ".join(
            f"{n} {sway['estimate'][n]:+.4g}" for n in sw.PARAMETERS)
            + f" rad/m (explains {100 * sway['explained']:.2f} % of the heading's detrended variance)")
        lines += closed_loop_lines(data["closed_loop"])
        lines.append(f"wrote {self.out}/ ({', '.join([*FILES, MANIFEST])})")
        return lines


def _pct(x) -> str:
    return "n/a" if x is None else f"{x:+.1f} %"


def closed_loop_lines(check) -> list[str]:
    """One line per model of the closed-loop check: its errors in mean λ̇ and v_t (worst robot)."""
    if not check:
        return []
    lines = []
    for name, label in LABELS.items():
        e = check["errors"][name]
        if e is None:
            lines.append(f"closed loop, {label}: a run failed (calibration.md)")
            continue
        worst = {k: max(e[k], key=abs) for k in ("lambda_dot_pct", "vt_pct")}
        lines.append(f"closed loop, {label}: mean λ̇ {_pct(worst['lambda_dot_pct'])}, v_t "
                     f"{worst['vt_pct']:+.2f} % against MuJoCo (worst robot, last "
                     f"{check['last_s']:g} s)")
    return lines


@dataclass(frozen=True)
class Identification:
    """The fit of one calibration, without its held-out runs and files (:func:`identify`)."""

    design: Design
    result: cal.CalibrationResult
    rounds: list[dict]
    burn_in: float
    """What the fit skipped of each run [s]."""
    measure_s: float
    """Wall time of the probe and the fit set's MuJoCo runs [s]."""
    fit_s: float
    """Wall time of the fit [s]."""
    sway: sw.SwayFit
    """The heading sway fitted to the same runs (snake_mj.analysis.sway): the simplified
    plant's, not the controller's (the paper's controller has no such term)."""

    def model(self) -> dict[str, float]:
        """The calibrated ``[model]``: every parameter of :data:`~snake_mj.analysis.calibration.PARAMETERS`."""
        return {n: float(self.result.estimate[n]) for n in cal.PARAMETERS}

    def plant_robot(self) -> dict[str, float]:
        """The calibrated simplified plant's ``[robot]`` values: :meth:`model` and the sway."""
        return {**self.model(), **self.sway.estimate}


def identify(scenario: cfg.Scenario, *, duration: float = DURATION_S,
             burn_in: float | None = None) -> Identification:
    """The design around ``scenario``'s operating point, its fit set run on MuJoCo and the
    model fitted to it (what :func:`run_calibration` writes, less the held-out runs): the
    calibrated ``[model]`` a sweep's calibrated variant gives its controller
    (snake_mj.studies.sweep.calibrated). Raises as :func:`run_calibration` does."""
    wall0 = time.perf_counter()
    design = calibration_design(scenario, duration=duration, burn_in=burn_in)
    if burn_in is None:
        burn_in = default_burn_in(duration)
    fit_records = [cal.run_experiment(e, plant=PLANT) for e in design.fit]
    measure_s = time.perf_counter() - wall0
    res, rounds = fit_with_fixing(design, fit_records, burn_in=burn_in)
    sway = sw.fit_sway(design.fit, fit_records, burn_in=burn_in)
    return Identification(design, res, rounds, burn_in, measure_s,
                          time.perf_counter() - wall0 - measure_s, sway)


def run_calibration(scenario: cfg.Scenario, *, out: str | Path, force: bool = False,
                    duration: float = DURATION_S, burn_in: float | None = None,
                    closed_loop_s: float | None = None) -> CalibrationStudy:
    """Run the calibration of ``scenario`` (module docstring) and write its files into
    ``out``. ``duration`` [s] is each experiment's simulated time; ``burn_in`` [s] (default
    :func:`default_burn_in`) what the fit skips; ``closed_loop_s`` [s] the closed-loop check's
    runs (:func:`~snake_mj.studies.calibrate_closed_loop.closed_loop_check`; default the
    scenario's ``simulation.duration``, 0: no check). Raises ConfigError for bad input (a user's
    file in ``out`` included) before anything runs (a ``duration`` too short for the design
    once the probe has run),
    :class:`~snake_mj.analysis.calibration.CalibrationFailed` when a run fails (nothing is
    written), and an interrupt as the KeyboardInterrupt it is (``out`` is left as it was,
    unless the files were already being moved into place: then they all are)."""
    rng = cfg.field_range("simulation.duration")
    if duration not in rng:
        raise cfg.ConfigError(f"--duration = {duration!r}: allowed range is {rng}")
    if burn_in is not None and not (math.isfinite(burn_in) and 0 <= burn_in < duration):
        raise cfg.ConfigError(f"burn_in = {burn_in!r}: allowed range is [0, duration)")
    if closed_loop_s is None:
        closed_loop_s = max(scenario.simulation.duration, MIN_DURATION_S)
    if closed_loop_s != 0 and not (closed_loop_s in rng and closed_loop_s >= MIN_DURATION_S):
        raise cfg.ConfigError(f"--closed-loop = {closed_loop_s!r}: allowed range is 0 (no "
                              f"closed-loop check) or [{MIN_DURATION_S:g}, {rng.high:g}] s")
    out_dir = OutputDir(Path(out), planned=FILES, force=force)
    wall0 = time.perf_counter()
    ident = identify(scenario, duration=duration, burn_in=burn_in)
    design, res, rounds, burn_in = ident.design, ident.result, ident.rounds, ident.burn_in
    t0 = time.perf_counter()
    held_records = [cal.run_experiment(e, plant=PLANT) for e in design.held_out]
    measure_s, fit_s = ident.measure_s + time.perf_counter() - t0, ident.fit_s
    paper = design.fit[0].scenario.robot
    models = {"paper": paper, "calibrated": res.robot(paper)}
    held = held_out_errors(design, held_records, models)
    calibrated = scenario.replace(model={n: res.estimate[n] for n in cal.PARAMETERS})
    data = _json(scenario, design, res, rounds, held, burn_in)
    data["sway"] = _finite(_sway_json(ident.sway, design, held_records, burn_in))
    data["simplified_robot"] = ident.plant_robot()
    if closed_loop_s:
        t0 = time.perf_counter()
        data["closed_loop"] = _finite(closed_loop_check(scenario, ident.model(), ident.sway.estimate,
                                                        duration=closed_loop_s))
        closed_s = time.perf_counter() - t0
    else:
        data["closed_loop"], closed_s = None, 0.0
    with out_dir as stage:
        write_text(stage / "calibrated.toml", _toml_header(scenario) + cfg.dumps_toml(calibrated))
        (stage / "figures").mkdir()
        plot_heldout(held, stage / FIGURE, title=f"{scenario.name}: held-out MuJoCo runs, "
                     "measured vs the simplified model (paper, calibrated)")
        data["timings"] = {"measure_s": measure_s, "fit_s": fit_s, "closed_loop_s": closed_s,
                           "total_s": time.perf_counter() - wall0}
        write_json(data, stage / "calibration.json")
        write_text(stage / "calibration.md", markdown(data))
        paths = out_dir.commit(FILES, completed=True)
    return CalibrationStudy(design, res, data, calibrated, out_dir.path, paths)


def _toml_header(scenario: cfg.Scenario) -> str:
    return (f"# {scenario.name} with [model] calibrated on the MuJoCo plant (snake-mj "
            "calibrate):\n"
            "# the controller believes [model]; the plants keep [robot].\n")


def _finite(x):
    """JSON-safe: NaN and inf as None, arrays as lists."""
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _experiment(e: cal.Experiment) -> dict:
    return {"label": e.label, "amplitude": e.amplitude, "omega": e.omega, "phi_o": e.phi_o,
            "duration": e.duration}


def _json(scenario, design: Design, res: cal.CalibrationResult, rounds, held, burn_in) -> dict:
    free = list(res.free)
    return _finite({
        "scenario": scenario.name, "plant": PLANT, "parameters": list(cal.PARAMETERS),
        "units": cal.UNITS,
        "design": {"alpha": design.alpha, "omega0": design.omega0, "phi_o": design.phi_o,
                   "probe_omega": PROBE_OMEGA, "probe_vt": design.probe_vt,
                   "v_d": scenario.formation.v_d, "burn_in_s": burn_in,
                   "fit": [_experiment(e) for e in design.fit],
                   "held_out": [_experiment(e) for e in design.held_out]},
        "paper": dict(res.start), "estimate": res.estimate, "free": free,
        "fixed": res.fixed, "fixed_reasons": res.fixed_reasons,
        "std_error": res.std_error, "interval95": {n: list(v) for n, v in res.interval95.items()},
        "determined": res.determined,
        "correlation": {"names": free, "matrix": res.correlation},
        "singular_values": res.singular_values,
        "directions": [{"weights": dict(zip(free, v.tolist())), "combination": res.combination(i),
                        "relative": float(res.singular_values[i] / res.singular_values[0]),
                        "identifiable": bool(res.identifiable[i])}
                       for i, v in enumerate(res.directions)],
        "condition_number": res.condition_number, "threshold": res.threshold,
        "rounds": [{k: v for k, v in r.items() if k != "wall_s"} for r in rounds],
        "residuals": [{"label": e.experiment.label, "rms_vt": e.rms["vt"],
                       "rms_v_theta": e.rms["v_theta"], "rms_scaled": e.rms_scaled}
                      for e in res.experiments],
        "cost": res.cost, "nfev": res.nfev, "success": res.success, "message": res.message,
        "held_out": [{k: v for k, v in row.items() if k not in ("blocks", "phi")} for row in held],
        "held_out_blocks": [_blocks(row) for row in held],
    })


def _sway_json(fit: sw.SwayFit, design: Design, held_records, burn_in: float) -> dict:
    return {"unit": sw.UNIT, "estimate": fit.estimate, "std_error": fit.std_error,
            "interval95": {n: list(v) for n, v in fit.interval95.items()},
            "explained": fit.explained, "rms_residual_rad": fit.rms_residual,
            "amplitude": fit.amplitude, "spread": fit.spread(), "conditioning": fit.conditioning,
            "identifiable": fit.identifiable, "per_experiment": fit.per_experiment,
            "held_out": sw.held_out(fit, design.held_out, held_records, burn_in=burn_in)}


def _blocks(row) -> dict:
    b = row["blocks"]
    return {"t": b["t"], **{who: {s: b[who][s][:, 0] for s in cal.SIGNALS}
                            for who in ("measured", "paper", "calibrated")},
            "phi1_last_two_periods": row["phi"]}


__all__ = ["Design", "CalibrationStudy", "calibration_design", "run_calibration",
           "single_robot"]
