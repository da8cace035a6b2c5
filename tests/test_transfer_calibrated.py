"""`snake-mj transfer --calibrated`: the third closed loop (MuJoCo under a calibrated
controller model), its columns, and the check that the calibrated file drives the same plant."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import snake_mj
from snake_mj import cli
from snake_mj.analysis.compare import RUNS3
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.simulation.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "experiments" / "paper_formation.toml"
DURATION = 3.0
MODEL = "\n[model]\nc_t = 0.9\nc_n = 3.3\nlambda2 = 30.0\n"


def _calibrated_file(tmp_path: Path, extra: str = "", text: str | None = None) -> Path:
    """paper_formation.toml with a hand-made calibrated [model] (and a new name)."""
    base = PAPER.read_text() if text is None else text
    path = tmp_path / "calibrated.toml"
    path.write_text(base.replace('name = "paper_formation"', 'name = "paper_formation-calibrated"')
                    + MODEL + extra)
    return path


@pytest.fixture(scope="module")
def calibrated_transfer(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("caltr")
    cal = _calibrated_file(tmp)
    out = tmp / "tr"
    rc = cli.main(["transfer", str(PAPER), "--calibrated", str(cal), "--duration", str(DURATION),
                   "--out", str(out), "--quiet"])
    return rc, cal, out


@pytest.mark.slow
def test_three_columns_and_summary(calibrated_transfer):
    rc, _, out = calibrated_transfer
    assert rc == 0
    data = json.loads((out / "transfer.json").read_text())
    assert data["completed"] == {k: True for k in RUNS3}
    row = data["metrics"]["robot1.rms_last_10s.cross_track"]
    assert set(row) == {*RUNS3, "difference", "difference_calibrated"}
    assert row["difference_calibrated"] == row["mujoco_calibrated"] - row["simplified"]
    assert data["controller_models"]["paper"] == {"c_t": 1.0, "c_n": 3.0, "lambda1": 0.5,
                                                  "lambda2": 20.0}
    assert data["controller_models"]["calibrated"] == {"c_t": 0.9, "c_n": 3.3, "lambda1": 0.5,
                                                       "lambda2": 30.0}
    # the calibrated controller changed the MuJoCo closed loop
    flat = data["metrics"]
    assert flat["robot2.mean_last_10s.lambda_dot"]["mujoco_calibrated"] != \
        flat["robot2.mean_last_10s.lambda_dot"]["mujoco"]
    assert flat["robot1.final.theta"]["mujoco_calibrated"] != flat["robot1.final.theta"]["mujoco"]
    summary = data["closed_loop"]
    assert [r["id"] for r in summary] == [1, 2, 3]
    for rb in summary:
        for k in RUNS3:
            e = rb[k]
            assert e["rms_cross_track"] == flat[f"robot{rb['id']}.rms_last_10s.cross_track"][k]
            assert e["rms_heading_err"] == flat[f"robot{rb['id']}.rms_last_10s.heading_err"][k]
            assert e["lambda_dot_gap"] == pytest.approx(
                e["mean_lambda_dot"] - rb["simplified"]["mean_lambda_dot"], abs=1e-12)
            assert e["startup_peak_lambda_dot"] > 1.0
        # the calibrated model (propulsion group (c_n - c_t)/c_t = 2.67, paper 2) predicts a
        # slower gait than the paper's, so the gap to its own prediction is the smaller one
        own = rb["mujoco_calibrated"]["lambda_dot_gap_to_own_model"]
        assert own > rb["mujoco_calibrated"]["lambda_dot_gap"]
    md = (out / "transfer.md").read_text()
    assert "| MuJoCo, calibrated model |" in md and "MuJoCo (calibrated)" in md
    assert "calibrated model: c_t = 0.9, c_n = 3.3, λ1 = 0.5, λ2 = 30" in md
    assert "start-up peak of \\|λ̇\\|" in md
    assert (out / "timeseries_mujoco_calibrated.npz").exists()
    assert (out / "timeseries_simplified_calibrated.npz").exists()
    assert len(list((out / "figures").glob("transfer_*.png"))) == 7


@pytest.mark.slow
def test_calibrated_run_equals_direct_simulate(calibrated_transfer):
    _, cal, out = calibrated_transfer
    sc = snake_mj.load(cal).replace(**{"simulation.duration": DURATION})
    direct = snake_mj.simulate(sc, plant="mujoco")
    saved = RunRecord.load(out / "timeseries_mujoco_calibrated.npz")
    np.testing.assert_array_equal(saved.get("lambda_dot"), direct.get("lambda_dot"))
    np.testing.assert_array_equal(saved["px"], direct["px"])
    data = json.loads((out / "transfer.json").read_text())
    want = flatten(compute_metrics(direct))
    for key, value in want.items():
        assert data["metrics"][key]["mujoco_calibrated"] == value, key
    peak = np.abs(direct.get("lambda_dot")[direct.t <= 5.0]).max(axis=0)
    assert [rb["mujoco_calibrated"]["startup_peak_lambda_dot"] for rb in data["closed_loop"]] \
        == list(peak)
    last = direct.t >= direct.t[-1] - 10.0 - 1e-9
    assert [rb["mujoco_calibrated"]["lambda_dot_std"] for rb in data["closed_loop"]] \
        == list(direct.get("lambda_dot")[last].std(axis=0))


@pytest.mark.parametrize("extra, field", [
    ("\n[mujoco]\nfriction = \"coulomb\"\n", "mujoco.friction"),
    ("", "robot.c_t"),
    ("", "formation.robots[1].offset_x"),
])
def test_other_plant_is_bad_input(tmp_path, capsys, extra, field):
    text = PAPER.read_text()
    if field == "robot.c_t":
        extra = "\n[robot]\nc_t = 0.9\n"
    if field == "formation.robots[1].offset_x":
        text = text.replace("offset_x = 1.0", "offset_x = 1.5")
    cal = _calibrated_file(tmp_path, extra, text)
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(PAPER), "--calibrated", str(cal), "--duration", "1",
                     "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{field} = " in err and str(cal) in err
    assert not out.exists()


def test_missing_calibrated_file_is_bad_input(tmp_path, capsys):
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(PAPER), "--calibrated", str(tmp_path / "none.toml"),
                     "--out", str(out), "--quiet"]) == 2
    assert "not found" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow
def test_without_calibrated_the_layout_is_two_plants(tmp_path):
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(PAPER), "--duration", "1", "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "transfer.json").read_text())
    assert set(data) == {"scenario", "duration_s", "completed", "failure", "wall_s", "metrics",
                         "mujoco_settings", "outcome"}
    assert data["completed"] == {"simplified": True, "mujoco": True}
    assert all(set(row) == {"simplified", "mujoco", "difference"}
               for row in data["metrics"].values())
    assert sorted(p.name for p in out.glob("*.npz")) == ["timeseries_mujoco.npz",
                                                          "timeseries_simplified.npz"]
    assert not (out / "calibrated.toml").exists()
    md = (out / "transfer.md").read_text()
    assert "| metric | simplified | MuJoCo | difference |" in md and "calibrated" not in md
