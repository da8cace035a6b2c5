"""The regression harness: the committed baseline holds, runs are deterministic, and the
harness catches real regressions (naming the metric) while the unperturbed run passes."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from snake_mj import cli, regress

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
    for case in baseline["cases"].values():
        for ref in case["metrics"].values():
            assert ref["abs_tol"] >= 0 and ref["rel_tol"] >= regress.REL_FLOOR or ref["value"] is None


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
    assert "simplified_single:robot1.rms_last_10s.heading_err" in captured.err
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
