"""The envelope report of a sweep, from its table and description alone (no simulation).

:func:`write_report` writes ``envelope.md`` (the sweep, counts, outcomes per axis value, where
and how it fails, the
failure boundary, the transfer gap, step errors, every point) and the envelope figures
(``figures/envelope_*``, :mod:`snake_mj.presentation.figures.envelope`) into a directory;
:func:`planned_report_files` names those files from the description only, before anything
runs (to protect a user's files). ``sweep`` is ``spec.to_dict`` (``sweep.json``), optionally
with ``"convergence": true`` for a sweep run with --convergence (it adds the step-error
figure). A sweep with ``variants`` gets a *Variants* section (counts per variant and ground,
outcomes, the failure boundary per variant, the points a variant changes against the
baseline); its other sections and the figures describe the baseline variant's rows.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from snake_mj.analysis.envelope import (
    CRITERIA, HEADING_LOSS, LAMBDA_DOT_BURST, OUTCOMES, STARTUP_S, SUMMARY, SUMMARY_UNITS,
    Criteria, Levels, along, boundaries, by_point, completed, failed_criteria, flips_1d, gaps,
    has_step_errors, levels, outcome, summary, summary_step_error, text, verdict)
from snake_mj.core import config as cfg
from snake_mj.core.output_dir import write_text
from snake_mj.presentation.figures.envelope import envelope_files, plot_envelope

REPORT = "envelope.md"
MAX_TABLE = 500
"""Rows of a table shown at most (the sweep table holds them all)."""
MAX_LISTED = 30
"""Points named at most in one line of a grouped list."""
MAX_FLIPS = 6
"""Flips of one axis named at most per plant (the figures and the table have them all)."""
_ROBOT_KEY = re.compile(r"formation\.robots\[(\d+|\*)\]\.")
_FAULT_KEY = re.compile(r"faults\[(\d+)\]\.(\w+)$")
_CRITERION_TEXT = {"completed": "the run completes",
                   "sync_err": "sync_err < {sync_err_max:g} m (max over robots, final |sync_err|)",
                   "cross_track": "cross_track < {cross_track_max:g} m (max over robots, |mean over the last 10 s|)",
                   "vt": "vt_rel < {vt_rel_max:g} (max over robots, |mean v_t over the last 10 s − v_d| / v_d)"}


# --------------------------------------------------------------------------------------------
# The description
# --------------------------------------------------------------------------------------------


def _plants(sweep: dict[str, Any]) -> list[str]:
    return [str(p) for p in sweep.get("plants", ["simplified", "mujoco"])]


def _convergence(sweep: dict[str, Any]) -> bool:
    return bool(sweep.get("convergence", False))


def variants_of(sweep: dict[str, Any]) -> list[dict[str, Any]]:
    """The sweep's variants (``name``, ``set``, ``baseline``), in order; [] without any."""
    return list(sweep.get("variants") or [])


def baseline_of(sweep: dict[str, Any]) -> str | None:
    """The name of the sweep's baseline variant (None without variants)."""
    return next((v["name"] for v in variants_of(sweep) if v.get("baseline")), None)


def variant_rows(rows: list[dict[str, Any]], name: str | None) -> list[dict[str, Any]]:
    """The rows of variant ``name`` (every row for None: a sweep without variants)."""
    return rows if name is None else [r for r in rows if text(r.get("variant")) == name]


def criteria_of(sweep: dict[str, Any]) -> Criteria:
    """The sweep's :class:`Criteria` (defaults for the keys it lacks)."""
    names = {f.name for f in dataclasses.fields(Criteria)}
    return Criteria(**{k: v for k, v in (sweep.get("criteria") or {}).items() if k in names})


def axis_unit(key: str, scale_of: str | None = None) -> str:
    """The unit of an axis value: the field's declared unit, ``-`` for a factor (scale_of)."""
    if scale_of:
        return "-"
    generic = _FAULT_KEY.sub(r"faults[].\2", _ROBOT_KEY.sub("formation.robots[].", key))
    for spec in cfg.field_specs():
        if spec.path == generic:
            return spec.unit or ""
    return ""


def axis_label(axis: dict[str, Any]) -> str:
    """``key [unit]``, or ``key / scale_of [-]`` for a coupled axis."""
    key, scale_of = axis["key"], axis.get("scale_of")
    name = f"{key} / {scale_of}" if scale_of else key
    unit = axis_unit(key, scale_of)
    return f"{name} [{unit}]" if unit else name


