"""Identification of the heading sway (``robot.sway_sin``, ``robot.sway_cos``) from open-loop runs.

The rigid snake's heading (its mean link angle) sways with the gait; the paper's model's does
not (its heading responds to ēᵀφ, which a whole-wave gait cancels). The sway is, to the
precision of the MuJoCo data, a fixed linear readout of the joint wave (docs/calibration.md):
θ(t) = θ_slow(t) + sway_sin f_sin(φ(t)) + sway_cos f_cos(φ(t)), with (f_sin, f_cos) the wave's
sine and cosine amplitudes (:func:`snake_mj.core.simplified_model.wave_features`), which is what
the simplified plant reports with those keys set.

:func:`fit_sway` estimates the two gains by linear least squares on every sample after the
burn-in of every experiment (each experiment's θ_slow an intercept and a slope of its own:
straight runs hold their heading, turning runs turn at a steady rate), with standard errors and
95 % intervals from the residual variance (the residuals are correlated in time, so these are
optimistic), the share of θ's detrended variance the sway explains, each experiment's own
estimate (how far one pair of gains carries over frequency, amplitude and offset) and the
conditioning of the two features (they are identifiable whenever the gait moves: α > 0).
Deterministic; knows nothing of plants beyond the records it reads.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from snake_mj.analysis.calibration import Z95
from snake_mj.core.simplified_model import gait_phases, wave_features

PARAMETERS = ("sway_sin", "sway_cos")
"""The fitted gains (RobotConfig's field names), rad/m."""
UNIT = "rad/m"
IDENTIFIABLE = 1e-2
"""σ_min/σ_max of the two (scaled) features below which the pair counts as not identifiable."""


def samples(record, experiment, burn_in: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot 1's (t (T,) [s], wave features (T, 2) [m], θ (T,) [rad]) after ``burn_in`` [s]."""
    sc = experiment.scenario
    t = np.asarray(record.t, dtype=float)
    keep = t >= burn_in - 1e-9
    F = wave_features(gait_phases(sc.robot.n_links - 1, sc.gait.phase_shift))
    phi = np.asarray(record["phi"], dtype=float)[keep, 0, :]
    theta = np.asarray(record["theta"], dtype=float)[keep, 0]
    return t[keep], phi @ F.T, theta


def _design(parts):
    """Stacked features and a per-experiment intercept and slope (centred time)."""
    n, rows = len(parts), sum(len(p[0]) for p in parts)
    X, y, at = np.zeros((rows, 2 + 2 * n)), np.zeros(rows), 0
    for j, (t, f, th) in enumerate(parts):
        s = slice(at, at + len(t))
        X[s, :2], X[s, 2 + 2 * j], X[s, 3 + 2 * j] = f, 1.0, t - t.mean()
        y[s], at = th, at + len(t)
    return X, y


@dataclass(frozen=True)
class SwayFit:
    """The heading sway fitted to a set of experiments (:func:`fit_sway`)."""

    estimate: dict[str, float]
    """{"sway_sin": .., "sway_cos": ..} [rad/m]."""
    std_error: dict[str, float]
    interval95: dict[str, tuple[float, float]]
    explained: float
    """Share of θ's variance about each experiment's intercept and slope that the sway explains."""
    rms_residual: float
    """[rad]."""
    per_experiment: list[dict]
    """Each experiment's own fit: label, sway_sin, sway_cos [rad/m], amplitude |k| [rad/m]."""
    conditioning: float
    """σ_min/σ_max of the two features scaled to unit rms."""

    @property
    def identifiable(self) -> bool:
        return self.conditioning >= IDENTIFIABLE

    @property
    def amplitude(self) -> float:
        """|k| = hypot(sway_sin, sway_cos) [rad/m]: θ sways ± |k| α for the gait (10)."""
        return math.hypot(*(self.estimate[n] for n in PARAMETERS))

    def spread(self) -> float:
        """Largest relative deviation of an experiment's own |k| from the joint fit's."""
        return max(abs(e["amplitude"] / self.amplitude - 1.0) for e in self.per_experiment)


def _lstsq(parts):
    X, y = _design(parts)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return X, y, coef


def fit_sway(experiments: Sequence, records: Sequence, *, burn_in: float) -> SwayFit:
    """The sway gains of ``experiments`` (open-loop runs, :mod:`.calibration`) from their
    ``records`` (robot 1's θ and φ after ``burn_in`` [s]): module docstring."""
    if len(experiments) != len(records) or not experiments:
        raise ValueError("fit_sway: one record per experiment, at least one")
    parts = [samples(r, e, burn_in) for e, r in zip(experiments, records)]
    X, y, coef = _lstsq(parts)
    resid = y - X @ coef
    dof = max(1, len(y) - X.shape[1])
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(X.T @ X)
    se = np.sqrt(np.clip(np.diag(cov)[:2], 0.0, None))
    detrended = y - X[:, 2:] @ coef[2:]                   # θ less each experiment's trend
    explained = 1.0 - float(resid @ resid) / max(float(detrended @ detrended), 1e-300)
    F = X[:, :2] / np.sqrt(np.mean(X[:, :2] ** 2, axis=0)).clip(1e-300)
    sv = np.linalg.svd(F, compute_uv=False)
    own = []
    for e, p in zip(experiments, parts):
        c = _lstsq([p])[2][:2]
        own.append({"label": e.label, "sway_sin": float(c[0]), "sway_cos": float(c[1]),
                    "amplitude": float(math.hypot(*c))})
    est = {n: float(coef[i]) for i, n in enumerate(PARAMETERS)}
    return SwayFit(est, {n: float(se[i]) for i, n in enumerate(PARAMETERS)},
                   {n: (est[n] - Z95 * se[i], est[n] + Z95 * se[i]) for i, n in enumerate(PARAMETERS)},
                   explained, math.sqrt(s2), own, float(sv[-1] / sv[0]))


def held_out(fit: SwayFit, experiments: Sequence, records: Sequence, *, burn_in: float) -> list[dict]:
    """Per held-out experiment: its own |k| and the share of its detrended heading variance the
    fitted sway explains (the fit never saw these runs)."""
    rows = []
    for e, r in zip(experiments, records):
        p = samples(r, e, burn_in)
        X, y, coef = _lstsq([p])
        d = y - X[:, 2:] @ coef[2:]
        pred = X[:, :2] @ np.array([fit.estimate[n] for n in PARAMETERS])
        rows.append({"label": e.label, "amplitude": float(math.hypot(*coef[:2])),
                     "amplitude_error_pct": 100.0 * (fit.amplitude / math.hypot(*coef[:2]) - 1.0),
                     "explained": 1.0 - float(np.sum((d - pred) ** 2)) / max(float(d @ d), 1e-300)})
    return rows


__all__ = ["PARAMETERS", "SwayFit", "fit_sway", "held_out", "samples"]
