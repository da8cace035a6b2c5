"""Regression harness: tracking-error baselines that CI enforces.

A regression *case* is an ordinary scenario TOML with one extra table::

    [regression]
    plant = "mujoco"          # or "simplified"

The baseline file (JSON) holds, for every case, every metric of the metrics.json contract
(flattened as in :func:`snake_mj.transfer.flatten`) with a tolerance, and the package versions
it was made with. :func:`check` runs the cases and compares.

Tolerances are measured, not chosen (see README "Regression baselines"): when a baseline is
written, each case also runs

* with the control period and the physics step halved: ``abs_tol`` is twice the change this
  makes (what a step-size or integrator change on another platform may move);
* with the initial tangential velocity perturbed by one part in 10¹⁰: ``rel_tol`` is twice the
  relative change this makes (how far round-off differences between platforms, BLAS or compilers
  can be amplified by the closed loop), at least 1e-6.

A metric passes when ``|now - baseline| <= abs_tol + rel_tol·|baseline|``; for error metrics
(``rms_last_10s``, ``max_abs``, errors' final and mean values, compared in magnitude) only a
worsening fails, an improvement is reported as such. Everything else (positions, speeds, λ̇)
fails on a change in either direction.
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import config as cfg
from .metrics import compute_metrics
from .transfer import flatten

ERROR_KEYS = ("cross_track", "pt_err", "sync_err", "joint_err", "heading_err", "vt_err",
              "joint_err_after_5s", "max_abs_sync_err_final")
"""Metric names whose magnitude is an error: lower is better."""

REL_FLOOR = 1e-6
ABS_FLOOR = 1e-9
PERTURBATION = 1e-10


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
    """Run a case (or a variant of its scenario) and return its flattened metrics."""
    from .runner import RunFailed, simulate

    sc = scenario or case.scenario
    try:
        record = simulate(sc, plant=case.plant)
    except RunFailed as exc:
        record = exc.record
    m = compute_metrics(record)
    flat = flatten(m)
    flat["completed"] = 1.0 if m["completed"] else 0.0
    return flat


def _variants(case: Case) -> tuple[cfg.Scenario, cfg.Scenario]:
    sc = case.scenario
    fine = sc.replace(**{"simulation.dt": sc.simulation.dt / 2,
                         "mujoco.timestep": sc.mujoco.timestep / 2})
    robots = [cfg.to_dict(rb) for rb in sc.formation.robots]
    for rb in robots:
        rb["vt0"] = rb["vt0"] * (1.0 + PERTURBATION) + PERTURBATION
    perturbed = sc.replace(**{"formation.robots": robots})
    return fine, perturbed


def make_baseline(cases: list[Case], progress=print) -> dict[str, Any]:
    """Run each case three times (nominal, fine step, perturbed) and derive tolerances."""
    out: dict[str, Any] = {"versions": versions(), "cases": {}}
    for case in cases:
        progress(f"baseline {case.name} ({case.plant}): nominal, half step, perturbed")
        nominal = run_metrics(case)
        fine_sc, pert_sc = _variants(case)
        fine, pert = run_metrics(case, fine_sc), run_metrics(case, pert_sc)
        metrics = {}
        for key, value in nominal.items():
            if value is None:
                metrics[key] = {"value": None, "abs_tol": 0.0, "rel_tol": 0.0}
                continue
            d_step = abs((fine.get(key) or 0.0) - value) if fine.get(key) is not None else 0.0
            d_pert = abs((pert.get(key) or 0.0) - value) if pert.get(key) is not None else 0.0
            rel = 2.0 * d_pert / abs(value) if value != 0 else 0.0
            metrics[key] = {"value": value, "abs_tol": max(2.0 * d_step, ABS_FLOOR),
                            "rel_tol": max(rel, REL_FLOOR)}
        out["cases"][case.name] = {"plant": case.plant, "scenario": str(case.path.name),
                                   "metrics": metrics}
    return out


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
    verdict: str  # "ok", "improved", "REGRESSED", "CHANGED", "NEW", "MISSING"

    @property
    def failed(self) -> bool:
        return self.verdict in ("REGRESSED", "CHANGED", "MISSING")

    @property
    def change(self) -> float | None:
        if self.baseline is None or self.now is None:
            return None
        return self.now - self.baseline


def compare_case(name: str, baseline: dict[str, Any], now: dict[str, float | None]) -> list[Row]:
    rows = []
    for key, ref in baseline["metrics"].items():
        b = ref["value"]
        n = now.get(key)
        tol = ref["abs_tol"] + ref["rel_tol"] * (abs(b) if b is not None else 0.0)
        if b is None and n is None:
            verdict = "ok"
        elif n is None or (isinstance(n, float) and not math.isfinite(n)):
            verdict = "MISSING"
        elif b is None:
            verdict = "NEW"
        elif key.rsplit(".", 1)[-1] in ERROR_KEYS:
            diff = abs(n) - abs(b)
            verdict = "REGRESSED" if diff > tol else ("improved" if diff < -tol else "ok")
        else:
            verdict = "CHANGED" if abs(n - b) > tol else "ok"
        rows.append(Row(name, key, b, n, tol, verdict))
    return rows


def check(cases: list[Case], baseline: dict[str, Any]) -> list[Row]:
    """Run the cases and compare them with the baseline; a case absent from it fails."""
    rows: list[Row] = []
    for case in cases:
        ref = baseline["cases"].get(case.name)
        if ref is None:
            rows.append(Row(case.name, "(case)", None, None, 0.0, "MISSING"))
            continue
        rows.extend(compare_case(case.name, ref, run_metrics(case)))
    return rows


def table(rows: list[Row], *, all_rows: bool = False) -> str:
    """Plain-text table: scenario, metric, baseline, now, change, tolerance, verdict.

    Only rows that are not "ok" are listed unless ``all_rows``; a count closes the table.
    """
    def f(v):
        return "—" if v is None else f"{v:+.6g}"

    shown = [r for r in rows if all_rows or r.verdict != "ok"]
    head = ("scenario", "metric", "baseline", "now", "change", "tolerance", "verdict")
    body = [(r.case, r.metric, f(r.baseline), f(r.now), f(r.change), f"{r.tolerance:.3g}", r.verdict)
            for r in shown]
    widths = [max([len(h)] + [len(b[i]) for b in body]) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    n_fail = sum(r.failed for r in rows)
    n_cases = len({r.case for r in rows})
    lines.append(f"{len(rows)} metrics in {n_cases} scenarios: {n_fail} failed, "
                 f"{sum(r.verdict == 'improved' for r in rows)} improved")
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
            elif p["value"] != ref["value"] or p["abs_tol"] != ref["abs_tol"]:
                lines.append(f"~ {name} {key}: {p['value']} -> {ref['value']} "
                             f"(abs_tol {p['abs_tol']:.3g} -> {ref['abs_tol']:.3g})")
    for name in (old or {}).get("cases", {}):
        if name not in new["cases"]:
            lines.append(f"- {name}")
    return "\n".join(lines) if lines else "(no change)"
