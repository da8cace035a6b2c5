"""`snake-mj calibrate`: the MuJoCo calibration study writes its files, a loadable calibrated
scenario that differs from the input only in [model], the same report twice, and refuses to
overwrite a user's file."""

from __future__ import annotations

import json
import math
import re

import pytest

from snake_mj import cli
from snake_mj.analysis import calibration as cal
from snake_mj.core import config as cfg
from snake_mj.studies import calibrate
from snake_mj.studies.calibrate_closed_loop import MODELS

from conftest import EXPERIMENTS

SCENARIO = EXPERIMENTS / "paper_formation.toml"
SHORT = "4"
"""Seconds per experiment in these tests (the full study uses 24)."""
CLOSED_LOOP = "20"
"""Seconds of the closed-loop check in these tests (the full study: the scenario's 60)."""


def _run(out, *extra) -> int:
    return cli.main(["calibrate", str(SCENARIO), "--duration", SHORT, "--closed-loop",
                     CLOSED_LOOP, "--out", str(out), "--quiet", *extra])


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "a"
    assert _run(out) == 0
    return out


def _without_timings(path):
    data = json.loads(path.read_text())
    data.pop("timings")
    return data


@pytest.mark.slow
def test_calibrate_writes_a_calibrated_scenario_and_the_report(first):
    for name in calibrate.FILES + ["manifest.json"]:
        assert (first / name).is_file(), name
    assert (first / calibrate.FIGURE).stat().st_size > 10_000
    data = json.loads((first / "calibration.json").read_text())
    original = cfg.load(SCENARIO)
    calibrated = cfg.load(first / "calibrated.toml")
    assert calibrated.robot == original.robot                    # the plant is unchanged
    assert calibrated.replace(model=cfg.ModelConfig()) == original   # only [model] differs
    model = calibrated.controller_model()
    for n in ("c_t", "c_n", "lambda1", "lambda2"):
        assert getattr(model, n) == pytest.approx(data["estimate"][n], rel=1e-12)
    assert calibrated.model != cfg.ModelConfig()
    assert data["paper"] == {"c_t": 1.0, "c_n": 3.0, "lambda1": 0.5, "lambda2": 20.0}
    # every parameter is fitted or fixed with a reason
    assert set(data["free"]) | set(data["fixed"]) == set(data["parameters"])
    assert set(data["fixed_reasons"]) == set(data["fixed"])
    assert all("cannot separate" in why for why in data["fixed_reasons"].values())
    f = len(data["free"])
    assert len(data["correlation"]["matrix"]) == f and len(data["singular_values"]) == f
    assert len(data["residuals"]) == len(calibrate.FIT_POINTS)
    held = data["held_out"]
    assert len(held) == len(calibrate.HELD_OUT_POINTS)
    goal = [h for h in held if h["goal"]]
    assert {h["turning"] for h in goal} == {True, False}
    for h in held:
        for who in ("paper", "calibrated"):
            m = h["models"][who]
            assert math.isfinite(m["vt_error_pct"])
            assert (m["v_theta_error_pct"] is None) == (not h["turning"])
    # the fit ran on the MuJoCo plant: the calibration moves the model towards it
    straight = next(h for h in goal if not h["turning"])["models"]
    assert abs(straight["calibrated"]["vt_error_pct"]) < abs(straight["paper"]["vt_error_pct"])
    md = (first / "calibration.md").read_text()
    assert "What the data cannot separate" in md and "Held-out" in md
    # the heading sway, fitted to the same runs
    sway = data["sway"]
    assert sway["identifiable"] and sway["explained"] > 0.99
    assert data["simplified_robot"] == {**data["estimate"], **sway["estimate"]}
    assert len(sway["held_out"]) == len(held)
    # the closed-loop check: every run of the scenario, three models, per robot, in the report
    cl = data["closed_loop"]
    assert cl["duration_s"] == float(CLOSED_LOOP) and set(cl["errors"]) == set(MODELS)
    runs = cl["runs"]
    assert all("means" in r for r in runs.values())
    for name in MODELS:
        ref = runs["mujoco_paper" if name == "paper" else "mujoco_calibrated"]["means"]
        e = cl["errors"][name]
        assert e["lambda_dot_pct"] == pytest.approx(
            [100 * (a / b - 1) for a, b in zip(runs[name]["means"]["lambda_dot"], ref["lambda_dot"])])
        assert len(e["vt_pct"]) == len(e["cross_track_m"]) == 3
        assert " / ".join(f"{x:+.1f} %" for x in e["lambda_dot_pct"]) in md
    assert "## Heading sway" in md and "## Closed loop" in md
    for n in data["fixed"]:
        assert f"**{n}** held at" in md
    assert set(data["fixed"]) >= set(calibrate.PRIOR_FIXED)