def axis_levels(rows: list[dict[str, Any]], sweep: dict[str, Any]) -> list[Levels]:
    """Each axis of the sweep as :class:`Levels` of the values in ``rows``."""
    out = []
    for a in sweep["axes"]:
        col = f"axis.{a['key']}"
        bounds = (a["low"], a["high"]) if a.get("low") is not None and a.get("high") is not None else None
        out.append(levels(a["key"], [r.get(col) for r in rows], declared=a.get("values"),
                          log=bool(a.get("log")), bounds=bounds, label=axis_label(a)))
    return out


def planned_report_files(sweep: dict[str, Any], fmt: str = "png") -> list[str]:
    """What :func:`write_report` writes for ``sweep`` (relative paths, in order); depends on the
    description only (axes, plants, convergence), never on the results."""
    keys = [a["key"] for a in sweep["axes"]]
    figs = envelope_files(keys, plants=_plants(sweep), convergence=_convergence(sweep), fmt=fmt)
    return [REPORT, *(f"figures/{n}" for n in figs)]


def write_report(rows: list[dict[str, Any]], sweep: dict[str, Any], out: Path, *,
                 fmt: str = "png") -> list[str]:
    """Write ``envelope.md`` and the figures into the existing directory ``out`` from the sweep
    table ``rows`` and description ``sweep``; return :func:`planned_report_files`."""
    out = Path(out)
    files = planned_report_files(sweep, fmt)
    axes = axis_levels(rows, sweep)
    plot_envelope(variant_rows(rows, baseline_of(sweep)), axes, out / "figures", plants=_plants(sweep), criteria=criteria_of(sweep),
                  convergence=_convergence(sweep), fmt=fmt)
    write_text(out / REPORT, markdown(rows, sweep, figures=files[1:], axes=axes))
    return files


# --------------------------------------------------------------------------------------------
# envelope.md
# --------------------------------------------------------------------------------------------


