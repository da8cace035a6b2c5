"""The ``snake-mj`` command line (``snake_mj.cli.main``): exit codes, the files a run writes,
the metrics.json contract, and that bad input writes nothing."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import run_gait_command
from snake_mj.core import config as cfg
from snake_mj.cli import build_parser, main

METRICS_TOP = {"scenario", "plant", "duration_s", "dt_s", "wall_s", "realtime_factor", "robots",
               "formation"}
ROBOT_KEYS = {"id", "y_path", "final", "rms_last_10s", "mean_last_10s", "max_abs"}
FINAL = {"px", "py", "theta", "vt", "vt_ref", "lambda_dot", "phi_o", "cross_track", "pt_err",
         "sync_err"}
RMS = {"joint_err", "heading_err", "cross_track", "vt_err", "sync_err"}
MEAN = {"vt", "cross_track", "sync_err"}
MAX_ABS = {"phi_o", "joint_err_after_5s"}


def _sink_flags() -> list[str]:
    """Flags that switch off the optional sinks (video, recording, figures) where the run
    command has them: this suite is about the metrics/arrays/config contract."""
    try:
        run = build_parser()._subparsers._group_actions[0].choices["run"]
        known = {s for a in run._actions for s in a.option_strings}
    except (AttributeError, IndexError, KeyError):     # argparse internals changed
        known = {"--quiet"}
    return [f for f in ("--no-video", "--no-rrd", "--no-figures", "--quiet") if f in known]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, experiments_dir):
    out = tmp_path_factory.mktemp("cli") / "run"
    code = main(["run", str(experiments_dir / "paper_formation.toml"), "--plant", "simplified",
                 "--duration", "5", "--out", str(out), *_sink_flags()])
    return code, out


def test_run_exits_0_and_writes_the_three_files(run_dir):
    code, out = run_dir
    assert code == 0
    for name in ("metrics.json", "timeseries.npz", "scenario.toml"):
        assert (out / name).is_file(), name
    assert not list(out.glob("*.part"))               # atomic writes left no temporaries


def test_metrics_json_contract(run_dir):
    _, out = run_dir
    m = json.loads((out / "metrics.json").read_text())
    assert METRICS_TOP <= set(m)
    assert m["scenario"] == "paper_formation" and m["plant"] == "simplified"
    assert m["duration_s"] == pytest.approx(5.0) and m["dt_s"] == pytest.approx(0.01)
    assert m["wall_s"] > 0 and m["realtime_factor"] > 0
    assert m["realtime_factor"] == pytest.approx(m["duration_s"] / m["wall_s"], rel=1e-6)
    assert [r["id"] for r in m["robots"]] == [1, 2, 3]
    assert [r["y_path"] for r in m["robots"]] == [1.0, 0.0, -1.0]
    for r in m["robots"]:
        assert ROBOT_KEYS <= set(r)
        assert FINAL <= set(r["final"])
        assert RMS <= set(r["rms_last_10s"])
        assert MEAN <= set(r["mean_last_10s"])
        assert MAX_ABS <= set(r["max_abs"])
        for group in ("final", "rms_last_10s", "mean_last_10s", "max_abs"):
            for key, v in r[group].items():
                assert isinstance(v, float) and math.isfinite(v), (group, key, v)
    assert set(m["formation"]) >= {"max_abs_sync_err_final"}
    sync = [abs(r["final"]["sync_err"]) for r in m["robots"]]
    assert m["formation"]["max_abs_sync_err_final"] == pytest.approx(max(sync))


def test_metrics_agree_with_the_timeseries(run_dir):
    _, out = run_dir
    m = json.loads((out / "metrics.json").read_text())
    with np.load(out / "timeseries.npz", allow_pickle=False) as z:
        t = z["t"]
        assert t[0] == 0.0 and t[-1] == pytest.approx(5.0) and len(t) == 501
        for name in ("px", "py", "theta", "vt", "vt_ref", "phi", "cross_track", "sync_err"):
            assert name in z.files, name
            assert z[name].shape[:2] == (len(t), 3)
        assert z["phi"].shape == (len(t), 3, 9)
        for j, r in enumerate(m["robots"]):
            assert r["final"]["px"] == pytest.approx(float(z["px"][-1, j]))
            assert r["final"]["cross_track"] == pytest.approx(float(z["cross_track"][-1, j]))
            late = t >= t[-1] - 10.0 - 1e-9
            assert r["rms_last_10s"]["heading_err"] == pytest.approx(
                float(np.sqrt(np.mean(z["heading_err"][late, j] ** 2))))
            assert r["max_abs"]["phi_o"] == pytest.approx(float(np.abs(z["phi_o"][:, j]).max()))


def test_summary_names_the_window_its_statistics_used(run_dir):
    """The 5 s run's rms is over all of it (the window is the last 10 s or the whole run)."""
    from snake_mj.analysis.metrics import summary_table

    _, out = run_dir
    m = json.loads((out / "metrics.json").read_text())
    text = summary_table(m)
    assert "heading_err is the rms over the whole 5 s run" in text and "10 s" not in text
    assert "rms over the last 10 s" in summary_table({**m, "duration_s": 12.0})


