"""The regression harness: the committed baseline holds, runs are deterministic, and the
harness catches real regressions (naming the metric) while the unperturbed run passes."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from snake_mj.analysis import regress

from snake_mj import cli

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "experiments" / "regression"
BASELINE = CASES / "baseline.json"


@pytest.fixture(scope="module")
def baseline():
    return regress.load_baseline(BASELINE)


def _case(name):
    return regress.load_case(CASES / f"{name}.toml")


def test_every_case_has_a_baseline_made_with_recorded_versions(baseline):
    names = {c.name for c in regress.load_cases(CASES)}
    assert names == set(baseline["cases"])
    assert {"python", "numpy", "mujoco", "snake_mj"} <= set(baseline["versions"])
    assert baseline["tolerance_rule"] == regress.TOLERANCE_RULE


def test_every_tolerance_is_what_its_recorded_measurement_gives(baseline):
    """A tolerance edited by hand (widened, narrowed) no longer matches the measurement it
    records; --check-tolerances (below) re-measures the measurements themselves."""
    gated = 0
    for name, case in baseline["cases"].items():
        for key, ref in case["metrics"].items():
            if ref["value"] is None:
                continue
            m = ref["measured"]
            assert ref["abs_tol"] == max(regress.TOL_FACTOR * m["half_step_change"], regress.ABS_FLOOR), (name, key)
            assert ref["rel_tol"] == max(regress.TOL_FACTOR * m["perturbed_rel_change"], regress.REL_FLOOR), (name, key)
            tol = ref["abs_tol"] + ref["rel_tol"] * abs(ref["value"])
            loose = tol > regress.GATE_FRACTION * abs(ref["value"]) and tol > regress.REL_FLOOR
            assert ref["gated"] == (not loose), (name, key)
            assert ref["gated"] or "why_not_gated" in ref
            gated += ref["gated"]
    assert gated >= 250


def _inflated(tmp_path, factor, cases=None):
    import json
    data = json.loads(BASELINE.read_text())
    for name, case in data["cases"].items():
        if cases is None or name in cases:
            for ref in case["metrics"].values():
                ref["abs_tol"] *= factor
                ref["rel_tol"] *= factor
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(data))
    return path


def test_check_tolerances_passes_on_the_committed_baseline_and_fails_on_inflated_ones(tmp_path, capsys):
    argv = ["regress", "--scenarios", str(CASES), "--only", "simplified_single", "--check-tolerances"]
    assert cli.main(argv + ["--baseline", str(BASELINE)]) == 0, capsys.readouterr().out
    capsys.readouterr()
    assert cli.main(argv + ["--baseline", str(_inflated(tmp_path, 2.0))]) == 1
    out = capsys.readouterr()
    assert "robot1.rms_last_10s.heading_err" in out.out and "re-measure" in out.err


def test_a_tolerance_part_that_gates_nothing_is_not_compared(monkeypatch):
    """A value at round-off (1e-18) has a noisy relative change, but its tolerance is the
    absolute floor: only the part that makes the tolerance is compared."""
    def ref(value, abs_tol, rel_tol):
        return {"value": value, "abs_tol": abs_tol, "rel_tol": rel_tol}

    measured = {"tiny": ref(1e-18, 1e-9, 0.5), "plain": ref(2.0, 1e-9, 1e-3)}
    monkeypatch.setattr(regress, "measure_case", lambda case: measured)
    case = _case("simplified_single")

    def rows(committed):
        base = {"cases": {case.name: {"metrics": committed}}}
        return {(r.metric, r.kind): r.failed for r in regress.check_tolerances([case], base)}

    same = rows({"tiny": ref(1e-18, 1e-9, 5.0), "plain": ref(2.0, 1e-9, 1e-3)})
    # tiny's rel_tol x10 gates nothing, nor does plain's abs_tol; the parts that gate agree
    assert same == {("tiny", "abs_tol"): False, ("plain", "rel_tol"): False}
    wide = rows({"tiny": ref(1e-18, 1e-8, 0.5), "plain": ref(2.0, 1e-9, 4e-3)})
    assert wide == {("tiny", "abs_tol"): True, ("plain", "rel_tol"): True}


@pytest.mark.slow
def test_every_committed_tolerance_is_re_measured(capsys):
    """Each case's tolerances re-measured: a baseline inflated by hand (values and recorded
    measurements alike) fails here."""
    code = cli.main(["regress", "--scenarios", str(CASES), "--baseline", str(BASELINE),
                     "--check-tolerances"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"{sum(1 for _ in CASES.glob('*.toml'))} scenarios re-measured" in out


@pytest.mark.slow
def test_baseline_holds(capsys):
    """What CI enforces: the same as `snake-mj regress`."""
    code = cli.main(["regress", "--scenarios", str(CASES), "--baseline", str(BASELINE)])
    out = capsys.readouterr().out
    print(out)
    assert code == 0, out


@pytest.mark.parametrize("name", ["simplified_triangle", "mujoco_viscous_single"])
def test_runs_are_deterministic(name):
    case = _case(name)
    assert regress.run_metrics(case) == regress.run_metrics(case)


def _failures(case, baseline):
    rows = regress.check([case], baseline)
    return {r.metric for r in rows if r.failed}


def test_unperturbed_cases_pass(baseline):
    for name in ("simplified_single", "simplified_triangle", "mujoco_viscous_single"):
        assert _failures(_case(name), baseline) == set(), name


def test_halved_heading_gain_is_caught(baseline):
    case = _case("simplified_single")
    sc = case.scenario.replace(**{"gains.k_theta": case.scenario.gains.k_theta / 2})
    failed = _failures(replace(case, scenario=sc), baseline)
    assert "robot1.rms_last_10s.heading_err" in failed or "robot1.rms_last_10s.cross_track" in failed, failed


def test_wrong_formation_sign_is_caught(baseline):
    case = _case("simplified_triangle")
    sc = case.scenario.replace(controller="perturbed_controllers:WrongSignFormation")
    failed = _failures(replace(case, scenario=sc), baseline)
    assert "formation.max_abs_sync_err_final" in failed
    assert any(m.endswith("sync_err") for m in failed)


def test_detuned_joint_map_is_caught(baseline):
    case = _case("mujoco_viscous_single")
    length = case.scenario.robot.link_length * 1.3
    sc = case.scenario.replace(**{"mujoco.joint_map_length": length})
    failed = _failures(replace(case, scenario=sc), baseline)
    assert failed, "a 30 % detuned joint map went unnoticed"


def test_an_improvement_fails_the_gate_until_accepted(baseline, monkeypatch, capsys):
    """The ratchet: a metric definition that lowers every error (as a broken one might) is not
    waved through as an improvement; --lenient lets it pass for local use."""
    from snake_mj.analysis import metrics as metrics_mod

    real = metrics_mod.compute_metrics

    def lowered(record):
        m = real(record)
        for r in m["robots"]:
            r["rms_last_10s"] = {k: 0.75 * v for k, v in r["rms_last_10s"].items()}
        return m

    monkeypatch.setattr(regress, "compute_metrics", lowered)
    argv = ["regress", "--scenarios", str(CASES), "--baseline", str(BASELINE), "--only", "simplified_single"]
    assert cli.main(argv) == 1
    out = capsys.readouterr()
    assert "IMPROVED" in out.out
    assert "simplified_single:robot1.rms_last_10s.heading_err improved" in out.err
    assert "--update" in out.err
    assert cli.main(argv + ["--lenient"]) == 0
    rows = regress.check([_case("simplified_single")], baseline, lenient=True)
    assert {r.verdict for r in rows if r.metric.startswith("robot1.rms_last_10s.")} >= {"improved"}


def test_ungated_metrics_are_listed_as_such(baseline):
    rows = regress.compare_case("mujoco_viscous_triangle", baseline["cases"]["mujoco_viscous_triangle"],
                                {k: (v["value"] or 0.0) * 3.0 for k, v in
                                 baseline["cases"]["mujoco_viscous_triangle"]["metrics"].items()})
    verdicts = {r.metric: r.verdict for r in rows}
    assert verdicts["robot1.final.lambda_dot"] == "not gated"
    assert verdicts["robot1.mean_last_10s.lambda_dot"] == "CHANGED"


def test_cli_names_the_regressed_metric_and_exits_1(tmp_path, capsys, baseline):
    # a baseline whose heading error for the single robot is far better than reality
    import json
    data = json.loads(BASELINE.read_text())
    ref = data["cases"]["simplified_single"]["metrics"]["robot1.rms_last_10s.heading_err"]
    ref["value"] = ref["value"] / 100.0
    ref["abs_tol"] = ref["rel_tol"] = 0.0
    bad = tmp_path / "baseline.json"
    bad.write_text(json.dumps(data))
    code = cli.main(["regress", "--scenarios", str(CASES), "--baseline", str(bad),
                     "--only", "simplified_single"])
    captured = capsys.readouterr()
    assert code == 1
    assert "simplified_single:robot1.rms_last_10s.heading_err regressed" in captured.err
    assert "REGRESSED" in captured.out


def test_update_rewrites_and_prints_the_diff(tmp_path, capsys):
    scen = tmp_path / "cases"
    scen.mkdir()
    text = (CASES / "simplified_single.toml").read_text().replace("duration = 30.0", "duration = 2.0")
    (scen / "short.toml").write_text(text.replace('name = "simplified_single"', 'name = "short"'))
    assert cli.main(["regress", "--scenarios", str(scen), "--update"]) == 0
    out = capsys.readouterr().out
    assert "+ short robot1.final.cross_track" in out
    assert cli.main(["regress", "--scenarios", str(scen)]) == 0


@pytest.mark.parametrize("argv, needle", [
    (["regress", "--only", "nope"], "--only"),
    (["regress", "--scenarios", "/nonexistent"], "--scenarios"),
    (["regress", "--baseline", "/nonexistent.json"], "--baseline"),
])
def test_bad_regress_arguments_exit_2(capsys, argv, needle):
    assert cli.main(argv) == 2
    assert needle in capsys.readouterr().err