def _g(x: Any, signed: bool = False) -> str:
    """A number for a table, 4 significant digits; ``—`` for a missing one."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:+.4g}" if signed else f"{x:.4g}"


def _value(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _points(ps: Sequence[int]) -> str:
    ps = list(ps)
    head = ", ".join(str(p) for p in ps[:MAX_LISTED])
    return head + (f", … ({len(ps) - MAX_LISTED} more)" if len(ps) > MAX_LISTED else "")


def failure_text(row: dict[str, Any]) -> str:
    """How a run failed in a few words: failure signal and time (or the failure message)."""
    sig, t = text(row.get("failure_signal")), row.get("failure_time_s")
    when = f" at {float(t):.2f} s" if t is not None and math.isfinite(float(t)) else ""
    return f"{sig or text(row.get('failure')) or 'failed'}{when}"


def _table(head: Sequence[str], body: list[list[str]], align: str = "l") -> list[str]:
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join("---" if align == "l" or i == 0 else "---:" for i in range(len(head))) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body[:MAX_TABLE]]
    if len(body) > MAX_TABLE:
        lines.append(f"\n… {len(body) - MAX_TABLE} more rows in the sweep table.")
    return lines


def _sweep_section(rows, sweep, axes: list[Levels]) -> list[str]:
    c = criteria_of(sweep)
    design = sweep.get("design") or {}
    kind = design.get("kind", "grid")
    how = kind if kind == "grid" else f"{kind}, {design.get('size')} points, seed {design.get('seed', 0)}"
    n_points = len(by_point(rows))
    lines = ["## The sweep", "",
             f"- plants: {', '.join(_plants(sweep))}",
             f"- design: {how}; {n_points} points in the table ({len(rows)} rows)",
             f"- convergence (step h against h/2 on MuJoCo): {'yes' if has_step_errors(rows) else 'no'}",
             *([f"- variants: {', '.join(v['name'] for v in variants_of(sweep))} (baseline "
                f"{baseline_of(sweep)}; *Variants*)"] if variants_of(sweep) else []),
             "", "Axes:", ""]
    body = []
    for i, (a, lv) in enumerate(zip(sweep["axes"], axes), 1):
        if a.get("values") is not None:
            vals = ", ".join(_value(v) for v in a["values"])
        else:
            vals = f"{_value(a.get('low'))} … {_value(a.get('high'))}" + (" (log-uniform)" if a.get("log") else "")
        notes = []
        if a.get("scale_of"):
            notes.append(f"factor on {a['scale_of']}")
        if a.get("group"):
            notes.append(f"group {a['group']} (zipped)")
        if lv.edges is not None:
            notes.append(f"{len(lv)} bins in the report")
        body.append([str(i), f"`{a['key']}`", axis_unit(a["key"], a.get("scale_of")) or "—",
                     vals, "; ".join(notes)])
    lines += _table(["#", "key", "unit", "values", "notes"], body)
    lines += ["", "A point transfers when every criterion holds (one without data, e.g. the "
              "synchronisation error of one robot, is not judged):", ""]
    values = dataclasses.asdict(c)
    lines += [f"- `{k}`: {_CRITERION_TEXT[k].format(**values)}" for k in CRITERIA
              if k != "completed" or c.completed]
    return lines + [""]


def _counts_section(rows, sweep, c: Criteria) -> list[str]:
    pts = by_point(rows)
    body = []
    for plant in _plants(sweep):
        rs = [by[plant] for by in pts.values() if plant in by]
        st = [text(r.get("status")) for r in rs]
        v = [verdict(r, c) for r in rs]
        body.append([plant, str(len(rs)), str(st.count("completed")), str(st.count("failed")),
                     str(st.count("error")), str(v.count(True)), str(v.count(False))])
    lines = ["## Counts", ""]
    lines += _table(["plant", "points", "completed", "failed", "error", "transfer", "do not transfer"], body, "r")
    if {"simplified", "mujoco"} <= set(_plants(sweep)):
        both = [(verdict(by["simplified"], c), verdict(by["mujoco"], c)) for by in pts.values()
                if "simplified" in by and "mujoco" in by]
        lines += ["", f"Both plants: {both.count((True, True))} points transfer on both, "
                  f"{both.count((True, False))} on the simplified plant only, "
                  f"{both.count((False, True))} on MuJoCo only, {both.count((False, False))} on neither "
                  f"({sum(None in b for b in both)} with a worker error)."]
    return lines + [""]


UNKNOWN = "—"
"""The outcome of a row that cannot say (a failed run of a table without the evidence columns)."""


def _outcome(row: dict[str, Any], c: Criteria) -> str:
    return outcome(row, c) or UNKNOWN


def _outcome_section(rows, sweep, axes: list[Levels], c: Criteria) -> list[str]:
    """How each run ended (:func:`snake_mj.analysis.envelope.outcome`), counted per plant and
    per value of each axis."""
    pts = by_point(rows)
    plants = _plants(sweep)
    runs = [(plant, by[plant]) for by in pts.values() for plant in plants if plant in by]
    found = {_outcome(r, c) for _, r in runs}
    modes = [m for m in [*OUTCOMES, UNKNOWN] if m in found]
    lines = ["## Outcomes", "",
             "How each run ended: it transfers, or the first criterion it misses, or how it "
             f"failed: `heading_loss` (|θ − θ_ref| > {HEADING_LOSS:.3g} rad before any λ̇ burst), "
             f"`startup_runaway` (|λ̇| > {LAMBDA_DOT_BURST:g} rad/s by {STARTUP_S:g} s), "
             "`late_divergence` (that burst later), `simplified_diverged` (the simplified "
             "plant's own state); docs/transfer_envelope.md, *Outcomes*."]
    if UNKNOWN in found:
        lines += ["", f"{UNKNOWN}: a failed run whose row has no evidence columns "
                  "(`lambda_dot_burst_s`, `heading_loss_s`: a table written before they existed)."]
    lines += [""]
    body = [[plant, *(str(sum(1 for p, r in runs if p == plant and _outcome(r, c) == m))
                      for m in modes)] for plant in plants]
    lines += _table(["plant", *(f"`{m}`" for m in modes)], body, "r") + [""]
    for lv in axes:
        lines += [f"**{lv.label}**", ""]
        body = []
        for i, label in enumerate(lv.labels):
            for plant in plants:
                here = [r for p, r in runs if p == plant and lv.index(r.get(lv.column)) == i]
                if here:
                    got = [_outcome(r, c) for r in here]
                    body.append([label, plant, *(str(got.count(m)) for m in modes)])
        lines += _table(["value", "plant", *(f"`{m}`" for m in modes)], body, "r") + [""]
    return lines


def _where_section(rows, sweep, axes: list[Levels], c: Criteria) -> list[str]:
    pts = by_point(rows)
    lines = ["## Where it does not transfer", "", "### Runs that failed (by plant and failure signal)", ""]
    groups: dict[tuple[str, str], list[tuple[int, dict]]] = {}
    for p, by in pts.items():
        for plant, r in by.items():
            if not completed(r):
                groups.setdefault((plant, text(r.get("failure_signal")) or "—"), []).append((p, r))
    body = []
    for (plant, sig), members in sorted(groups.items()):
        ts = [float(r["failure_time_s"]) for _, r in members
              if r.get("failure_time_s") is not None and math.isfinite(float(r["failure_time_s"]))]
        when = (f"{min(ts):.2f} – {float(np.median(ts)):.2f} – {max(ts):.2f}" if ts else "—")
        example = (text(members[0][1].get("failure")) or "").replace("|", "/").splitlines()
        body.append([plant, sig, str(len(members)), when, _points([p for p, _ in members]),
                     example[0][:120] if example else ""])
    lines += (_table(["plant", "failure signal", "runs", "failure time [s] (min – median – max)",
                      "points", "first failure"], body) if body else ["No run failed."])
    lines += ["", "### Completed runs that miss a criterion", ""]
    missed: dict[tuple[str, str], list[int]] = {}
    for p, by in pts.items():
        for plant, r in by.items():
            if completed(r) and verdict(r, c) is False:
                missed.setdefault((plant, ", ".join(failed_criteria(r, c))), []).append(p)
    body = [[plant, what, str(len(ps)), _points(ps)] for (plant, what), ps in sorted(missed.items())]
    lines += _table(["plant", "misses", "points", "which"], body) if body else ["None."]
    lines += ["", "### Failure boundary", "",
              "Along each axis, with the other axes' values held: the neighbouring values between "
              "which the verdict flips (a cell of several points counts as transferring when at "
              "least half do).", ""]
    for k, lv in enumerate(axes):
        lines += [f"**{lv.label}**", ""]
        head, cols = ["value"], []
        for plant in _plants(sweep):
            counts = along(rows, lv, plant=plant, criteria=c)
            cols.append(counts)
            head.append(f"{plant}: transfer / points")
        body = [[lv.labels[i]] + [f"{col[i][1]} / {col[i][0]}" for col in cols] for i in range(len(lv))]
        lines += _table(head, body) + [""]
        for plant, counts in zip(_plants(sweep), cols):
            lines += _flip_lines(rows, axes, k, plant, counts, c, plant)
        lines += [""]
    return lines


def _flip_lines(rows, axes: list[Levels], k: int, plant: str, counts, c: Criteria,
                who: str) -> list[str]:
    """The failure boundary along ``axes[k]`` on ``plant`` as bullets headed ``who``: the
    flips with the other axes held (at most MAX_FLIPS named), and pooled over them."""
    lv = axes[k]
    lines = []
    fl = boundaries(rows, axes, k, plant=plant, criteria=c)
    pooled = flips_1d(counts)
    pooled_text = ", ".join(f"{lv.labels[a]} and {lv.labels[b]}" for a, b in pooled)
    if fl:
        lines += [f"- {who}: " + "; ".join(f.describe() for f in fl[:MAX_FLIPS])
                  + (f"; … ({len(fl) - MAX_FLIPS} more)" if len(fl) > MAX_FLIPS else "")]
    elif not pooled:
        lines += [f"- {who}: no flip along this axis"]
    else:
        lines += [f"- {who}: no line of fixed other values flips"]
    if pooled and len(axes) > 1:
        lines += [f"- {who}, pooled over the other axes: the majority flips between "
                  f"{pooled_text}"]
    return lines


def _ground_of(sweep: dict[str, Any]):
    """A row's ground (``mujoco.friction``): its axis value, else its variant's setting, else
    the base scenario's."""
    try:
        base = tomllib.loads(sweep.get("base_scenario") or "").get("mujoco", {}).get("friction")
    except tomllib.TOMLDecodeError:
        base = None
    base = base or cfg.MujocoConfig().friction
    sets = {v["name"]: dict(v.get("set") or {}) for v in variants_of(sweep)}

    def ground(row: dict[str, Any]) -> str:
        v = row.get("axis.mujoco.friction")
        if text(v) is not None:
            return str(v)
        return str(sets.get(text(row.get("variant")), {}).get("mujoco.friction", base))
    return ground


