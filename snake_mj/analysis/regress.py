"""Regression harness: tracking-error baselines that CI enforces.

A regression *case* is an ordinary scenario TOML with one extra table::

    [regression]
    plant = "mujoco"          # or "simplified"

The baseline file (JSON) holds, for every case, every metric of the metrics.json contract
(flattened as in :func:`snake_mj.analysis.compare.flatten`) with its tolerance, how that tolerance was
measured, whether the metric is gated, and the package versions it was made with.
:func:`check` runs the cases and compares; :func:`check_tolerances` re-measures the
tolerances and compares them with the committed ones.

Tolerances are measured, not chosen (docs/regression.md): when a baseline is
written, each case also runs

* with the integration step halved (MuJoCo's physics step, or two RK4 steps per control period
  on the simplified plant; the control period, part of the controller, unchanged):
  ``abs_tol`` is twice the change this makes (what a change of step size or integrator
  details may move), at least 1e-9;
* with the initial tangential velocity perturbed by one part in 10¹⁰: ``rel_tol`` is twice the
  relative change this makes (how far round-off differences between platforms, BLAS or compilers
  can be amplified by the closed loop), at least 1e-6.

A metric moves when ``|now - baseline| > abs_tol + rel_tol·|baseline|``. The gate is a
ratchet: a move in either direction fails. An error metric (``rms_last_10s``, ``max_abs``,
errors' final and mean values, compared in magnitude) that grew is REGRESSED; one that shrank is
IMPROVED, which also fails until ``--update`` accepts it (an error metric that drops for no
reason is a broken metric as often as a better controller); any other metric that moved is
CHANGED. ``lenient=True`` (``--lenient``) lets improvements pass, for local use.

A metric whose tolerance exceeds half its magnitude (and the round-off floor) constrains
nothing: typically the final sample of a signal that swings with the gait. Such metrics are
recorded but not gated (``"gated": false`` with the reason); the windowed statistics
(``mean_last_10s``, ``rms_last_10s``) are what holds those signals.
"""

from __future__ import annotations

import json
import logging
import math
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.analysis.metrics import compute_metrics, flatten

log = logging.getLogger(__name__)

ERROR_KEYS = ("cross_track", "pt_err", "sync_err", "joint_err", "heading_err", "vt_err",
              "joint_err_after_5s", "max_abs_sync_err_final")
"""Metric names whose magnitude is an error: lower is better."""

REL_FLOOR = 1e-6
ABS_FLOOR = 1e-9
PERTURBATION = 1e-10
TOL_FACTOR = 2.0
"""Tolerance = TOL_FACTOR x the measured change (both tolerances)."""
GATE_FRACTION = 0.5
"""A metric whose tolerance exceeds GATE_FRACTION x |value| (and REL_FLOOR) is not gated."""
DRIFT_FACTOR = 1.25
"""check_tolerances fails when a committed tolerance differs from the re-measured one by more
than this factor either way (wider: the gate lets regressions through; narrower: it flakes)."""
SHARE_FLOOR = 0.01
"""--check-tolerances compares abs_tol and rel_tol only where they make at least this share of
the metric's tolerance (committed or re-measured): the other part gates nothing, and for a
value at round-off (1e-18) its relative change is noise."""
TOLERANCE_RULE = {
    "abs_tol": f"{TOL_FACTOR:g} x |metric(integration step halved: mujoco.timestep / 2, or "
               f"simulation.substeps x 2 on the simplified plant) - metric|, at least {ABS_FLOOR:g}",
    "rel_tol": f"{TOL_FACTOR:g} x |metric(vt0 perturbed by {PERTURBATION:g}) - metric| / |metric|, "
               f"at least {REL_FLOOR:g}",
    "gated": f"not when abs_tol + rel_tol |value| > {GATE_FRACTION:g} |value| and > {REL_FLOOR:g}",
}


@dataclass(frozen=True)
class Case:
    """One regression scenario."""

    name: str
    path: Path
    plant: str
    scenario: cfg.Scenario


