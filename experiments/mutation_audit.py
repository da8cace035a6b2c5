"""Mutation audit: does the test suite and the regression gate catch realistic one-line bugs?

Each mutation below is a small, plausible mistake in the control laws, the plants, the
metrics, the configuration wiring, the committed baseline or the analysis layer (the
calibration statistics and study, the envelope's judgement and majority rules, the sweep's
task keys, the environments' rewards and errors). For each, the audit copies the
tracked tree to a temporary directory, applies the mutation there (the working tree is never
touched), and runs, with that copy first on ``sys.path``:

1. the fast suite (``pytest -m "not slow" -x``) of the mutation's ``tests`` (the test files
   of its area; the whole of ``tests`` unless the mutation names files),
2. ``snake-mj regress`` (every case against the copy's baseline),
3. the slow suite (``pytest -m slow -x``), only when neither of the above caught it
   (``--full`` runs it always).

``--fast-only`` runs step 1 alone (regress and the slow suite: "(not run)"); the verdict is
then whether the fast tests of the mutation's area caught it. The analysis-layer mutations
(calibration, envelope, sweep keys, env rewards) are to be caught that way: ``snake-mj
regress`` compares simulation metrics only and never reads that code.

It prints one row per mutation: what caught it (the first failing test, the first regressed
metric) and a verdict; a mutation that nothing catches is MISSED and the exit code is 1.
Not part of CI (it runs the suite once per mutation; docs/development.md says how long).

    python experiments/mutation_audit.py [--only NAME,...] [--area AREA,...] [--full | --fast-only]
                                         [--markdown FILE]

The latest table is in docs/mutation_audit.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    name: str
    area: str
    what: str
    path: str
    old: str = ""
    new: str = ""
    transform: Callable[[str], str] | None = None
    tests: tuple[str, ...] = ("tests",)
    """The test files (or folders) of the mutation's area that the fast run uses."""

    def apply(self, text: str) -> str:
        if self.transform is not None:
            out = self.transform(text)
        else:
            if text.count(self.old) != 1:
                raise RuntimeError(f"{self.name}: {self.old!r} occurs {text.count(self.old)} "
                                   f"times in {self.path} (expected once): update the audit")
            out = text.replace(self.old, self.new)
        if out == text:
            raise RuntimeError(f"{self.name}: the mutation changes nothing")
        return out


def _scale_tolerances(factor: float) -> Callable[[str], str]:
    def transform(text: str) -> str:
        data = json.loads(text)
        for case in data["cases"].values():
            for ref in case["metrics"].values():
                ref["abs_tol"] *= factor
                ref["rel_tol"] *= factor
        return json.dumps(data, indent=2) + "\n"
    return transform


def _stale_value(text: str) -> str:
    """The baseline of one metric off by 1 % (as a stale or hand-edited baseline would be)."""
    data = json.loads(text)
    ref = data["cases"]["mujoco_viscous_single"]["metrics"]["robot1.mean_last_10s.vt"]
    ref["value"] *= 1.01
    return json.dumps(data, indent=2) + "\n"


def _widen_one(text: str) -> str:
    """One tolerance widened by hand, its recorded measurement left alone."""
    data = json.loads(text)
    ref = data["cases"]["simplified_triangle"]["metrics"]["robot1.rms_last_10s.cross_track"]
    ref["abs_tol"] *= 5
    return json.dumps(data, indent=2) + "\n"


PAPER, GUID, SPEED = \
    "snake_mj/control/paper.py", "snake_mj/control/guidance.py", "snake_mj/control/speed.py"
