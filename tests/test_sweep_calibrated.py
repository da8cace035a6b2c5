"""Calibrated sweep variants (docs/sweeps.md *Calibrated variants*): ``calibrate`` gives the
controller, at every point, the model ``snake-mj calibrate`` identifies there; calibrations are
shared between the points and variants that read the same one, kept in ``rows/`` and reused by
``--resume``; a point whose calibration fails is not run (outcome ``calibration_failed``);
``plants`` restricts a variant to some plants; bad settings are exit 2 naming the field."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from snake_mj.cli import main
from snake_mj.core.params import ConfigError
from snake_mj.studies import calibrate as C
from snake_mj.studies.sweep import calibrated as K
from snake_mj.studies.sweep import spec as S
from snake_mj.studies.sweep.engine import plan, run_sweep
from snake_mj.studies.sweep.keys import assign
from snake_mj.studies.sweep.table import read_table

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "experiments" / "paper_formation.toml"
CAL_S = 3.0   # calibration experiments [s]: short, enough for the fit's block means

SWEEP = f"""
    duration = 2.0
    [[variant]]
    name = "calibrated"
    calibrate = {{ at = {{ "formation.v_d" = 0.2 }}, duration = {CAL_S} }}
    plants = ["mujoco"]
    [[variant]]
    name = "cal_soft"
    calibrate = {{ at = {{ "formation.v_d" = 0.2 }}, duration = {CAL_S} }}
    set = {{ "startup.ramp_time" = 10.0 }}
    plants = ["mujoco"]
    [[axis]]
    key = "formation.v_d"
    values = [0.15, 0.2]
    [[axis]]
    key = "gait.amplitude"
    values = [0.0, 0.045]
"""


def write(tmp_path: Path, body: str, name: str = "c") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'scenario = "{FORMATION}"\n' + textwrap.dedent(body), encoding="utf-8")
    return path


def spec_of(body: str) -> S.SweepSpec:
    import tomllib
    return S.from_dict(tomllib.loads(f'scenario = "{FORMATION}"\n' + textwrap.dedent(body)))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("calibrated")
    path = write(tmp, SWEEP)
    spec = S.load_sweep(path)
    result = run_sweep(spec, out=tmp / "out", workers=2)
    return spec, result, tmp


def test_the_plan_shares_one_calibration_per_robot_and_runs_calibrated_variants_on_mujoco_only():
    tasks = plan(spec_of(SWEEP))
    by_variant = {}
    for t in tasks:
        by_variant.setdefault(t.variant, set()).add(t.plant)
    assert by_variant == {"paper": {"simplified", "mujoco"}, "calibrated": {"mujoco"},
                          "cal_soft": {"mujoco"}}
    jobs = {t.calibration.key for t in tasks if t.calibration is not None}
    # two robots (amplitude 0 and 0.045), each calibrated at v_d = 0.2 for both speeds and
    # both calibrated variants (the soft start is not read by the open-loop calibration)
    assert len(jobs) == 2
    assert all(t.calibration is None for t in tasks if t.variant == "paper")
    # a calibrated task's key names its calibration: the same scenario uncalibrated is another run
    assert len({t.key for t in tasks}) == len(tasks) == 16


def test_calibrated_rows_carry_the_model_identify_gives_at_the_design_speed(swept):
    spec, result, _ = swept
    rows = result.rows
    cal = [r for r in rows if r["variant"] in ("calibrated", "cal_soft")
           and r["axis.gait.amplitude"] == 0.045]
    assert len(cal) == 4 and all(r["status"] != "error" for r in cal)
    point = next(p for p in S.points(spec, spec.variants[1]) if p.values["gait.amplitude"] == 0.045)
    how = spec.variants[1].calibrate
    ident = C.identify(K.calibration_scenario(point.scenario, how, assign), duration=CAL_S)
    for r in cal:
        for n, v in ident.model().items():
            assert r[f"calibrated.{n}"] == v, (r["variant"], r["point"], n)
    assert ident.model()["c_n"] != 3.0   # a fitted value, not the paper's


def test_a_point_whose_calibration_fails_is_not_run(swept):
    _, result, _ = swept
    failed = [r for r in result.rows if r["variant"] in ("calibrated", "cal_soft")
              and r["axis.gait.amplitude"] == 0.0]
    assert len(failed) == 4
    for r in failed:
        assert (r["status"], r["outcome"], r["failure_signal"]) == ("failed", "calibration_failed",
                                                                    "calibration")
        assert "gait.amplitude" in r["failure"]
    # the baseline's run of the same point does run
    assert all(r["status"] == "completed" for r in result.rows
               if r["variant"] == "paper" and r["axis.gait.amplitude"] == 0.0)


def test_resume_reuses_the_calibrations(swept):
    spec, _, tmp = swept
    rows_dir = tmp / "out" / "rows"
    files = sorted(rows_dir.glob("calibration-*.parquet"))
    assert len(files) == 2
    stamps = [f.stat().st_mtime_ns for f in files]
    again = run_sweep(spec, out=tmp / "out", workers=1, resume=True)
    assert again.ran == 0
    assert [f.stat().st_mtime_ns for f in files] == stamps
    report = (tmp / "out" / "envelope.md").read_text(encoding="utf-8")
    assert "`[model]` calibrated on MuJoCo at each point with `formation.v_d` = 0.2" in report
    assert "| cal_soft | simplified |" not in report   # a variant's table lists its plants only


@pytest.mark.parametrize("body, message", [
    ('calibrate = "yes"', "sweep.variant[0] (v).calibrate = 'yes': expected true, false or a table"),
    ("calibrate = { duration = 0.0 }", "sweep.variant[0] (v).calibrate.duration = 0.0: allowed range is"),
    ("calibrate = { at = { \"robot.nope\" = 1 } }", "robot.nope"),
    ("calibrate = { when = 1 }", "sweep.variant[0] (v).calibrate.when: unknown key"),
    ('plants = ["servo"]', "sweep.variant[0] (v).plants = ['servo']: a list of distinct plants"),
])
def test_bad_calibrated_variants_are_one_error_naming_the_field(body, message):
    text = f"""
        [[variant]]
        name = "v"
        {body}
        [[axis]]
        key = "robot.n_links"
        values = [6]
    """
    with pytest.raises(ConfigError) as err:
        spec_of(text)
    assert message in str(err.value)


def test_the_baseline_cannot_calibrate(tmp_path, capsys):
    path = write(tmp_path, """
        [[variant]]
        name = "paper"
        baseline = true
        calibrate = true
        [[axis]]
        key = "robot.n_links"
        values = [6]
    """)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "calibrate, plants and convergence belong to the other variants" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