def _calibrate_text(v: dict[str, Any]) -> list[str]:
    """How a variant calibrates its controller's model, for the variants table."""
    how = v.get("calibrate")
    if how is None:
        return []
    at = ", ".join(f"`{k}` = {_value(x)}" for k, x in (how.get("at") or {}).items())
    dur = f", {how['duration']:g} s experiments" if how.get("duration") is not None else ""
    return [f"`[model]` calibrated on MuJoCo at each point{f' with {at}' if at else ''}{dur}"]


def _variants_section(rows, sweep, axes: list[Levels], c: Criteria) -> list[str]:
    """The variants side by side: what each sets and shares with the baseline, counts per
    variant and ground, outcomes, the failure boundary per variant, and the points whose
    verdict or outcome a variant changes against the baseline."""
    variants, base = variants_of(sweep), baseline_of(sweep)
    names = [v["name"] for v in variants]
    plants = _plants(sweep)
    by_v = {n: by_point(variant_rows(rows, n)) for n in names}
    ground = _ground_of(sweep)
    lines = ["## Variants", "",
             f"Each variant runs on every point (on its plants); `{base}` is the baseline the others are compared "
             "with. A variant's run on a plant is the run of its resolved scenario: variants "
             "that resolve to the same scenario there share one run (a variant that changes only "
             "`[mujoco]` settings shares the baseline's simplified run). The sections after this "
             f"one describe the baseline `{base}` alone, except *Points*.", ""]
    body = []
    plants_of = {v["name"]: [p for p in plants if p in (v.get("plants") or plants)] for v in variants}
    for v in variants:
        n = v["name"]
        keys = ", ".join([*(f"`{k}` = {_value(x)}" for k, x in (v.get("set") or {}).items()),
                          *_calibrate_text(v), *([f"on {', '.join(v['plants'])} only"]
                                                 if v.get("plants") else []),
                          *(["no half-step runs"] if v.get("convergence") is False else [])])
        mine = [(p, plant, r) for p, by in by_v[n].items() for plant, r in by.items()]
        shared = sum(1 for p, plant, r in mine
                     if n != base and by_v[base].get(p, {}).get(plant, {}).get("key") == r.get("key"))
        body.append([f"`{n}`" + (" (baseline)" if n == base else ""),
                     keys or "— (the sweep's scenario as written)", str(len(mine)),
                     "—" if n == base else str(shared)])
    lines += _table(["variant", "sets", "rows", "rows sharing the baseline's run"], body) + [""]

    lines += ["### Counts per variant and ground", "",
              "Ground: `mujoco.friction` of the point (an axis, the variant's setting or the "
              "base scenario's).", ""]
    body = []
    grounds: list[str] = []
    for n in names:
        for by in by_v[n].values():
            for r in by.values():
                if ground(r) not in grounds:
                    grounds.append(ground(r))
    for n in names:
        for g in grounds:
            for plant in plants:
                rs = [by[plant] for by in by_v[n].values() if plant in by and ground(by[plant]) == g]
                if not rs:
                    continue
                st = [text(r.get("status")) for r in rs]
                vs = [verdict(r, c) for r in rs]
                body.append([n, g, plant, str(len(rs)), str(st.count("completed")),
                             str(st.count("failed")), str(st.count("error")), str(vs.count(True)),
                             str(vs.count(False))])
    lines += _table(["variant", "ground", "plant", "points", "completed", "failed", "error",
                     "transfer", "do not transfer"], body, "r") + [""]

    runs = [(n, plant, r) for n in names for by in by_v[n].values() for plant, r in by.items()]
    found = {_outcome(r, c) for _, _, r in runs}
    modes = [m for m in [*OUTCOMES, UNKNOWN] if m in found]
    lines += ["### Outcomes per variant", ""]
    body = [[n, plant, *(str(sum(1 for m2, p2, r in runs if m2 == n and p2 == plant
                                 and _outcome(r, c) == m)) for m in modes)]
            for n in names for plant in plants_of[n]]
    lines += _table(["variant", "plant", *(f"`{m}`" for m in modes)], body, "r") + [""]

    lines += ["### Failure boundary per variant", "",
              "As in *Failure boundary*, for each variant's own rows.", ""]
    for k, lv in enumerate(axes):
        lines += [f"**{lv.label}**", ""]
        head, cols = ["value"], []
        for n in names:
            for plant in plants_of[n]:
                cols.append((n, plant, along(variant_rows(rows, n), lv, plant=plant, criteria=c)))
                head.append(f"{n}, {plant}")
        body = [[lv.labels[i]] + [f"{col[i][1]} / {col[i][0]}" for _, _, col in cols]
                for i in range(len(lv))]
        lines += _table(head, body) + [""]
        for n, plant, counts in cols:
            lines += _flip_lines(variant_rows(rows, n), axes, k, plant, counts, c, f"{n}, {plant}")
        lines += [""]

    lines += [f"### Changes against the baseline `{base}`", "",
              "Per point and plant: *fixes* (the baseline does not transfer, the variant does), "
              "*breaks* (the baseline transfers, the variant does not), and every other change "
              "of the outcome (from → to).", ""]
    body = []
    for n in names:
        if n == base:
            continue
        for plant in plants_of[n]:
            changes: dict[str, list[int]] = {}
            for p, by in by_v[n].items():
                r, b = by.get(plant), by_v[base].get(p, {}).get(plant)
                if r is None or b is None:
                    continue
                vb, vr = verdict(b, c), verdict(r, c)
                ob, orow = _outcome(b, c), _outcome(r, c)
                if vb is False and vr is True:
                    what = "fixes"
                elif vb is True and vr is False:
                    what = "breaks"
                elif ob != orow:
                    what = f"`{ob}` → `{orow}`"
                else:
                    continue
                changes.setdefault(what, []).append(p)
            order = sorted(changes, key=lambda w: ({"fixes": 0, "breaks": 1}.get(w, 2), w))
            body += [[n, plant, w, str(len(changes[w])), _points(changes[w])] for w in order]
    lines += _table(["variant", "plant", "change", "points", "which"], body) if body \
        else ["No variant changes the verdict or the outcome of any point."]
    return lines + [""]


