"""``calibration.md``: the calibration's ``calibration.json`` as a readable report (estimates
with intervals, which parameters the data cannot separate and what was done about it, the
correlation matrix, identifiable directions, residuals per experiment, held-out errors, the
heading sway and the closed-loop check)."""

from __future__ import annotations

from typing import Any


def _num(x, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(x, fmt)


def _pct(x) -> str:
    return "n/a" if x is None else f"{x:+.1f} %"


def markdown(data: dict[str, Any]) -> str:
    """The report of ``data`` (calibration.json's content)."""
    d, units = data["design"], data["units"]
    out = [f"# Calibration of {data['scenario']} on the {data['plant']} plant", "",
           "The simplified model's (c_t, c_n, λ1, λ2) fitted to open-loop MuJoCo runs of one "
           "robot of the scenario (least squares on gait-period block means of v_t and v_θ; "
           f"the first {d['burn_in_s']:g} s of each run skipped). `calibrated.toml` is the "
           "scenario with `[model]` set to the fit: the controller believes it, the plant "
           "keeps `[robot]`.", "",
           f"Operating point: amplitude α = {d['alpha']:g} m, gait frequency ω0 = "
           f"{d['omega0']:.4g} rad/s (where the MuJoCo snake moves at v_d = {d['v_d']:g} m/s: "
           f"{d['probe_vt']:.4g} m/s at {d['probe_omega']:g} rad/s, v_t taken ∝ ω), turning "
           f"offset φ_o = {d['phi_o']:g} m. {len(d['fit'])} fit experiments, "
           f"{len(d['held_out'])} held out.", "",
           "## Parameters", "",
           "| parameter | paper | calibrated | 95 % interval | status |", "|---|---|---|---|---|"]
    for n in data["parameters"]:
        if n in data["fixed"]:
            status, iv = "fixed (below)", "-"
        else:
            lo, hi = data["interval95"][n]
            iv = f"[{_num(lo)}, {_num(hi)}]"
            status = "fitted" if data["determined"][n] else "fitted, not identifiable"
        out.append(f"| {n} [{units[n]}] | {data['paper'][n]:.4g} | {data['estimate'][n]:.4g} | "
                   f"{iv} | {status} |")
    out += ["", "## What the data cannot separate", ""]
    if data["fixed"]:
        by_reason: dict[str, list[str]] = {}
        for n, why in data["fixed_reasons"].items():
            by_reason.setdefault(why, []).append(n)
        for why, names in by_reason.items():
            held = " and ".join(f"**{n}** held at {data['fixed'][n]:g} {units[n]}" for n in names)
            out.append(f"- {held}: {why}.")
    lost = [r for rnd in data["rounds"] for r in rnd["not_identifiable"]]
    if lost:
        out.append("- Directions the fit found not identifiable on the way: "
                   + "; ".join(f"`{c}`" for c in lost) + ".")
    out += ["", "The intervals come from the residuals' scatter; on MuJoCo data the residual is "
            "mostly model error, not noise, so they are optimistic: the held-out errors below "
            "are the better measure of what the fit is worth."]
    left = [x for x in data["directions"] if not x["identifiable"]]
    if not data["fixed"] and not left:
        out.append("Every direction of the parameter space is identifiable from these data.")
    out += ["", f"Directions of the scaled Jacobian (free parameters; condition number "
            f"{_num(data['condition_number'], '.3g')}, threshold σ/σ_max = "
            f"{data['threshold']:g}):", "",
            "| direction | σ/σ_max | identifiable |", "|---|---|---|"]
    for x in data["directions"]:
        out.append(f"| `{x['combination']}` | {x['relative']:.3g} | "
                   f"{'yes' if x['identifiable'] else 'no'} |")
    names = data["correlation"]["names"]
    out += ["", "Correlation of the free log-parameters:", "",
            "| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for n, row in zip(names, data["correlation"]["matrix"]):
        out.append(f"| {n} | " + " | ".join(_num(v, "+.3f") for v in row) + " |")
    out += ["", "## Residuals per fit experiment", "",
            "| experiment | rms v_t [m/s] | rms v_θ [rad/s] | scaled |", "|---|---|---|---|"]
    for r in data["residuals"]:
        out.append(f"| {r['label']} | {r['rms_vt']:.3g} | {r['rms_v_theta']:.3g} | "
                   f"{r['rms_scaled']:.3g} |")
    out += ["", "## Held-out experiments", "",
            "Steady values are means over the last whole gait periods in the last half of "
            "each run; errors are (model − measured) / measured (negative: the model predicts "
            "less than was measured). The goal (calibrated: v_t within 3 %, turning "
            "within 5 %) is for the runs at the operating amplitude; the others show how far "
            "the model's α² law carries.", "",
            "| experiment | measured v_t [m/s] | v_t error paper | v_t error calibrated | "
            "measured v_θ [rad/s] | v_θ error paper | v_θ error calibrated |",
            "|---|---|---|---|---|---|---|"]
    for h in data["held_out"]:
        p, c = h["models"]["paper"], h["models"]["calibrated"]
        tag = "" if h["goal"] else " (other amplitude)"
        out.append(f"| {h['label']}{tag} | {h['measured']['vt']:.4g} | {_pct(p['vt_error_pct'])} | "
                   f"{_pct(c['vt_error_pct'])} | {h['measured']['v_theta']:.3g} | "
                   f"{_pct(p['v_theta_error_pct'])} | {_pct(c['v_theta_error_pct'])} |")
    out += ["", "![held-out runs](figures/calibration_heldout.png)", "",
            f"Fit: {data['nfev']} model evaluations, {data['message']}", ""]
    out += _sway(data["sway"]) + _closed_loop(data.get("closed_loop"))
    return "\n".join(out)


def _sway(sw: dict[str, Any]) -> list[str]:
    out = ["## Heading sway", "",
           "The rigid snake's heading (its mean link angle) sways with the gait; the paper's "
           "model's does not. Fitted by linear least squares to the same runs (every sample "
           "after the burn-in; each run's own intercept and slope): the simplified plant's "
           "`robot.sway_sin`, `robot.sway_cos` (docs/calibration.md). The controller's "
           "`[model]` has no such term.", "",
           "| parameter | estimate | 95 % interval |", "|---|---|---|"]
    for n, v in sw["estimate"].items():
        lo, hi = sw["interval95"][n]
        out.append(f"| {n} [{sw['unit']}] | {v:+.4g} | [{_num(lo, '+.4g')}, {_num(hi, '+.4g')}] |")
    out += ["", f"It explains {100 * sw['explained']:.2f} % of the heading's variance about "
            f"each run's trend (rms residual {sw['rms_residual_rad']:.2g} rad); each fit run's "
            f"own amplitude is within {100 * sw['spread']:.1f} % of the joint fit's "
            f"{sw['amplitude']:.4g} rad/m; the two features' conditioning is "
            f"{sw['conditioning']:.3g} ({'identifiable' if sw['identifiable'] else 'not identifiable'}). "
            "The intervals take the samples as independent (they are not): optimistic.", "",
            "| held-out experiment | own amplitude [rad/m] | fit's error | variance explained |",
            "|---|---|---|---|"]
    for h in sw["held_out"]:
        out.append(f"| {h['label']} | {h['amplitude']:.4g} | {_pct(h['amplitude_error_pct'])} | "
                   f"{100 * h['explained']:.2f} % |")
    return out + [""]


LABELS = {"paper": "paper model", "calibrated": "calibrated c_n, λ2",
          "calibrated_sway": "calibrated, with the sway"}


def _closed_loop(cl: dict[str, Any] | None) -> list[str]:
    out = ["## Closed loop", ""]
    if not cl:
        return out + ["Not checked (`--closed-loop 0`).", ""]
    out += [f"The scenario itself ({cl['duration_s']:g} s, every robot) in closed loop on MuJoCo "
            "under the paper's and the calibrated controller model, and on the simplified plant "
            "as each model describes the snake (the calibrated controller on the calibrated "
            "robot, with and without the sway). Errors are the model's minus MuJoCo's, of the "
            f"means over the last {cl['last_s']:g} s, per robot.", "",
            "| model | mean λ̇ error | mean v_t error | cross-track bias error [m] |",
            "|---|---|---|---|"]
    for name, label in LABELS.items():
        e = cl["errors"][name]
        if e is None:
            out.append(f"| {label} | failed | failed | failed |")
            continue
        out.append(f"| {label} | {' / '.join(_pct(x) for x in e['lambda_dot_pct'])} | "
                   f"{' / '.join(f'{x:+.2f} %' for x in e['vt_pct'])} | "
                   f"{' / '.join(f'{x:+.4f}' for x in e['cross_track_m'])} |")
    out += ["", "| run | mean λ̇ [rad/s] | mean v_t [m/s] | mean cross-track [m] |",
            "|---|---|---|---|"]
    for name, run in cl["runs"].items():
        if "means" not in run:
            out.append(f"| {name} | failed at {run['t_end']:.3g} s: {run['failed']} | | |")
            continue
        m = run["means"]
        out.append(f"| {name} | {' / '.join(f'{x:.3f}' for x in m['lambda_dot'])} | "
                   f"{' / '.join(f'{x:.4f}' for x in m['vt'])} | "
                   f"{' / '.join(f'{x:+.4f}' for x in m['cross_track'])} |")
    return out + [""]