def load_case(path: str | Path) -> Case:
    """Read a regression case: a scenario TOML plus a ``[regression]`` table."""
    path = Path(path)
    data = cfg.read_toml(path, "regression scenario")
    reg = data.pop("regression", None)
    if not isinstance(reg, dict):
        raise cfg.ConfigError(f"{path}: regression: missing [regression] table with plant = ...")
    unknown = sorted(set(reg) - {"plant"})
    if unknown:
        raise cfg.ConfigError(f"{path}: regression.{unknown[0]}: unknown key (allowed keys: plant)")
    plant = reg.get("plant")
    if plant not in ("simplified", "mujoco"):
        raise cfg.ConfigError(f"{path}: regression.plant = {plant!r}: allowed values are "
                              "'simplified', 'mujoco'")
    data.setdefault("name", path.stem)
    try:
        sc = cfg.from_dict(data)
    except cfg.ConfigError as exc:
        raise cfg.ConfigError(f"{path}: {exc}") from None
    return Case(sc.name, path, plant, sc)


def load_cases(directory: str | Path, only: str | None = None) -> list[Case]:
    directory = Path(directory)
    if not directory.is_dir():
        raise cfg.ConfigError(f"--scenarios {directory}: not a directory")
    cases = [load_case(p) for p in sorted(directory.glob("*.toml"))]
    if only is not None:
        names = [c.name for c in cases]
        cases = [c for c in cases if c.name == only]
        if not cases:
            raise cfg.ConfigError(f"--only {only!r}: no such scenario (have: {', '.join(names)})")
    if not cases:
        raise cfg.ConfigError(f"--scenarios {directory}: no *.toml regression scenarios")
    return cases


def run_metrics(case: Case, scenario: cfg.Scenario | None = None) -> dict[str, float | None]:
    """Run a case (or a variant of its scenario) and return its flattened metrics (a failed
    run's too: its metrics say so); an interrupt of the run propagates."""
    from snake_mj.simulation.runner import RunFailed, simulate

    sc = scenario or case.scenario
    try:
        record = simulate(sc, plant=case.plant)
    except RunFailed as exc:
        if exc.interrupt is not None:   # the user's, not the case's: no result to compare
            raise exc.interrupt from None
        record = exc.record
    m = compute_metrics(record)
    flat = flatten(m)
    flat["completed"] = 1.0 if m["completed"] else 0.0
    return flat


def _variants(case: Case) -> tuple[cfg.Scenario, cfg.Scenario]:
    sc = case.scenario
    fine = sc.replace(**({"mujoco.timestep": sc.mujoco.timestep / 2} if case.plant == "mujoco"
                         else {"simulation.substeps": 2 * sc.simulation.substeps}))
    robots = [cfg.to_dict(rb) for rb in sc.formation.robots]
    for rb in robots:
        rb["vt0"] = rb["vt0"] * (1.0 + PERTURBATION) + PERTURBATION
    perturbed = sc.replace(**{"formation.robots": robots})
    return fine, perturbed


def measure_case(case: Case) -> dict[str, dict[str, Any]]:
    """Run a case three times (nominal, half step, perturbed): every metric with its measured
    tolerances and gate (see the module docstring)."""
    nominal = run_metrics(case)
    fine_sc, pert_sc = _variants(case)
    fine, pert = run_metrics(case, fine_sc), run_metrics(case, pert_sc)
    metrics = {}
    for key, value in nominal.items():
        if value is None:
            metrics[key] = {"value": None, "abs_tol": 0.0, "rel_tol": 0.0, "gated": True,
                            "measured": {}}
            continue
        d_step = abs(fine[key] - value) if fine.get(key) is not None else 0.0
        d_pert = abs(pert[key] - value) / abs(value) if (pert.get(key) is not None and value) else 0.0
        ref = {"value": value, "abs_tol": max(TOL_FACTOR * d_step, ABS_FLOOR),
               "rel_tol": max(TOL_FACTOR * d_pert, REL_FLOOR),
               "measured": {"half_step_change": d_step, "perturbed_rel_change": d_pert}}
        tol = _tolerance(ref)
        ref["gated"] = not (tol > GATE_FRACTION * abs(value) and tol > REL_FLOOR)
        if not ref["gated"]:
            cause = (f"halving the integration step moves it by {d_step:.3g}"
                     if TOL_FACTOR * d_step >= TOL_FACTOR * d_pert * abs(value)
                     else f"a {PERTURBATION:g} perturbation of vt0 moves it by {d_pert:.3g} relative")
            ref["why_not_gated"] = f"tolerance {tol:.3g} > {GATE_FRACTION:g} x |{value:.3g}|: {cause}"
        metrics[key] = ref
    return metrics