def _gap_section(rows, sweep, axes: list[Levels]) -> list[str]:
    if not {"simplified", "mujoco"} <= set(_plants(sweep)):
        return []
    gp = gaps(rows)
    lines = ["## Transfer gap (MuJoCo − simplified)", "",
             "Per point, each summary quantity on MuJoCo minus the same on the simplified plant "
             "(— where either run has no value).", ""]
    body = []
    for q in SUMMARY:
        vs = [g[q] for g in gp.values() if g[q] is not None]
        body.append([q, SUMMARY_UNITS[q], str(len(vs)), _g(float(np.median(vs)) if vs else None, True),
                     _g(min(vs) if vs else None, True), _g(max(vs) if vs else None, True)])
    lines += _table(["quantity", "unit", "points", "median", "min", "max"], body, "r") + [""]
    pts = by_point(rows)
    body = [[str(p)] + [_value(pts[p]["mujoco"].get(lv.column)) for lv in axes]
            + [_g(g[q], True) for q in SUMMARY] for p, g in gp.items()]
    lines += _table(["point", *(f"`{lv.key}`" for lv in axes), *(f"Δ {q}" for q in SUMMARY)], body)
    return lines + [""]


def _step_section(rows, sweep) -> list[str]:
    if not has_step_errors(rows):
        return []
    both = {"simplified", "mujoco"} <= set(_plants(sweep))
    gp = gaps(rows) if both else {}
    pts = by_point(rows)
    errs = {p: summary_step_error(by["mujoco"]) for p, by in pts.items() if "mujoco" in by}
    errs = {p: e for p, e in errs.items() if e is not None}
    ref = "gap" if both else "value"
    lines = ["## Physics-step error against the transfer gap", "",
             "Richardson estimate of each MuJoCo quantity's error at the sweep's physics step "
             f"(2 (m(h) − m(h/2))), against the {'transfer gap' if both else 'value itself'}: where "
             f"|step error| ≥ |{ref}| the sweep does not resolve the {ref}.", ""]
    body, unresolved = [], {}
    for q in SUMMARY:
        pairs = []
        for p, e in errs.items():
            r = gp.get(p, {}).get(q) if both else summary(pts[p]["mujoco"])[q]
            if e[q] is not None and r is not None:
                pairs.append((p, abs(e[q]), abs(r)))
        un = [p for p, e, r in pairs if e >= r]
        unresolved[q] = un
        body.append([q, SUMMARY_UNITS[q], str(len(pairs)),
                     _g(float(np.median([e for _, e, _ in pairs])) if pairs else None),
                     _g(max(e for _, e, _ in pairs) if pairs else None),
                     _g(float(np.median([r for _, _, r in pairs])) if pairs else None), str(len(un))])
    lines += _table(["quantity", "unit", "points", "median step error (abs)", "max step error (abs)",
                     f"median {ref} (abs)", f"points: step error ≥ {ref} (abs)"], body, "r") + [""]
    lines += [f"- {q}: points {_points(ps)}" for q, ps in unresolved.items() if ps]
    half = [p for p, by in pts.items() if "mujoco" in by
            and by["mujoco"].get("half_step_completed") is not None
            and not bool(by["mujoco"].get("half_step_completed"))]
    if half:
        lines += [f"- the half-step run did not complete at points {_points(half)} (no estimate there)"]
    if not _convergence(sweep):
        lines += ["- (no step-error figure: the sweep description does not say convergence)"]
    return lines + [""]