IFACE, DERIVED = "snake_mj/core/interface.py", "snake_mj/simulation/derived.py"
METRICS = "snake_mj/analysis/metrics.py"
CAL, STUDY = "snake_mj/analysis/calibration.py", "snake_mj/studies/calibrate.py"
ENV, TASK = "snake_mj/analysis/envelope.py", "snake_mj/studies/sweep/task.py"
TASKS = "snake_mj/envs/tasks.py"
# the fast tests of each analysis area (the audit's fast run of its mutations uses these only)
CAL_TESTS = ("tests/test_calibration_stats.py", "tests/test_calibration.py", "tests/test_calibrate.py")
ENV_TESTS = ("tests/test_envelope_rules.py", "tests/test_sweep_report.py")
SWEEP_TESTS = ("tests/test_sweep_task.py", "tests/test_sweep_spec.py")
ENVS_TESTS = ("tests/test_envs_reward.py",)
MUTATIONS = [
    # -- control laws ---------------------------------------------------------------------------
    Mutation("k_theta_sign", "control", "heading feedback of (17) with the wrong sign", GUID,
             "- k_theta * theta_err) / (lambda2 * v)", "+ k_theta * theta_err) / (lambda2 * v)"),
    Mutation("theta_filter_omega_ignored", "control", "θ_ref filter frequency hard-coded at its default",
             PAPER, "th_omega = sc.guidance.derivative_filter_omega", "th_omega = 2.0"),
    Mutation("delta2_tau_ignored", "control", "δ2 dirty-derivative τ hard-coded at its default", PAPER,
             "dirty_coefficients(flt.delta2_tau, dt)", "dirty_coefficients(0.1, dt)"),
    Mutation("los_on_py", "control", "LOS error from p_y instead of p̄_y", PAPER,
             "e = py[r] + eps * s - y_path[r]", "e = py[r] - y_path[r]"),
    Mutation("no_feedforward", "control", "joint law (12) without its φ̈_ref feedforward", IFACE,
             "return phi_ddot_ref - k_d * (v_phi - phi_dot_ref)", "return 0.0 * phi_ddot_ref - k_d * (v_phi - phi_dot_ref)"),
    Mutation("no_jerk", "control", "the reference's Taylor extension without the jerk term",
             IFACE, "h2, h3 = 0.5 * tau * tau, tau * tau * tau / 6.0",
             "h2, h3 = 0.5 * tau * tau, 0.0"),
    Mutation("k_z2_sign", "control", "backstepping (35) with +k_z2 z2", SPEED,
             "return -z1 * delta1 + delta2_dot - k_z2 * z2, z2", "return -z1 * delta1 + delta2_dot + k_z2 * z2, z2"),
    Mutation("formation_offsets_ignored", "control", "(51) without the desired offsets d_ji",
             "snake_mj/control/formation.py", "s += laplacian[j, i] * (px[i] - offsets[i])",
             "s += laplacian[j, i] * px[i]"),
    Mutation("vt_ref_dot_dropped", "control", "v̇_t,ref of (51) dropped", "snake_mj/control/formation.py",
             "return v_d - g_at(s, a), -g_prime_at(s, a) * s_dot, s",
             "return v_d - g_at(s, a), 0.0 * s_dot, s"),
    # -- plants ---------------------------------------------------------------------------------
    Mutation("simplified_coupling_sign", "plants", "simplified (8): the φᵀAD̄v_φ term with + sign",
             "snake_mj/core/simplified_model.py", "b * vn * sg - ctm * vt - cc * coupling", "b * vn * sg - ctm * vt + cc * coupling"),
    Mutation("simplified_lambda1_halved", "plants", "simplified (7): half the rotational damping",
             "snake_mj/core/simplified_model.py", "l2 * vt * sg - l1 * vth", "l2 * vt * sg - 0.5 * l1 * vth"),
    Mutation("viscous_cn_ct_swapped", "plants", "MuJoCo viscous law with c_t and c_n swapped",
             "snake_mj/plants/mujoco/friction.py", "self.c_t, self.c_n = float(c_t), float(c_n)",
             "self.c_t, self.c_n = float(c_n), float(c_t)"),
    Mutation("pt_rectangle_rule", "plants", "estimator p_t by the rectangle rule",
             "snake_mj/plants/mujoco/estimator.py", "pt = pt + 0.5 * (time - t_prev) * (state[2 * R + r] + vt)",
             "pt = pt + (time - t_prev) * state[2 * R + r]"),
    Mutation("vn_sign", "plants", "estimator v_n with the wrong sign", "snake_mj/plants/mujoco/estimator.py",
             "vn = c * vy - s * vx", "vn = s * vx - c * vy"),
    Mutation("joint_map_scale", "plants", "estimator joint map off by 10 %",
             "snake_mj/plants/mujoco/estimator.py", "self.s_phi = float(joint_map.length / joint_map.sign)",
             "self.s_phi = float(1.1 * joint_map.length / joint_map.sign)"),
    Mutation("substeps_ignored", "plants", "simulation.substeps read but not used",
             "snake_mj/plants/simplified/plant.py", "self._substeps = scenario.simulation.substeps",
             "self._substeps = 1"),
    # -- metrics --------------------------------------------------------------------------------
    Mutation("cross_track_from_py", "metrics", "cross-track from p_y instead of p̄_y", DERIVED,
             '"cross_track": pby - y_path', '"cross_track": signals["py"] - y_path'),
    Mutation("window_halved", "metrics", "the 'last 10 s' window halved", METRICS,
             "WINDOW_S = 10.0", "WINDOW_S = 5.0"),
    Mutation("rms_as_mean_abs", "metrics", "rms computed as a mean absolute value", METRICS,
             "lambda x: np.sqrt(np.mean(x ** 2))", "lambda x: np.mean(np.abs(x))"),
    Mutation("sync_offsets_sign", "metrics", "recorded sync_err with the offsets' sign flipped",
             DERIVED, '"sync_err": signals["px"] @ law.laplacian.T - law.laplacian @ law.offsets',
             '"sync_err": signals["px"] @ law.laplacian.T + law.laplacian @ law.offsets'),
    # -- calibration: the fitter's statistics and the study's design ------------------------------
    Mutation("se_in_log_units", "calibration", "standard error reported in log θ, not θ's unit", CAL,
             "std[n] = theta * float(se_log[j])", "std[n] = float(se_log[j])", tests=CAL_TESTS),
    Mutation("jacobian_one_sided_step", "calibration", "central difference divided by h, not 2h",
             CAL, "cols.append((fun(x + d) - fun(x - d)) / (2 * h))",
             "cols.append((fun(x + d) - fun(x - d)) / h)", tests=CAL_TESTS),
    Mutation("residual_variance_no_dof", "calibration", "s² = Σr²/m without the F fitted parameters",
             CAL, "s2 = float(r @ r) / max(m - f, 1)", "s2 = float(r @ r) / max(m, 1)", tests=CAL_TESTS),
    Mutation("z_one_sided", "calibration", "the 95 % interval with the one-sided z = 1.645", CAL,
             "Z95 = 1.959963984540054", "Z95 = 1.6448536269514722", tests=CAL_TESTS),
    Mutation("threshold_absolute", "calibration", "identifiability threshold on σ, not σ/σ_max", CAL,
             "ident = sv >= threshold * smax if smax > 0", "ident = sv >= threshold if smax > 0",
             tests=CAL_TESTS),
    Mutation("scale_floor_min", "calibration", "residual scale floored with min instead of max", CAL,
             "self.scales[name] = max(rms, SCALE_FLOOR[name])",
             "self.scales[name] = min(rms, SCALE_FLOOR[name])", tests=CAL_TESTS),
    Mutation("blocks_weight_n", "calibration", "residuals divided by B blocks, not √B", CAL,
             "/ math.sqrt(n_b))", "/ n_b)", tests=CAL_TESTS),
    Mutation("window_half_period", "calibration", "block length half a gait period (π/ω)", CAL,
             "return max(1, int(round(2 * math.pi / experiment.omega",
             "return max(1, int(round(math.pi / experiment.omega", tests=CAL_TESTS),
    Mutation("held_out_is_fit", "calibration", "the held-out experiments are the fit's", STUDY,
             "make(FIT_POINTS), make(HELD_OUT_POINTS))", "make(FIT_POINTS), make(FIT_POINTS))",
             tests=CAL_TESTS),
    Mutation("omega0_inverted", "calibration", "operating frequency ω_probe v_t / v_d (inverted)",
             STUDY, "omega0 = snap(probe.omega * scenario.formation.v_d / vt, dt)",
             "omega0 = snap(probe.omega * vt / scenario.formation.v_d, dt)", tests=CAL_TESTS),
    Mutation("steady_whole_run", "calibration", "steady mean over the whole run, not its last half",
             STUDY, "k = max(1, (len(x) // 2) // n_w)", "k = max(1, len(x) // n_w)", tests=CAL_TESTS),
    Mutation("error_relative_to_prediction", "calibration", "held-out error relative to the model",
             STUDY, "100.0 * (pred - meas) / meas", "100.0 * (pred - meas) / pred", tests=CAL_TESTS),
    # -- the envelope: judgement and majority rules ---------------------------------------------
    Mutation("majority_tie_fails", "envelope", "a cell split evenly counts as not transferring", ENV,
             "return None if n == 0 else 2 * n_transfer >= n",
             "return None if n == 0 else 2 * n_transfer > n", tests=ENV_TESTS),
    Mutation("limit_inclusive", "envelope", "a value at its criterion's limit meets it (<=)", ENV,
             "return value < limit", "return value <= limit", tests=ENV_TESTS),
    Mutation("vt_rel_over_vt", "envelope", "speed error relative to v_t, not v_d", ENV,
             "None if v is None else (v - v_d) / v_d", "None if v is None else (v - v_d) / v",
             tests=ENV_TESTS),
    Mutation("failed_run_unjudged", "envelope", "a failed run's missing statistics not judged", ENV,
             "return False if not done else None", "return None", tests=ENV_TESTS),
    Mutation("step_error_sign", "envelope", "Richardson m* = m + step_error", ENV,
             "star[k] = m - e if m is not None", "star[k] = m + e if m is not None", tests=ENV_TESTS),
    # -- sweep keys -----------------------------------------------------------------------------
    Mutation("key_without_convergence", "sweep", "the convergence setting left out of the task key",
             TASK, "(code_version(), plant, scenario_toml, str(convergence))",
             "(code_version(), plant, scenario_toml)", tests=SWEEP_TESTS),
    Mutation("key_without_plant", "sweep", "the plant left out of the task key", TASK,
             "(code_version(), plant, scenario_toml, str(convergence))",
             "(code_version(), scenario_toml, str(convergence))", tests=SWEEP_TESTS),
    Mutation("mujoco_table_dropped_for_mujoco", "sweep", "[mujoco] left out of MuJoCo runs' keys",
             TASK, 'if plant == "simplified" and scenario.controller.startswith("snake_mj."):',
             'if scenario.controller.startswith("snake_mj."):', tests=SWEEP_TESTS),
    Mutation("convergence_on_simplified", "sweep", "a simplified task keeps --convergence", TASK,
             'conv = convergence and plant == "mujoco"', "conv = convergence", tests=SWEEP_TESTS),
    Mutation("step_error_first_difference", "sweep", "step error m(h) - m(h/2), without the 2",
             TASK, "2.0 * (v - w) if ok else None", "(v - w) if ok else None", tests=SWEEP_TESTS),
    # -- env rewards ----------------------------------------------------------------------------
    Mutation("reward_cross_track_margin", "envs", "cross-track reward margin 0.1 m, not 1 m", TASKS,
             '("cross_track", 0.05, 1.0)', '("cross_track", 0.05, 0.1)', tests=ENVS_TESTS),
    Mutation("reward_speed_bounds_x10", "envs", "speed reward bounds ±0.2 m/s, not ±0.02", TASKS,
             '("speed_error", 0.02, 0.2)', '("speed_error", 0.2, 0.2)', tests=ENVS_TESTS),
    Mutation("reward_sync_margin", "envs", "sync reward margin 0.1 m, not 1 m", TASKS,
             '("sync_error", 0.05, 1.0)', '("sync_error", 0.05, 0.1)', tests=ENVS_TESTS),
    Mutation("reward_min_over_robots", "envs", "reward the worst robot's, not the mean", TASKS,
             "return float(r.sum() / r.size)", "return float(r.min())", tests=ENVS_TESTS),
    Mutation("env_cross_track_from_py", "envs", "observed cross-track from p_y, not p̄_y", TASKS,
             "ct = s.py + self._eps * np.sin(s.theta) - self._y_path", "ct = s.py - self._y_path",
             tests=ENVS_TESTS),
    Mutation("env_heading_error_sign", "envs", "heading error θ + θ_los (LOS sign flipped)", TASKS,
             '"heading_error": s.theta + np.arctan(ct / self._look_ahead)',
             '"heading_error": s.theta - np.arctan(ct / self._look_ahead)', tests=ENVS_TESTS),
    Mutation("joint_action_bound_without_amplitude", "envs", "joint-level bound ±margin, not ±(α + margin)",
             TASKS, "np.full((n, k), physics.scenario.gait.amplitude + PHI_REF_MARGIN)",
             "np.full((n, k), PHI_REF_MARGIN)", tests=ENVS_TESTS),
    # -- the baseline ---------------------------------------------------------------------------
    Mutation("tolerances_x2", "baseline", "every tolerance in baseline.json doubled",
             "experiments/regression/baseline.json", transform=_scale_tolerances(2.0)),
    Mutation("tolerances_x10", "baseline", "every tolerance in baseline.json multiplied by 10",
             "experiments/regression/baseline.json", transform=_scale_tolerances(10.0)),
    Mutation("one_tolerance_widened", "baseline", "one tolerance widened 5x by hand",
             "experiments/regression/baseline.json", transform=_widen_one),
    Mutation("stale_value", "baseline", "one baseline value 1 % off", "experiments/regression/baseline.json",
             transform=_stale_value),
]