def make_baseline(cases: list[Case], progress=None) -> dict[str, Any]:
    """The baseline of ``cases``: :func:`measure_case` for each, with the tolerance rule and
    the versions it was made with. ``progress(text)`` is told each case (default: logged)."""
    progress = progress or log.info
    out: dict[str, Any] = {"versions": versions(), "tolerance_rule": TOLERANCE_RULE, "cases": {}}
    for case in cases:
        progress(f"baseline {case.name} ({case.plant}): nominal, half step, perturbed")
        out["cases"][case.name] = {"plant": case.plant, "scenario": str(case.path.name),
                                   "metrics": measure_case(case)}
    return out


def _tolerance(ref: dict[str, Any]) -> float:
    return ref["abs_tol"] + ref["rel_tol"] * (abs(ref["value"]) if ref["value"] is not None else 0.0)


def versions() -> dict[str, str]:
    import numpy
    v = {"python": platform.python_version(), "numpy": numpy.__version__,
         "machine": platform.machine()}
    try:
        import mujoco
        v["mujoco"] = mujoco.__version__
    except ImportError:  # pragma: no cover
        pass
    from importlib.metadata import PackageNotFoundError, version
    try:
        v["snake_mj"] = version("snake_mj")
    except PackageNotFoundError:  # pragma: no cover
        v["snake_mj"] = "unknown"
    return v


@dataclass(frozen=True)
class Row:
    case: str
    metric: str
    baseline: float | None
    now: float | None
    tolerance: float
    verdict: str
    """"ok", "not gated", "REGRESSED", "IMPROVED", "CHANGED", "NEW", "MISSING", or
    "improved" (an improvement let through by the lenient mode)."""

    @property
    def failed(self) -> bool:
        return self.verdict in ("REGRESSED", "IMPROVED", "CHANGED", "MISSING")

    @property
    def change(self) -> float | None:
        if self.baseline is None or self.now is None:
            return None
        return self.now - self.baseline


def compare_case(name: str, baseline: dict[str, Any], now: dict[str, float | None], *,
                 lenient: bool = False) -> list[Row]:
    """One Row per baseline metric of case ``name`` (see the module docstring for verdicts)."""
    rows = []
    for key, ref in baseline["metrics"].items():
        b = ref["value"]
        n = now.get(key)
        tol = _tolerance(ref)
        if b is None and n is None:
            verdict = "ok"
        elif n is None or (isinstance(n, float) and not math.isfinite(n)):
            verdict = "MISSING"
        elif b is None:
            verdict = "NEW"
        elif not ref.get("gated", True):
            verdict = "not gated"
        elif key.rsplit(".", 1)[-1] in ERROR_KEYS:
            diff = abs(n) - abs(b)
            if diff > tol:
                verdict = "REGRESSED"
            elif diff < -tol or abs(n - b) > tol:  # smaller, or the sign flipped
                verdict = "improved" if lenient and diff < -tol else (
                    "IMPROVED" if diff < -tol else "CHANGED")
            else:
                verdict = "ok"
        else:
            verdict = "CHANGED" if abs(n - b) > tol else "ok"
        rows.append(Row(name, key, b, n, tol, verdict))
    return rows


def check(cases: list[Case], baseline: dict[str, Any], *, lenient: bool = False) -> list[Row]:
    """Run the cases and compare them with the baseline; a case absent from it fails."""
    rows: list[Row] = []
    for case in cases:
        ref = baseline["cases"].get(case.name)
        if ref is None:
            rows.append(Row(case.name, "(case)", None, None, 0.0, "MISSING"))
            continue
        rows.extend(compare_case(case.name, ref, run_metrics(case), lenient=lenient))
    return rows


def failure_message(rows: list[Row]) -> str:
    """One line per failed metric: case:metric and what to do."""
    hint = {"REGRESSED": "worse than the baseline",
            "IMPROVED": "better than the baseline: if that is intended, run --update to accept",
            "CHANGED": "moved beyond tolerance", "MISSING": "no longer produced"}
    return "\n".join(f"{r.case}:{r.metric} {r.verdict.lower()} ({hint[r.verdict]})"
                     for r in rows if r.failed)


@dataclass(frozen=True)
class ToleranceRow:
    case: str
    metric: str
    kind: str              # "abs_tol" or "rel_tol"
    committed: float
    measured: float

    @property
    def ratio(self) -> float:
        return self.committed / self.measured if self.measured > 0 else math.inf

    @property
    def failed(self) -> bool:
        return not (1.0 / DRIFT_FACTOR <= self.ratio <= DRIFT_FACTOR)


