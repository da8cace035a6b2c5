"""Safe output: an interrupted or diverged run leaves a closed, readable recording and the
metrics of what ran, no half-written video (a diverged run's video, rendered from its record,
says where and why it stopped; an interrupted run gets none), and the output directory holds
one run's files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from snake_mj import cli
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "experiments" / "paper_formation.toml")


def _break_plant_at(monkeypatch, t_stop: float, exc_factory):
    original = SimplifiedPlant.step

    def step(self, command, dt):
        if self.time >= t_stop:
            raise exc_factory(self.time)
        return original(self, command, dt)

    monkeypatch.setattr(SimplifiedPlant, "step", step)


@pytest.mark.parametrize("kind", ["interrupt", "diverge"])
def test_failed_run_keeps_what_ran(tmp_path, monkeypatch, capsys, kind):
    if kind == "interrupt":
        _break_plant_at(monkeypatch, 1.0, lambda t: KeyboardInterrupt())
    else:
        _break_plant_at(monkeypatch, 1.0, lambda t: PlantDiverged(t, "test signal", "forced"))
    out = tmp_path / "run"
    code = cli.main(["run", CONFIG, "--duration", "3", "--out", str(out), "--quiet",
                     "--no-figures", "--video"])
    assert code == 1
    err = capsys.readouterr().err
    assert ("interrupted" in err) if kind == "interrupt" else ("test signal" in err and "t = 1.0" in err)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["failure"]
    assert metrics["duration_s"] == pytest.approx(1.0, abs=0.011)
    rec = RunRecord.load(out / "timeseries.npz")
    assert len(rec.t) == 101 and np.isfinite(rec["vt"]).all()
    # the recording is closed and readable; the video: none when interrupted, a complete one
    # of what ran when it diverged (its captions say where and why: test_video_captions.py)
    from snake_mj.presentation.rrd import read_scalars
    assert (out / "run.rrd").stat().st_size > 0
    _, _, values = read_scalars(out / "run.rrd", "robots/1/speed/vt")
    np.testing.assert_allclose(np.ravel(values), rec["vt"][:, 0])
    assert (out / "video.mp4").exists() == (kind == "diverge")
    if kind == "diverge":
        manifest = json.loads((out / "manifest.json").read_text())
        assert "video.mp4" in manifest["files"]
    assert not list(out.glob("*.part*"))


def test_a_later_run_replaces_the_earlier_runs_files_and_nothing_else(tmp_path):
    out = tmp_path / "run"
    args = ["run", CONFIG, "--duration", "1", "--out", str(out), "--quiet", "--no-video"]
    assert cli.main(args) == 0
    assert (out / "run.rrd").exists() and list((out / "figures").glob("*.png"))
    (out / "notes.txt").write_text("mine")            # a user's own file beside the run
    assert cli.main(args[:-1] + ["--no-video", "--no-rrd", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "notes.txt",
                                                      "scenario.toml", "timeseries.npz"]
    assert (out / "notes.txt").read_text() == "mine"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files"] == ["scenario.toml", "timeseries.npz", "metrics.json"]


def test_no_progress_bar_when_not_a_terminal(tmp_path, capsys):
    assert cli.main(["run", CONFIG, "--duration", "2", "--out", str(tmp_path / "o"),
                     "--no-video", "--no-rrd", "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert "sim s" not in captured.err               # tqdm's bar would write here
    assert "robot" in captured.out                   # the summary table still prints


@pytest.mark.parametrize("argv, needle", [
    (["run", CONFIG, "--camera", "side"], "--camera"),
    (["run", CONFIG, "--size", "10x10"], "--size"),
    (["run", CONFIG, "--fps", "0"], "--fps"),
    (["demo", "--duration", "-1"], "--duration"),
])
def test_bad_output_arguments_exit_2(tmp_path, capsys, argv, needle):
    out = tmp_path / "never"
    assert cli.main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not out.exists()