def tracked_copy(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True,
                           text=True).stdout.split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _env(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env.pop("PYTEST_ADDOPTS", None)
    return env


def run_pytest(tree: Path, marker: str, tests: tuple[str, ...] = ("tests",)
               ) -> tuple[bool, str, float]:
    """(caught, first failing test, seconds) of ``pytest -m marker`` on ``tests``."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                        "-m", marker, *tests], cwd=tree, env=_env(tree), capture_output=True, text=True)
    m = re.search(r"^(?:FAILED|ERROR) (\S+)", p.stdout, re.M)
    first = m.group(1) if m else ("(exit %d)" % p.returncode if p.returncode not in (0, 5) else "")
    return p.returncode not in (0, 5), first, time.perf_counter() - t0


def run_regress(tree: Path) -> tuple[bool, str, float]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "snake_mj.cli", "regress"], cwd=tree, env=_env(tree),
                       capture_output=True, text=True)
    _, sep, tail = p.stderr.partition("snake-mj: regression:")
    lines = [ln.split(" (")[0] for ln in tail.splitlines() if ln.strip()] if sep else []
    first = f"{lines[0]} (+{len(lines) - 1} more)" if lines else ("(exit %d)" % p.returncode
                                                                  if p.returncode else "")
    return p.returncode != 0, first, time.perf_counter() - t0


def audit(mutation: Mutation, full: bool, fast_only: bool = False) -> dict:
    with tempfile.TemporaryDirectory(prefix="snake_mj_mutant_") as tmp:
        tree = Path(tmp)
        tracked_copy(tree)
        target = tree / mutation.path
        target.write_text(mutation.apply(target.read_text(encoding="utf-8")), encoding="utf-8")
        row = {"name": mutation.name, "area": mutation.area, "what": mutation.what}
        row["fast"] = run_pytest(tree, "not slow", mutation.tests)
        row["regress"] = None if fast_only else run_regress(tree)
        if fast_only:
            row["slow"] = None
        elif full or not (row["fast"][0] or row["regress"][0]):
            row["slow"] = run_pytest(tree, "slow")
        else:
            row["slow"] = None
    row["caught"] = any(r and r[0] for r in (row["fast"], row["regress"], row["slow"]))
    return row


def _cell(r) -> str:
    if r is None:
        return "(not run)"
    caught, first, _ = r
    return first if caught else "passed"


def markdown(rows: list[dict]) -> str:
    lines = ["| mutation | area | what | fast suite | `snake-mj regress` | slow suite | verdict |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"`{r['name']}`", r["area"], r["what"], _cell(r["fast"]), _cell(r["regress"]),
                 _cell(r["slow"]), "caught" if r["caught"] else "**MISSED**"]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    n = sum(r["caught"] for r in rows)
    lines += ["", f"{n} of {len(rows)} mutations caught."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", help="comma-separated mutation names")
    ap.add_argument("--area", help="comma-separated areas (the mutations of these areas only)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--full", action="store_true", help="run the slow suite on every mutation")
    mode.add_argument("--fast-only", action="store_true",
                      help="run only the fast tests of each mutation's area")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    args = ap.parse_args(argv)
    chosen = MUTATIONS
    if args.only:
        names = set(args.only.split(","))
        unknown = names - {m.name for m in MUTATIONS}
        if unknown:
            print(f"--only: unknown mutation(s) {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        chosen = [m for m in MUTATIONS if m.name in names]
    if args.area:
        areas = set(args.area.split(","))
        unknown = areas - {m.area for m in MUTATIONS}
        if unknown:
            print(f"--area: unknown area(s) {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        chosen = [m for m in chosen if m.area in areas]
    rows = []
    for m in chosen:
        t0 = time.perf_counter()
        row = audit(m, args.full, args.fast_only)
        rows.append(row)
        print(f"{m.name:28s} {'caught' if row['caught'] else 'MISSED':7s} fast: {_cell(row['fast'])}; "
              f"regress: {_cell(row['regress'])}; slow: {_cell(row['slow'])} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    table = markdown(rows)
    print(table)
    if args.markdown:
        tmp = args.markdown.with_name(args.markdown.name + ".part")
        tmp.write_text("# Mutation audit\n\nLatest table of `python experiments/mutation_audit.py"
                       f"{' --full' if args.full else ''}{' --fast-only' if args.fast_only else ''}"
                       "` (see its docstring).\n\n" + table,
                       encoding="utf-8")
        tmp.replace(args.markdown)
    return 0 if all(r["caught"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