def _points_section(rows, sweep, axes: list[Levels], c: Criteria) -> list[str]:
    lines = ["## Points", "", "One row per point and plant; outcome: how the run ended (see "
             "*Outcomes*); misses: the criteria not met.", ""]
    body = []
    names = [v["name"] for v in variants_of(sweep)] or [None]
    per = {n: by_point(variant_rows(rows, n)) for n in names}
    for p in sorted({p for by in per.values() for p in by}):
        for n in names:
            by = per[n].get(p, {})
            body += _point_rows(p, n, by, sweep, axes, c)
    head = ["point", *(["variant"] if names != [None] else []), *(f"`{lv.key}`" for lv in axes),
            "plant", "status", "transfers", "outcome", "misses",
            *(f"{q} [{SUMMARY_UNITS[q]}]" for q in SUMMARY), "failure"]
    return lines + _table(head, body) + [""]


def _point_rows(p: int, variant: str | None, by: dict[str, dict[str, Any]], sweep,
                axes: list[Levels], c: Criteria) -> list[list[str]]:
    body = []
    for plant in [*_plants(sweep), *sorted(set(by) - set(_plants(sweep)))]:
        r = by.get(plant)
        if r is None:
            continue
        v = verdict(r, c)
        s = summary(r)
        body.append([str(p), *([variant] if variant is not None else []),
                     *(_value(r.get(lv.column)) for lv in axes), plant,
                     text(r.get("status")) or "—", "—" if v is None else ("yes" if v else "no"),
                     _outcome(r, c), ", ".join(failed_criteria(r, c)) if v is False else "",
                     *(_g(s[q]) for q in SUMMARY),
                     "" if completed(r) else failure_text(r).replace("|", "/")])
    return body


