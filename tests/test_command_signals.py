"""Every command answers an interrupt like ``run``: SIGTERM or SIGINT while it works ends it with
exit 1 and one line on stderr (no traceback), and leaves ``--out`` as the safe-output rules say
(the earlier run intact, or this run's files written consistently: docs/outputs.md, "Safe output").

An interrupt inside one of a command's runs is never taken for a failed run (the calibration's
fitter once reported it as "the model diverged", regress as a regression).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from snake_mj import cli
from snake_mj.analysis import calibration as cal
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.runner import Interrupted
from snake_mj.studies import calibrate

ROOT = Path(__file__).resolve().parents[1]
SINGLE = ROOT / "experiments" / "paper_single.toml"
TRIANGLE = ROOT / "experiments" / "paper_formation.toml"
NOTES = b"my notes\n"

COMMANDS = {
    # argv (before --out); CPU seconds of work after which the command is surely past start-up
    # (imports take about 2.5 s of CPU) and not yet done
    "calibrate": (["calibrate", str(TRIANGLE), "--duration", "16", "--quiet"], 8.0),
    "gait": (["gait", str(SINGLE), "--amplitude", "0.05", "--phase", "40", "--omega", "10",
              "--duration", "300", "--quiet"], 4.0),
    "transfer": (["transfer", str(TRIANGLE), "--duration", "60", "--quiet"], 4.5),
    "figures": (["figures"], 4.0),
    "regress": (["regress"], 4.5),
}


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def _earlier_calibration(out: Path) -> None:
    """An --out holding an earlier calibration (its files and manifest) and a user's notes."""
    out.mkdir()
    (out / "figures").mkdir()
    for name in calibrate.FILES:
        (out / name).write_text(f"earlier {name}\n")
    (out / "manifest.json").write_text(json.dumps(
        {"snake_mj_manifest": 1, "files": calibrate.FILES, "written": "earlier"}))


def _error_lines(err: str) -> list[str]:
    """stderr without the compile note (a machine's first run)."""
    return [line for line in err.splitlines() if "compiling kernels" not in line]


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_signal_mid_work_is_exit_1_with_one_line_and_a_consistent_out(tmp_path, command, sig):
    argv, work_s = COMMANDS[command]
    out = tmp_path / "out"
    if command == "calibrate":
        _earlier_calibration(out)
    else:
        out.mkdir()
    (out / "notes.txt").write_bytes(NOTES)
    before = _tree(out)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out_args = [] if command == "regress" else ["--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "snake_mj.cli", *argv, *out_args],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180          # CPU time, not wall time: a loaded machine only waits
    while proc.poll() is None and _cpu_s(proc.pid) < work_s and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, f"{command} ended before the signal: {proc.communicate()}"
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    lines = _error_lines(err)
    assert len(lines) == 1 and sig in lines[0], err
    assert "diverged" not in err and "regress" not in err
    if command == "regress":
        assert "nothing was written, the baseline is as it was" in err, err
    now = _tree(out)
    assert now.get("notes.txt") == NOTES
    assert not list(tmp_path.rglob("*.part*")), "a .part file was left"
    assert not list(tmp_path.glob(".snake_mj-staging-*")), "a staging directory was left"
    if command in ("calibrate", "regress"):   # nothing is written of an unfinished study
        assert now == before, "--out changed"
    elif now != before:                        # what ran, complete and named by the manifest
        files = set(json.loads(now["manifest.json"])["files"])
        assert files and files <= set(now)
        assert set(now) - files == {"manifest.json", "notes.txt"}


# -- in process: where in the calibration the interrupt lands ------------------------------------


@pytest.fixture
def cheap_calibration(monkeypatch):
    """The study with every run on the simplified plant (seconds, not a minute)."""
    monkeypatch.setattr(calibrate, "PLANT", "simplified")


def _fail_when_fitting(monkeypatch, exc_factory):
    """SimplifiedPlant.step raises ``exc_factory()`` once the fit has begun."""
    state = {"fitting": False}
    init, step = cal._Problem.__init__, SimplifiedPlant.step

    def problem_init(self, *a, **k):
        state["fitting"] = True
        init(self, *a, **k)

    def failing_step(self, command, dt):
        if state["fitting"] and self.time >= 0.5:
            raise exc_factory(self)
        return step(self, command, dt)

    monkeypatch.setattr(cal._Problem, "__init__", problem_init)
    monkeypatch.setattr(SimplifiedPlant, "step", failing_step)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), Interrupted("SIGTERM")],
                         ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_during_the_fit_is_an_interrupt_not_a_divergence(
        tmp_path, capsys, cheap_calibration, monkeypatch, exc):
    _fail_when_fitting(monkeypatch, lambda plant: exc)
    out = tmp_path / "out"
    _earlier_calibration(out)
    before = _tree(out)
    assert cli.main(["calibrate", str(TRIANGLE), "--duration", "4", "--out", str(out),
                     "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err and "diverged" not in err, err
    assert ("SIGTERM" if isinstance(exc, Interrupted) else "SIGINT") in err
    assert _tree(out) == before


def test_an_interrupt_of_a_mujoco_experiment_is_an_interrupt(tmp_path, capsys, monkeypatch):
    from snake_mj.plants.mujoco.plant import MujocoPlant

    original = MujocoPlant.step

    def step(self, command, dt):   # the first run (the probe), past the plant's warm-up step
        if self.time >= 0.5:
            raise Interrupted("SIGTERM")
        return original(self, command, dt)

    monkeypatch.setattr(MujocoPlant, "step", step)
    out = tmp_path / "out"
    assert cli.main(["calibrate", str(TRIANGLE), "--duration", "4", "--out", str(out),
                     "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted (SIGTERM)" in err, err
    assert not out.exists()


def test_a_model_that_diverges_in_the_fit_is_exit_1_with_one_line(
        tmp_path, capsys, cheap_calibration, monkeypatch):
    _fail_when_fitting(monkeypatch, lambda plant: PlantDiverged(plant.time, "phi", "non-finite value"))
    out = tmp_path / "out"
    assert cli.main(["calibrate", str(TRIANGLE), "--duration", "4", "--out", str(out),
                     "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("snake-mj: calibration failed: ") \
        and "simplified run" in err and "non-finite" in err, err
    assert not out.exists()


def test_a_signal_inside_numbas_python_code_is_delivered_after_it():
    """A kernel's first call runs numba's Python code (argument typing, the cache) under its C
    dispatcher; a handler's exception raised there once ended a gait run as "SystemError:
    CPUDispatcher(...) returned a result with an exception set", or was lost (exit 0). The
    CLI's handler delivers the signal again once that code has returned."""
    old = {n: signal.signal(getattr(signal, n), cli._on_signal) for n in ("SIGTERM", "SIGHUP")}
    finished = []
    inside_numba = {"__name__": "numba.core.dispatcher_stand_in", "os": os, "time": time,
                    "signal": signal, "finished": finished}
    exec(compile("def typeof_args():\n"
                 "    os.kill(os.getpid(), signal.SIGTERM)\n"
                 "    time.sleep(0.1)                   # the handler runs in here\n"
                 "    finished.append(True)\n", "<numba stand-in>", "exec"), inside_numba)
    try:
        with pytest.raises(Interrupted, match="SIGTERM"):
            inside_numba["typeof_args"]()
            time.sleep(2.0)
        assert finished == [True]             # numba's code ran to its end
    finally:
        for n, h in old.items():
            signal.signal(getattr(signal, n), h)
