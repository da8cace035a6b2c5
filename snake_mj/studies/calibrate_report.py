"""``calibration.md``: the calibration's ``calibration.json`` as a readable report (estimates
with intervals, which parameters the data cannot separate and what was done about it, the
correlation matrix, identifiable directions, residuals per experiment, held-out errors)."""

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
    return "\n".join(out)