def check_tolerances(cases: list[Case], baseline: dict[str, Any]) -> list[ToleranceRow]:
    """Re-measure the tolerances of ``cases`` and compare each with the committed one."""
    rows = []
    for case in cases:
        committed = baseline["cases"].get(case.name, {"metrics": {}})["metrics"]
        for key, ref in measure_case(case).items():
            old = committed.get(key)
            if ref["value"] is None or old is None or old["value"] is None:
                continue
            for kind in ("abs_tol", "rel_tol"):
                if _share(old, kind) < SHARE_FLOOR and _share(ref, kind) < SHARE_FLOOR:
                    continue   # this part gates nothing (e.g. rel_tol of a value at round-off)
                rows.append(ToleranceRow(case.name, key, kind, old[kind], ref[kind]))
    return rows


def _share(ref: dict[str, Any], kind: str) -> float:
    """The fraction of a metric's tolerance ``abs_tol + rel_tol |value|`` that ``kind`` makes."""
    part = ref[kind] * (abs(ref["value"]) if kind == "rel_tol" else 1.0)
    total = _tolerance(ref)
    return part / total if total > 0 else 0.0


def tolerance_table(rows: list[ToleranceRow]) -> str:
    failed = [r for r in rows if r.failed]
    lines = [f"{'scenario':24s} {'metric':42s} {'kind':8s} {'committed':>11s} {'measured':>11s} ratio"]
    lines += [f"{r.case:24s} {r.metric:42s} {r.kind:8s} {r.committed:11.4g} {r.measured:11.4g} "
              f"{r.ratio:.3g}" for r in failed]
    lines.append(f"{len(rows)} tolerances in {len({r.case for r in rows})} scenarios re-measured: "
                 f"{len(failed)} differ from the committed ones by more than {DRIFT_FACTOR:g}x")
    return "\n".join(lines)


def table(rows: list[Row], *, all_rows: bool = False) -> str:
    """Plain-text table: scenario, metric, baseline, now, change, tolerance, verdict.

    Only rows that are not "ok" are listed unless ``all_rows``; a count closes the table.
    """
    def f(v):
        return "—" if v is None else f"{v:+.6g}"

    shown = [r for r in rows if all_rows or r.verdict not in ("ok", "not gated")]
    head = ("scenario", "metric", "baseline", "now", "change", "tolerance", "verdict")
    body = [(r.case, r.metric, f(r.baseline), f(r.now), f(r.change), f"{r.tolerance:.3g}", r.verdict)
            for r in shown]
    widths = [max([len(h)] + [len(b[i]) for b in body]) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    n_fail = sum(r.failed for r in rows)
    n_cases = len({r.case for r in rows})
    lines.append(f"{len(rows)} metrics in {n_cases} scenarios: {n_fail} failed, "
                 f"{sum(r.verdict.lower() == 'improved' for r in rows)} improved, "
                 f"{sum(r.verdict == 'not gated' for r in rows)} not gated")
    return "\n".join(lines)


def load_baseline(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise cfg.ConfigError(f"--baseline {path}: not found (create it with --update)") from None
    except json.JSONDecodeError as exc:
        raise cfg.ConfigError(f"--baseline {path}: malformed JSON ({exc})") from None
    if not isinstance(data, dict) or "cases" not in data:
        raise cfg.ConfigError(f"--baseline {path}: not a snake_mj baseline (no 'cases')")
    return data


def diff_baselines(old: dict[str, Any] | None, new: dict[str, Any]) -> str:
    """What ``--update`` changed: one line per metric whose value or tolerance moved."""
    lines = []
    for name, case in new["cases"].items():
        prev = (old or {}).get("cases", {}).get(name, {"metrics": {}})["metrics"]
        for key, ref in case["metrics"].items():
            p = prev.get(key)
            if p is None:
                lines.append(f"+ {name} {key} = {ref['value']}")
            elif (p["value"] != ref["value"] or p["abs_tol"] != ref["abs_tol"]
                  or p["rel_tol"] != ref["rel_tol"] or p.get("gated", True) != ref["gated"]):
                gate = "" if p.get("gated", True) == ref["gated"] else (
                    ", now gated" if ref["gated"] else ", no longer gated")
                lines.append(f"~ {name} {key}: {p['value']} -> {ref['value']} "
                             f"(abs_tol {p['abs_tol']:.3g} -> {ref['abs_tol']:.3g}, "
                             f"rel_tol {p['rel_tol']:.3g} -> {ref['rel_tol']:.3g}{gate})")
    for name in (old or {}).get("cases", {}):
        if name not in new["cases"]:
            lines.append(f"- {name}")
    return "\n".join(lines) if lines else "(no change)"