def _files(out) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


@pytest.mark.parametrize("command", ["run", "gait"])
def test_the_wrote_list_names_every_file(command, tmp_path, capsys, experiments_dir):
    """What a command says it wrote is what its directory holds, manifest.json included."""
    out = tmp_path / command
    if command == "run":
        argv = ["run", str(experiments_dir / "paper_formation.toml"), "--plant", "simplified",
                *(f for f in _sink_flags() if f != "--quiet")]
    else:
        argv = ["gait", str(experiments_dir / "paper_single.toml"), "--plant", "simplified",
                "--amplitude", "0.045", "--phase", "40", "--omega", "10"]
    assert main([*argv, "--duration", "0.3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    if command == "run":
        lines = text.split(f"wrote {out}/:\n", 1)[1].splitlines()
        listed = {Path(line.strip()).relative_to(out).as_posix() for line in lines}
    else:
        (line,) = [t for t in text.splitlines() if t.startswith(f"wrote {out}/ (")]
        listed = set(line.split(" (", 1)[1].removesuffix(")").split(", "))
    assert "manifest.json" in listed
    assert listed == _files(out)


def test_written_scenario_reloads_to_the_run(run_dir, paper_formation):
    _, out = run_dir
    sc = cfg.load(out / "scenario.toml")
    assert sc == paper_formation.replace(**{"simulation.duration": 5.0})


# --------------------------------------------------------------------------------------------
# Bad input: exit 2, one message on stderr, nothing written
# --------------------------------------------------------------------------------------------


def _bad(tmp_path, capsys, argv_tail, config_text=None, config=None):
    out = tmp_path / "out"
    if config is None:
        config = tmp_path / "bad.toml"
        config.write_text(config_text or "", encoding="utf-8")
    code = main([argv_tail[0], str(config), *argv_tail[1:], "--out", str(out)])
    captured = capsys.readouterr()
    return code, captured, out


BAD_RUNS = [
    ("unknown plant", ["run", "--plant", "bogus"], None, "bogus"),
    ("negative duration", ["run", "--duration", "-5"], None, "--duration"),
    ("zero duration", ["run", "--duration", "0"], None, "--duration"),
    ("nan duration", ["run", "--duration", "nan"], None, "--duration"),
    ("bad TOML value", ["run"], "[robot]\nlink_mass = -1.0\n", "robot.link_mass"),
    ("TOML nan", ["run"], "[robot]\nlink_length = nan\n", "robot.link_length"),
    ("unknown key", ["run"], "[robot]\nmass = 1.0\n", "robot.mass"),
    ("malformed TOML", ["run"], "[robot\n", "malformed TOML"),
    ("c_n <= c_t", ["run"], "[robot]\nc_n = 0.5\n", "robot.c_n"),
    ("unknown option", ["run", "--speed", "3"], None, "--speed"),
    ("gait without omega", ["gait", "--amplitude", "0.045", "--phase", "40"], None, "--omega"),
    ("gait negative amplitude", ["gait", "--amplitude", "-0.045", "--phase", "40", "--omega", "10"],
     None, "--amplitude"),
    ("gait servo gain on simplified", ["gait", "--amplitude", "0.045", "--phase", "40",
                                       "--omega", "10", "--kp", "3"], None, "--kp"),
]


@pytest.mark.parametrize("argv, text, needle", [b[1:] for b in BAD_RUNS], ids=[b[0] for b in BAD_RUNS])
def test_bad_input_exits_2_with_one_message_and_writes_nothing(tmp_path, capsys, argv, text,
                                                               needle, experiments_dir):
    config = None if text is not None else experiments_dir / "paper_single.toml"
    code, captured, out = _bad(tmp_path, capsys, argv, text, config)
    assert code == 2
    err = captured.err.strip()
    assert err.count("\n") == 0, err                    # one message
    assert err.startswith("snake-mj: error:")
    assert needle in err
    assert captured.out == ""
    assert not out.exists()


def test_missing_config_file(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(tmp_path / "nope.toml"), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "not found" in err and "nope.toml" in err
    assert not out.exists()


def test_out_path_that_is_a_file_is_bad_input(tmp_path, capsys, experiments_dir):
    out = tmp_path / "file"
    out.write_text("keep me")
    code = main(["run", str(experiments_dir / "paper_single.toml"), "--duration", "1",
                 "--out", str(out), *_sink_flags()])
    assert code == 2
    assert "not a directory" in capsys.readouterr().err
    assert out.read_text() == "keep me"


def test_no_command_is_bad_input(capsys):
    assert main([]) == 2
    assert capsys.readouterr().err.startswith("snake-mj: error:")


def test_run_help_says_the_default_plant_is_the_simplified_one(capsys):
    """README's Commands says `run` defaults to the simplified plant; so does --help, and so it is."""
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--plant {simplified,mujoco}" in text and "default: simplified" in text
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    assert next(a for a in run._actions if "--plant" in a.option_strings).default == "simplified"


# --------------------------------------------------------------------------------------------
# gait
# --------------------------------------------------------------------------------------------


def test_gait_moves_forward_without_turning(tmp_path, experiments_dir):
    """Open-loop lateral undulation propels the robot towards its head; with N = 10 and
    δ = 40° (ēᵀS ≡ 0) it does not turn (heading drift measured ≈ 1e-16 rad)."""
    out = tmp_path / "gait"
    g = run_gait_command(out, experiments_dir / "paper_single.toml", "--plant", "simplified",
                         "--amplitude", "0.045", "--phase", "40", "--omega", "10",
                         "--duration", "10")
    assert g["plant"] == "simplified"
    assert (g["amplitude"], g["phase_deg"], g["omega"]) == (0.045, 40.0, 10.0)
    assert g["duration_s"] == pytest.approx(10.0)
    assert g["mean_forward_speed"] > 0.05               # measured 0.18 m/s
    assert abs(g["heading_drift"]) < 1e-9
    sc = cfg.load(out / "scenario.toml")
    assert sc.gait.amplitude == 0.045 and sc.gait.phase_shift_deg == 40.0


def test_gait_with_a_turning_phase_drifts(tmp_path, experiments_dir):
    """Control for the test above: δ = 30° leaves ēᵀS ≠ 0, and the open-loop gait turns."""
    g = run_gait_command(tmp_path / "gait30", experiments_dir / "paper_single.toml",
                         "--plant", "simplified", "--amplitude", "0.045", "--phase", "30",
                         "--omega", "10", "--duration", "10")
    assert abs(g["heading_drift"]) > 1e-3


def test_gait_reverses_with_negative_frequency(tmp_path, experiments_dir):
    """A wave travelling tail to head (ω < 0) pushes the robot backwards."""
    g = run_gait_command(tmp_path / "gaitneg", experiments_dir / "paper_single.toml",
                         "--amplitude", "0.045", "--phase", "40", "--omega", "-10",
                         "--duration", "10")
    assert g["mean_forward_speed"] < -0.05
