"""A CLI flag that sets a scenario field states the field's declared range, the one range a value
is held to: ``--duration -1`` and ``--duration 1e7`` once said "(0, inf)" and "(0, 1e+06]"."""

from __future__ import annotations

import pytest

from snake_mj import cli
from snake_mj.core import config as cfg

from conftest import EXPERIMENTS

SINGLE = str(EXPERIMENTS / "paper_single.toml")
GAIT = ["gait", SINGLE, "--amplitude", "0.045", "--phase", "40", "--omega", "10"]
COMMANDS = {"run": ["run", SINGLE], "demo": ["demo"], "gait": GAIT,
            "transfer": ["transfer", SINGLE], "calibrate": ["calibrate", SINGLE],
            "figures": ["figures"]}


def _error(capsys, argv, tmp_path) -> str:
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and not out.exists(), err
    return err


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("value", ["-1", "0", "1e7", "inf", "nan"])
def test_duration_states_the_declared_range_whatever_the_value(tmp_path, capsys, command, value):
    err = _error(capsys, [*COMMANDS[command], "--duration", value], tmp_path)
    assert f"--duration = '{value}': allowed range is (0, 1e+06]" in err


@pytest.mark.parametrize("flag, value, allowed", [
    ("--phase", "1000", "[-360, 360]"), ("--phase", "-361", "[-360, 360]"),
    ("--kp", "0", "(0, inf)")])
def test_gait_flags_state_their_fields_range(tmp_path, capsys, flag, value, allowed):
    argv = GAIT + ["--plant", "mujoco"] if flag == "--kp" else list(GAIT)
    if flag in argv:
        i = argv.index(flag)
        del argv[i:i + 2]
    err = _error(capsys, [*argv, flag, value], tmp_path)
    assert f"{flag} = '{value}': allowed range is {allowed}" in err


@pytest.mark.parametrize("field, allowed", [("simulation.duration", "(0, 1e+06]"),
                                            ("gait.phase_shift_deg", "[-360, 360]"),
                                            ("mujoco.servo_kp", "(0, inf)")])
def test_the_flags_ranges_are_the_fields_declared_ones(field, allowed):
    assert str(cfg.field_range(field)) == allowed