@pytest.mark.slow
def test_calibrate_is_deterministic(first, tmp_path):
    out = tmp_path / "b"
    assert _run(out) == 0
    again, before = out / "calibration.json", first / "calibration.json"
    assert _without_timings(again) == _without_timings(before)
    assert (out / "calibrated.toml").read_text() == (first / "calibrated.toml").read_text()
    assert (out / "calibration.md").read_text() == (first / "calibration.md").read_text()


def test_calibrate_refuses_a_users_file_and_bad_input(tmp_path, capsys):
    out = tmp_path / "c"
    out.mkdir()
    (out / "calibration.md").write_text("my notes\n")
    assert _run(out) == 2
    assert "calibration.md exists" in capsys.readouterr().err
    assert (out / "calibration.md").read_text() == "my notes\n"
    assert sorted(p.name for p in out.iterdir()) == ["calibration.md"]
    assert cli.main(["calibrate", str(SCENARIO), "--duration", "-1", "--out",
                     str(tmp_path / "d")]) == 2
    assert cli.main(["calibrate", str(tmp_path / "missing.toml")]) == 2
    assert not (tmp_path / "d").exists()
    capsys.readouterr()
    assert cli.main(["calibrate", str(SCENARIO), "--closed-loop", "5", "--out",
                     str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "--closed-loop = 5" in err and "allowed range is 0" in err and err.count("\n") == 1
    assert not (tmp_path / "e").exists()


@pytest.mark.slow
def test_the_full_calibration_predicts_held_out_runs_at_the_operating_amplitude(tmp_path):
    """The issue's goal (about a minute): calibrated steady v_t within 3 %, turning within 5 % on
    the held-out runs at the operating amplitude, where the paper's values miss by far more."""
    study = calibrate.run_calibration(cfg.load(SCENARIO), out=tmp_path / "full")
    goal = [h for h in study.data["held_out"] if h["goal"]]
    assert len(goal) == 2
    for h in goal:
        cal, paper = h["models"]["calibrated"], h["models"]["paper"]
        assert abs(cal["vt_error_pct"]) < 3 and abs(paper["vt_error_pct"]) > 20
        if h["turning"]:
            assert abs(cal["v_theta_error_pct"]) < 5 and abs(paper["v_theta_error_pct"]) > 40
    assert study.data["fixed"] == {"c_t": 1.0, "lambda1": 0.5}
    assert all(x["identifiable"] for x in study.data["directions"])
    # the closed loop (issue: within 5 % of MuJoCo's mean λ̇ and v_t under the calibrated
    # controller): c_n, λ2 alone need about 12 % more gait frequency; with the sway, not
    err = study.data["closed_loop"]["errors"]
    assert all(x > 8 for x in err["calibrated"]["lambda_dot_pct"])
    for name in ("calibrated", "calibrated_sway"):
        assert all(abs(x) < 1 for x in err[name]["vt_pct"])
    assert all(abs(x) < 5 for x in err["calibrated_sway"]["lambda_dot_pct"])


def test_a_duration_too_short_for_the_design_names_duration_and_its_range(tmp_path, capsys):
    """Once a gait-period message about an 'experiment omega'; now --duration and the range this
    scenario allows (found by the probe run, which is the same for every shorter duration), whose
    low end is the shortest duration that gives the design its block means."""
    out = tmp_path / "short"
    assert cli.main(["calibrate", str(SCENARIO), "--duration", "0.5", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    m = re.search(r"--duration = 0\.5: allowed range is \[([0-9.]+), 1e\+06\] for "
                  r"paper_formation", err)
    assert m and err.count("\n") == 1 and "experiment omega" not in err, err
    assert not out.exists()
    shortest = float(m.group(1))
    sc = cfg.load(SCENARIO)
    with pytest.raises(cfg.ConfigError, match=rf"allowed range is \[{m.group(1)}, "):
        calibrate.calibration_design(sc, duration=shortest - sc.simulation.dt)
    design = calibrate.calibration_design(sc, duration=shortest)
    burn_in = calibrate.default_burn_in(shortest)
    e = min(design.fit + design.held_out, key=lambda e: e.omega)
    t, blocks = cal.block_means(cal.run_experiment(e), e, burn_in)   # the slowest has one block
    assert len(t) == 1