def markdown(rows: list[dict[str, Any]], sweep: dict[str, Any], *, figures: Sequence[str] = (),
             axes: list[Levels] | None = None) -> str:
    """``envelope.md`` for the table ``rows`` of ``sweep`` (``figures``: relative paths to link)."""
    axes = axis_levels(rows, sweep) if axes is None else axes
    c = criteria_of(sweep)
    lines = [f"# Envelope: {sweep.get('name', 'sweep')}", "",
             "Drawn from the sweep table alone (nothing here was simulated; it can be drawn "
             "again from the table). Lengths in m, angles in rad; vt_rel = |v_t − v_d| / v_d.", ""]
    lines += _sweep_section(rows, sweep, axes)
    base = variant_rows(rows, baseline_of(sweep))
    if variants_of(sweep):
        lines += _variants_section(rows, sweep, axes, c)
    lines += _counts_section(base, sweep, c)
    lines += _outcome_section(base, sweep, axes, c)
    lines += _where_section(base, sweep, axes, c)
    lines += _gap_section(base, sweep, axes)
    lines += _step_section(base, sweep)
    if figures:
        lines += ["## Figures", ""]
        for f in figures:
            name = Path(f).stem
            lines += [f"- [{name}]({f})" if f.endswith(".pdf") else f"![{name}]({f})", ""]
    lines += _points_section(rows, sweep, axes, c)
    return "\n".join(lines).rstrip() + "\n"

