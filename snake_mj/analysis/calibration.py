"""Identification of the simplified model (c_t, c_n, λ1, λ2) from open-loop experiments.

An :class:`Experiment` is a scenario run open loop by
:class:`~snake_mj.control.paper.OpenLoopGait`: gait amplitude α [m] (``scenario.gait.amplitude``),
frequency ω [rad/s] and constant joint offset φ_o [m]. :func:`run_experiment` measures one on
a plant (a :class:`~snake_mj.simulation.record.RunRecord`); :func:`simulate_experiments` runs
several on the simplified plant at once; :func:`default_design` builds a
small design around a scenario's operating point.

:func:`fit` fits θ = (c_t, c_n, λ1, λ2) by ``scipy.optimize.least_squares`` on *trajectories*:
each candidate θ is simulated on the simplified plant (the one implementation,
``simulate(..., plant="simplified")``) under the experiments' inputs, all experiments that can
share a run as the robots of one simulation (:func:`simulate_experiments`: the model's robots
are independent, so each robot's record is its own run's, bit for bit), and v_t(t), v_θ(t) are
compared as block means over one gait period (a rigid snake's velocities sway with the gait,
the model's far less; block means over a period remove the sway, and for white measurement
noise they are independent samples, which the interval formula assumes). Residuals are
divided by each signal's rms over the design (floored at :data:`SCALE_FLOOR`) and by the
square root of the experiment's number of blocks, so every experiment weighs alike. The fit
runs in log θ (positivity); parameters can be held fixed.

The :class:`CalibrationResult` carries the estimates, standard errors and 95 % intervals from
the Jacobian at the optimum and the residual variance (s² (JᵀJ)⁻¹ in log θ; intervals
exp(log θ ± 1.96 se) are positive), the correlation matrix, the singular values and right
singular vectors of the scaled Jacobian (a direction v with σ/σ_max below ``threshold`` is
*not identifiable*: the data do not determine Π θ_j^(v_j)), its condition number, the
residual rms per experiment and the block-mean trajectories (measured, fitted) for plots.
The intervals take the residuals as independent; a model error (systematic residuals, as on
MuJoCo) makes them optimistic. Everything is deterministic: the same data give the same fit.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from snake_mj.control.paper import OpenLoopGait
from snake_mj.core.config import ConfigError, RobotConfig, Scenario
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, simulate

PARAMETERS = ("c_t", "c_n", "lambda1", "lambda2")
"""The fitted parameters, in this order everywhere (RobotConfig's field names)."""
UNITS = {"c_t": "kg/s", "c_n": "kg/s", "lambda1": "1/s", "lambda2": "1/(m s)"}
SIGNALS = ("vt", "v_theta")
"""The compared signals: tangential velocity [m/s] and heading rate [rad/s]."""
SCALE_FLOOR = {"vt": 1e-3, "v_theta": 1e-3}
"""Smallest residual scale per signal [m/s], [rad/s] (a design without turning has v_θ ≈ 0)."""
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Experiment:
    """One open-loop identification run: ``scenario`` (its robots, initial state, gains and
    ``gait.amplitude`` α [m]) driven by the gait at ``omega`` [rad/s] with the constant joint
    offset ``phi_o`` [m] for ``duration`` [s] (a whole number of control periods)."""

    scenario: Scenario
    omega: float
    phi_o: float = 0.0
    duration: float = 15.0

    def __post_init__(self):
        for name, value, ok, rule in (
                ("omega", self.omega, self.omega > 0, "(0, inf)"),
                ("phi_o", self.phi_o, True, "a finite number"),
                ("duration", self.duration, self.duration > 0, "(0, inf)")):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                raise ConfigError(f"experiment {name} = {value!r}: allowed range is {rule}")
        periods = 2 * math.pi / self.omega / self.scenario.simulation.dt
        if periods < 2 or self.duration < 2 * math.pi / self.omega:
            raise ConfigError(f"experiment omega = {self.omega!r}: a gait period must span at "
                              "least 2 control periods and fit in the duration")

    @property
    def amplitude(self) -> float:
        """α [m]."""
        return self.scenario.gait.amplitude

    @property
    def label(self) -> str:
        return f"α={self.amplitude:g} m, ω={self.omega:g} rad/s, φ_o={self.phi_o:g} m"

    def with_robot(self, robot: RobotConfig) -> Scenario:
        """The experiment's scenario with ``robot`` and its duration (not re-validated: a
        candidate of the fit, c_n > c_t or not)."""
        sim = dataclasses.replace(self.scenario.simulation, duration=float(self.duration))
        return dataclasses.replace(self.scenario, robot=robot, simulation=sim)


class CalibrationFailed(RuntimeError):
    """An experiment's run failed (the plant or the model diverged): the calibration cannot
    go on. An interruption is not this: it propagates as the KeyboardInterrupt it is."""


def run_experiment(experiment: Experiment, *, plant="simplified",
                   robot: RobotConfig | None = None) -> RunRecord:
    """The record of ``experiment`` on ``plant`` (a name or a Plant), the plant built with
    ``robot`` (default: the scenario's). Raises :class:`CalibrationFailed` when the run
    fails, and the interrupt again when it was interrupted (Ctrl-C, a termination signal)."""
    sc = experiment.with_robot(robot or experiment.scenario.robot)
    try:
        return simulate(sc, plant=plant, link_poses=False,
                        controller=OpenLoopGait(sc, omega=experiment.omega, phi_o=experiment.phi_o))
    except RunFailed as exc:
        if exc.interrupt is not None:
            raise exc.interrupt from None
        name = plant if isinstance(plant, str) else getattr(plant, "name", "the plant")
        raise CalibrationFailed(f"the {name} run {experiment.label} failed: {exc}") from None


def _batch_key(experiment: Experiment) -> Scenario | None:
    """What experiments that share a simulation must have alike: the scenario at the
    experiment's duration but for its name, gait amplitude and robots (per robot in the shared
    run: α, the start) and its formation linkage (no coupling in open loop). None: the
    experiment runs alone (faults name robots of its own scenario)."""
    sc = experiment.with_robot(experiment.scenario.robot)
    if sc.faults:
        return None
    return dataclasses.replace(sc, name="", gait=dataclasses.replace(sc.gait, amplitude=0.0),
                               formation=dataclasses.replace(sc.formation, robots=(), gamma=1.0))


def batches(experiments: Sequence[Experiment]) -> list[list[int]]:
    """The experiments (indices, in order) that :func:`simulate_experiments` runs together:
    those with equal :func:`_batch_key` (the scenario, duration and control period included,
    but for name, α and the robots' starts); an experiment with faults runs alone."""
    groups: list[tuple[object, list[int]]] = []
    for i, e in enumerate(experiments):
        key = _batch_key(e)
        for k, members in groups:
            if key is not None and k == key:
                members.append(i)
                break
        else:
            groups.append((key, [i]))
    return [members for _, members in groups]


def _batch_scenario(group: Sequence[Experiment], robot: RobotConfig) -> Scenario:
    """One scenario whose robots are the experiments' robots, in order (renumbered; each
    keeps its start), with ``robot`` and the duration (not re-validated, as
    :meth:`Experiment.with_robot`)."""
    sc = group[0].with_robot(robot)
    if len(group) == 1:
        return sc
    robots = [rb for e in group for rb in e.scenario.formation.robots]
    robots = tuple(dataclasses.replace(rb, id=i + 1) for i, rb in enumerate(robots))
    return dataclasses.replace(sc, formation=dataclasses.replace(sc.formation, robots=robots,
                                                                 gamma=1.0))


def simulate_experiments(experiments: Sequence[Experiment], robot: RobotConfig,
                         signals: Sequence[str] = SIGNALS) -> list[RunRecord]:
    """Each experiment's record on the simplified plant built with ``robot``, holding only
    ``signals``: bit for bit those :func:`run_experiment` records (the state's and the gait's;
    not a signal between robots, such as ``sync_err``), from one run per group of
    :func:`batches`. A group's experiments are the robots of one simulation (independent on
    the simplified plant; :class:`OpenLoopGait` with each robot's ω, φ_o, α), each record its
    own robots' columns (its scenario :meth:`Experiment.with_robot`, the shared run's meta).
    Raises :class:`CalibrationFailed` naming the first experiment (in order) whose own run
    fails, as running them one by one would; an interrupt propagates as itself."""
    out: list[RunRecord] = [None] * len(experiments)  # type: ignore[list-item]
    for members in batches(experiments):
        group = [experiments[i] for i in members]
        sc = _batch_scenario(group, robot)
        per = [e.scenario.n_robots for e in group]
        gait = OpenLoopGait(sc, omega=np.repeat([e.omega for e in group], per),
                            phi_o=np.repeat([e.phi_o for e in group], per),
                            amplitude=np.repeat([e.amplitude for e in group], per))
        try:
            rec = simulate(sc, plant="simplified", link_poses=False, controller=gait)
        except RunFailed as exc:
            if exc.interrupt is not None:
                raise exc.interrupt from None
            for e in experiments:            # which one fails, as one by one (its message)
                run_experiment(e, plant="simplified", robot=robot)
            labels = "; ".join(e.label for e in group)
            raise CalibrationFailed(f"the simplified run of {labels} together failed: "
                                    f"{exc}") from None
        start = 0
        for i, e, n in zip(members, group, per):
            cols = {name: np.ascontiguousarray(rec[name][:, start:start + n]) for name in signals}
            out[i] = RunRecord(e.with_robot(robot), rec.plant, rec.t, cols, dict(rec.meta))
            start += n
    return out


def default_design(scenario: Scenario, *, omega: float = 10.0, phi_o: float | None = None,
                   duration: float = 15.0) -> list[Experiment]:
    """Six experiments around the operating point (α = ``scenario.gait.amplitude``, ``omega``
    [rad/s], ``phi_o`` [m], default 0.1 α): straight runs at (α, ω), (α, 0.6 ω), (0.7 α, ω),
    turning runs at (α, ω, φ_o), (α, 0.6 ω, −φ_o), (1.3 α, ω, φ_o/2)."""
    alpha = scenario.gait.amplitude
    phi = 0.1 * alpha if phi_o is None else phi_o

    def at(scale: float) -> Scenario:
        return scenario.replace(**{"gait.amplitude": alpha * scale})

    points = ((1.0, 1.0, 0.0), (1.0, 0.6, 0.0), (0.7, 1.0, 0.0),
              (1.0, 1.0, phi), (1.0, 0.6, -phi), (1.3, 1.0, 0.5 * phi))
    return [Experiment(at(a), omega * w, p, duration) for a, w, p in points]


# --------------------------------------------------------------------------------------------
# Block means and residuals
# --------------------------------------------------------------------------------------------


def window(experiment: Experiment) -> int:
    """Samples in one gait period (the block length) at the scenario's control period."""
    return max(1, int(round(2 * math.pi / experiment.omega / experiment.scenario.simulation.dt)))


def block_means(record: RunRecord, experiment: Experiment, burn_in: float
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(block-centre times (B,) [s], signal -> (B, R) means over consecutive gait periods
    after ``burn_in`` [s])."""
    every = record.scenario.simulation.record_every
    if every != 1:
        raise ConfigError(f"simulation.record_every = {every}: calibration needs every sample")
    n_w = window(experiment)
    i0 = int(math.ceil(burn_in / experiment.scenario.simulation.dt - 1e-9))
    n_b = (len(record.t) - i0) // n_w
    if n_b < 1:
        raise ConfigError(f"burn_in = {burn_in!r} s: no whole gait period of the experiment "
                          f"({experiment.label}, {experiment.duration:g} s) is left")
    stop = i0 + n_b * n_w
    t = record.t[i0:stop].reshape(n_b, n_w).mean(1)
    out = {}
    for name in SIGNALS:
        x = np.asarray(record[name], dtype=float)[i0:stop]
        out[name] = x.reshape(n_b, n_w, *x.shape[1:]).mean(1)
    return t, out


@dataclass(frozen=True)
class ExperimentFit:
    """Measured and fitted block means of one experiment, for plots and residuals."""

    experiment: Experiment
    t: np.ndarray
    """(B,) block-centre times [s]."""
    measured: dict[str, np.ndarray]
    """signal -> (B, R) measured block means (v_t [m/s], v_θ [rad/s])."""
    predicted: dict[str, np.ndarray]
    """signal -> (B, R) the fitted model's block means."""
    rms: dict[str, float]
    """signal -> rms of predicted - measured [m/s], [rad/s]."""
    rms_scaled: float
    """rms of the scaled residuals of both signals (1 = one typical signal size)."""


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationResult:
    """A fit of :data:`PARAMETERS`. Arrays over ``free`` are in its order; dicts are by name."""

    estimate: dict[str, float]
    """Every parameter's value: fitted, or held fixed."""
    start: dict[str, float]
    free: tuple[str, ...]
    fixed: dict[str, float]
    fixed_reasons: dict[str, str]
    std_error: dict[str, float]
    """Standard error of each free parameter (θ · se of log θ; inf where not determined)."""
    interval95: dict[str, tuple[float, float]]
    """exp(log θ ± 1.96 se(log θ)); (0, inf) where not determined."""
    correlation: np.ndarray
    """(F, F) correlation of the free log-parameters (NaN where not determined)."""
    singular_values: np.ndarray
    """(F,) of the scaled Jacobian d r / d log θ, descending."""
    directions: np.ndarray
    """(F, F) right singular vectors as rows: direction i is Σ_j directions[i, j] log θ_j."""
    identifiable: np.ndarray
    """(F,) bool: σ_i / σ_max >= threshold."""
    condition_number: float
    """σ_max / σ_min (inf when σ_min = 0)."""
    threshold: float
    determined: dict[str, bool]
    """Free parameter lies (within 1 %) in the span of the identifiable directions."""
    residual_variance: float
    """s² = Σ r² / (m − F) of the scaled residuals."""
    experiments: tuple[ExperimentFit, ...]
    cost: float
    nfev: int
    wall_s: float
    message: str
    success: bool

    def robot(self, base: RobotConfig) -> RobotConfig:
        """``base`` with the estimates."""
        return dataclasses.replace(base, **self.estimate)

    def combination(self, i: int) -> str:
        """Direction ``i`` as a power product, e.g. ``c_n^0.71 · c_t^-0.71``."""
        terms = [(n, w) for n, w in zip(self.free, self.directions[i]) if abs(w) >= 0.005]
        return " · ".join(f"{n}^{w:.2f}" for n, w in terms)

    def not_identifiable(self) -> list[str]:
        """The parameter combinations the data cannot determine."""
        return [self.combination(i) for i in np.flatnonzero(~self.identifiable)]

    def summary(self) -> list[str]:
        """Plain-text lines: estimates with intervals, fixed parameters and why, identifiable
        and not identifiable combinations, condition number, residuals per experiment."""
        lines = []
        for n in PARAMETERS:
            if n in self.fixed:
                why = self.fixed_reasons.get(n, "held by the caller")
                lines.append(f"{n} fixed at {self.fixed[n]:.6g} {UNITS[n]} because {why}")
            else:
                lo, hi = self.interval95[n]
                tag = "" if self.determined[n] else " (not identifiable from these data)"
                lines.append(f"{n} = {self.estimate[n]:.6g} {UNITS[n]} ± {self.std_error[n]:.3g}, "
                             f"95 % [{lo:.6g}, {hi:.6g}]{tag}")
        for i, s in enumerate(self.singular_values):
            rel = s / self.singular_values[0] if self.singular_values[0] > 0 else 0.0
            state = "identifiable" if self.identifiable[i] else "not identifiable"
            lines.append(f"direction {i + 1}: {self.combination(i)}  σ/σ_max = {rel:.3g}  {state}")
        lines.append(f"condition number {self.condition_number:.3g} (threshold {self.threshold:g})")
        for e in self.experiments:
            lines.append(f"{e.experiment.label}: rms v_t {e.rms['vt']:.3g} m/s, v_θ "
                         f"{e.rms['v_theta']:.3g} rad/s (scaled {e.rms_scaled:.3g})")
        return lines


# --------------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------------


class _Problem:
    """Residuals of log θ_free over the experiments (simulations on the simplified plant)."""

    def __init__(self, experiments, records, base, free, fixed, burn_in):
        self.experiments, self.base, self.free, self.fixed = experiments, base, free, fixed
        self.burn_in = burn_in
        self.measured = [block_means(r, e, burn_in) for e, r in zip(experiments, records)]
        self.scales = {}
        for name in SIGNALS:
            rms = math.sqrt(np.mean(np.concatenate([m[name].ravel() ** 2
                                                    for _, m in self.measured])))
            self.scales[name] = max(rms, SCALE_FLOOR[name])
        self.nfev = 0

    def robot(self, log_theta: np.ndarray) -> RobotConfig:
        values = dict(self.fixed)
        values.update({n: float(math.exp(v)) for n, v in zip(self.free, log_theta)})
        return dataclasses.replace(self.base, **values)

    def predict(self, log_theta: np.ndarray) -> list[dict[str, np.ndarray]]:
        robot = self.robot(log_theta)
        try:
            runs = simulate_experiments(self.experiments, robot)
        except CalibrationFailed as exc:
            raise CalibrationFailed(f"the model failed at c_t = {robot.c_t:.6g}, c_n = "
                                    f"{robot.c_n:.6g}, λ1 = {robot.lambda1:.6g}, λ2 = "
                                    f"{robot.lambda2:.6g}: {exc}") from None
        out = [block_means(rec, e, self.burn_in)[1] for e, rec in zip(self.experiments, runs)]
        self.nfev += 1
        return out

    def residuals_of(self, predicted) -> np.ndarray:
        parts = []
        for (_, meas), pred in zip(self.measured, predicted):
            n_b = len(next(iter(meas.values())))
            for name in SIGNALS:
                parts.append(((pred[name] - meas[name]) / self.scales[name]).ravel()
                             / math.sqrt(n_b))
        return np.concatenate(parts)

    def __call__(self, log_theta: np.ndarray) -> np.ndarray:
        return self.residuals_of(self.predict(log_theta))


def _central_jacobian(fun, x: np.ndarray, h: float) -> np.ndarray:
    cols = []
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = h
        cols.append((fun(x + d) - fun(x - d)) / (2 * h))
    return np.stack(cols, axis=1)


def fit(experiments: Sequence[Experiment], records: Sequence[RunRecord], *,
        start: RobotConfig | Mapping[str, float] | None = None,
        fixed: Mapping[str, float] | None = None, reasons: Mapping[str, str] | None = None,
        burn_in: float = 0.0, threshold: float = 1e-3, max_nfev: int = 200,
        jacobian_step: float = 1e-5) -> CalibrationResult:
    """Fit :data:`PARAMETERS` of the simplified model to ``records`` (one per experiment).

    Args:
      start: initial values (a RobotConfig or name -> value; default the first experiment's
        ``scenario.robot``, e.g. the paper's); its other fields (N, l, m) are the model's.
      fixed: name -> value held fixed (``reasons``: name -> why, for the report).
      burn_in: seconds skipped at the start of every experiment before the block means.
      threshold: σ/σ_max below which a Jacobian direction is reported not identifiable.
      jacobian_step: step in log θ of the central differences at the optimum.

    Raises :class:`CalibrationFailed` when a candidate's simulation fails; an interrupt
    (KeyboardInterrupt) propagates as itself.
    """
    wall0 = time.perf_counter()
    if len(experiments) != len(records) or not experiments:
        raise ConfigError(f"calibration: {len(experiments)} experiments and {len(records)} "
                          "records; give one record per experiment (at least one)")
    fixed = {n: float(v) for n, v in (fixed or {}).items()}
    unknown = sorted(set(fixed) - set(PARAMETERS))
    if unknown:
        raise ConfigError(f"calibration fixed {unknown[0]!r}: allowed names are "
                          f"{', '.join(PARAMETERS)}")
    for n, v in fixed.items():
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"calibration fixed {n} = {v!r}: allowed range is (0, inf)")
    free = tuple(n for n in PARAMETERS if n not in fixed)
    if not free:
        raise ConfigError("calibration fixed: every parameter is fixed; nothing to fit")
    base = experiments[0].scenario.robot
    if isinstance(start, RobotConfig):
        base = start
    elif start is not None:
        base = dataclasses.replace(base, **{n: float(v) for n, v in start.items()})
    base = dataclasses.replace(base, **fixed)
    start_values = {n: float(getattr(base, n)) for n in PARAMETERS}
    problem = _Problem(list(experiments), list(records), base, free, fixed, burn_in)
    x0 = np.log([start_values[n] for n in free])
    sol = least_squares(problem, x0, jac="2-point", diff_step=1e-7, method="trf",
                        x_scale=1.0, ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    x = sol.x
    predicted = problem.predict(x)
    r = problem.residuals_of(predicted)
    J = _central_jacobian(problem, x, jacobian_step)
    stats = _statistics(J, r, x, free, threshold)
    robot = problem.robot(x)
    fits = tuple(_experiment_fit(e, meas, pred, problem.scales)
                 for e, meas, pred in zip(experiments, problem.measured, predicted))
    return CalibrationResult(
        estimate={n: float(getattr(robot, n)) for n in PARAMETERS}, start=start_values,
        free=free, fixed=fixed, fixed_reasons=dict(reasons or {}), **stats,
        experiments=fits, cost=float(0.5 * r @ r), nfev=problem.nfev,
        wall_s=time.perf_counter() - wall0, message=str(sol.message), success=bool(sol.success))


def _statistics(J: np.ndarray, r: np.ndarray, x: np.ndarray, free: tuple[str, ...],
                threshold: float) -> dict:
    """Standard errors, intervals, correlation and the SVD of the scaled Jacobian J (m, F)."""
    m, f = J.shape
    s2 = float(r @ r) / max(m - f, 1)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    for i in range(f):                       # a sign convention: largest entry positive
        if vt[i, np.argmax(np.abs(vt[i]))] < 0:
            vt[i] = -vt[i]
    smax = sv[0] if sv.size else 0.0
    ident = sv >= threshold * smax if smax > 0 else np.zeros(f, bool)
    null = vt[~ident]
    # a free parameter is determined when its axis lies in the identifiable span
    determined = {n: bool(np.sum(null[:, j] ** 2) < 1e-4) for j, n in enumerate(free)}
    w = np.zeros(f)
    w[ident] = 1.0 / sv[ident] ** 2
    cov = s2 * (vt.T * w) @ vt               # in log θ, over the identifiable span
    se_log = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    std, interval = {}, {}
    for j, n in enumerate(free):
        theta = math.exp(x[j])
        if determined[n]:
            std[n] = theta * float(se_log[j])
            interval[n] = (math.exp(x[j] - Z95 * se_log[j]), math.exp(x[j] + Z95 * se_log[j]))
        else:
            std[n], interval[n] = math.inf, (0.0, math.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_log, se_log)
    mask = np.array([determined[n] for n in free])
    corr[~mask, :] = np.nan
    corr[:, ~mask] = np.nan
    cond = float(smax / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    return dict(std_error=std, interval95=interval, correlation=corr, singular_values=sv,
                directions=vt, identifiable=ident, condition_number=cond, threshold=threshold,
                determined=determined, residual_variance=s2)


def _experiment_fit(e: Experiment, measured, predicted, scales) -> ExperimentFit:
    t, meas = measured
    rms = {n: float(np.sqrt(np.mean((predicted[n] - meas[n]) ** 2))) for n in SIGNALS}
    scaled = math.sqrt(np.mean([np.mean(((predicted[n] - meas[n]) / scales[n]) ** 2)
                                for n in SIGNALS]))
    return ExperimentFit(e, t, meas, predicted, rms, scaled)
