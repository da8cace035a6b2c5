"""Nothing lost: every way a run can go wrong, from bad output paths to misbehaving
controllers and termination signals, checked against the output policy of snake_mj.core.output_dir.

For each case: the exit code (0, 1 or 2); a user's unrelated files byte-identical afterwards;
the earlier run's files either intact or replaced by a complete new set that the manifest
names; no ``.part`` file, staging directory or child process left behind.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from snake_mj import cli
from snake_mj.core.output_dir import MANIFEST
from snake_mj.simulation.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
SINGLE = ROOT / "experiments" / "paper_single.toml"
TRIANGLE = ROOT / "experiments" / "paper_formation.toml"
FAST = ["--no-video", "--no-rrd", "--no-figures", "--quiet"]
USER_FILES = {"notes.txt": b"my notes\n", "data/measured.csv": b"t,x\n0,1\n"}


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory) -> Path:
    """A complete earlier run (``snake-mj run``, written once per module: about 6-10 s)."""
    out = tmp_path_factory.mktemp("earlier") / "out"
    assert cli.main(["run", str(TRIANGLE), "--duration", "1", "--out", str(out),
                     "--no-video", "--quiet"]) == 0
    return out


@pytest.fixture
def earlier(tmp_path, earlier_run):
    """An output directory holding a complete earlier run (a byte-for-byte copy of
    ``earlier_run``, this test's own) and a user's own files."""
    out = tmp_path / "out"
    shutil.copytree(earlier_run, out)
    for name, data in USER_FILES.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(data)
    return out, _tree(out)


def _check_invariants(out: Path, before: dict[str, bytes], *, replaced: bool | None):
    """User files identical; the run's files intact (replaced=False), or a complete new set
    (True), or either (None); no .part file or staging directory anywhere beside."""
    now = _tree(out)
    for name, data in USER_FILES.items():
        assert now.get(name) == data, f"the user's {name} changed"
    manifest = json.loads(now[MANIFEST])
    files = set(manifest["files"])
    assert files <= set(now), "the manifest names files that are not there"
    assert set(now) - files - {MANIFEST} <= set(USER_FILES), "files that are neither ours nor the user's"
    intact = now == before
    if replaced is False:
        assert intact, "the earlier run was changed"
    elif replaced is True:
        assert not intact and {"metrics.json", "timeseries.npz", "scenario.toml"} <= files
    parent = out.parent
    assert not [p for p in parent.rglob("*.part*")], "a .part file was left"
    assert not list(parent.glob(".snake_mj-staging-*")), "a staging directory was left"
    return manifest


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def _children() -> list[int]:
    """Live processes whose environment names this process as a video worker's parent."""
    return _workers_of(os.getpid())


def _workers_of(pid: int) -> list[int]:
    found = []
    key = f"SNAKE_MJ_VIDEO_PARENT={pid}".encode()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as f:
                env = f.read()
            with open(f"/proc/{d}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if key in env.split(b"\0") and state != "Z":
            found.append(int(d))
    return found


# -- the user's files ---------------------------------------------------------------------------


def test_a_users_file_named_like_an_output_is_refused_and_kept(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("my metrics")
    code = cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), *FAST])
    err = capsys.readouterr().err
    assert code == 2 and "metrics.json" in err and "--force" in err and err.count("\n") == 1
    assert _tree(out) == {"metrics.json": b"my metrics"}
    assert cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), *FAST, "--force"]) == 0
    assert "metrics.json" in json.loads((out / MANIFEST).read_text())["files"]


def test_running_a_scenario_into_its_own_folder_keeps_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenario.toml").write_bytes(SINGLE.read_bytes())
    code = cli.main(["run", "scenario.toml", "--duration", "1", "--out", ".", *FAST])
    assert code == 2 and "scenario.toml" in capsys.readouterr().err
    assert (tmp_path / "scenario.toml").read_bytes() == SINGLE.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario.toml"]


def test_an_unwritten_output_name_is_left_alone(earlier):
    out, before = earlier
    (out / "video.mp4").write_bytes(b"my video")      # not this run's: it writes no video
    USER = dict(USER_FILES, **{"video.mp4": b"my video"})
    assert cli.main(["run", str(TRIANGLE), "--duration", "1", "--out", str(out), *FAST]) == 0
    now = _tree(out)
    assert all(now[k] == v for k, v in USER.items())
    assert "run.rrd" not in now and not any(k.startswith("figures/") for k in now)


def test_a_manifest_that_is_not_ours_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / MANIFEST).write_text('{"my": "manifest"}')
    assert cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), *FAST]) == 2
    assert MANIFEST in capsys.readouterr().err
    assert (out / MANIFEST).read_text() == '{"my": "manifest"}'


@pytest.mark.parametrize("layout, needle", [("out_is_file", "not a directory"),
                                             ("under_a_file", "is not a directory"),
                                             ("figures_is_a_file", "figures")])
def test_unusable_output_paths_are_bad_input(tmp_path, capsys, layout, needle):
    if layout == "out_is_file":
        out = tmp_path / "f"
        out.write_text("mine")
    elif layout == "under_a_file":
        (tmp_path / "f").write_text("mine")
        out = tmp_path / "f" / "run"
    else:
        out = tmp_path / "out"
        out.mkdir()
        (out / "figures").write_text("mine")
    before = _tree(tmp_path)
    code = cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), "--no-video",
                     "--no-rrd", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err
    assert _tree(tmp_path) == before


# -- failures inside a run ------------------------------------------------------------------------


@pytest.fixture
def controllers_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(TESTS))


def _with_controller(tmp_path, name: str, base: Path = TRIANGLE) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'controller = "badcontrollers:{name}"\n' + base.read_text())
    return path


def test_a_controller_that_raises_is_a_failed_run_with_what_ran(earlier, tmp_path, capsys,
                                                                 controllers_on_path):
    out, before = earlier
    code = cli.main(["run", str(_with_controller(tmp_path, "RaisesLater")), "--duration", "2",
                     "--out", str(out), "--no-video", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "RuntimeError" in err and "error.log" in err and "Traceback" not in err
    manifest = _check_invariants(out, before, replaced=True)
    m = _metrics(out)
    assert m["completed"] is False and "the user's controller broke" in m["failure"]
    assert m["duration_s"] == pytest.approx(0.49)
    assert "Traceback" in (out / "error.log").read_text() and "error.log" in manifest["files"]
    assert {"run.rrd", "figures/heading.png"} <= set(manifest["files"])


@pytest.mark.parametrize("name, needle", [
    ("ReturnsNone", "returned NoneType"),
    ("OneRobotCommand", "command.phi_ref has shape (1, 9), expected (R, N-1) = (3, 9)"),
    ("BadSignalShape", "signal 'mine' has shape (7,)"),
    ("NanAtStart", "command.phi_ref is not finite at t = 0"),
])
def test_a_controller_that_breaks_its_contract_is_bad_input(earlier, tmp_path, capsys,
                                                            controllers_on_path, name, needle):
    out, before = earlier
    code = cli.main(["run", str(_with_controller(tmp_path, name)), "--duration", "1",
                     "--out", str(out), *FAST])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and f"badcontrollers:{name}" in err and err.count("\n") == 1
    _check_invariants(out, before, replaced=False)


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_a_controller_that_turns_nan_later_is_a_failed_run(earlier, tmp_path, controllers_on_path,
                                                          plant):
    out, before = earlier
    code = cli.main(["run", str(_with_controller(tmp_path, "NanLater")), "--plant", plant,
                     "--duration", "1", "--out", str(out), *FAST])
    assert code == 1
    _check_invariants(out, before, replaced=True)
    m = _metrics(out)
    assert m["completed"] is False and "non-finite" in m["failure"]
    assert all(r["final"]["px"] is not None for r in m["robots"])


def test_an_interrupt_inside_the_recorder_keeps_a_consistent_record(earlier, tmp_path,
                                                                    controllers_on_path):
    out, before = earlier
    code = cli.main(["run", str(_with_controller(tmp_path, "InterruptInsideRecorder")),
                     "--duration", "1", "--out", str(out), *FAST])
    assert code == 1
    _check_invariants(out, before, replaced=True)
    rec = RunRecord.load(out / "timeseries.npz")
    assert len(rec.t) == 50 and {len(v) for v in rec.signals.values()} == {50}
    assert "interrupted" in _metrics(out)["failure"]


def test_an_overflowing_simplified_plant_is_a_divergence(earlier, tmp_path, capsys):
    out, before = earlier
    path = tmp_path / "stiff.toml"
    path.write_text(TRIANGLE.read_text().replace("[gains]", "[gains]\nk_z1 = 1e5\nk_z2 = 1e5", 1)
                    if "[gains]" in TRIANGLE.read_text()
                    else TRIANGLE.read_text() + "\n[gains]\nk_z1 = 1e5\nk_z2 = 1e5\n")
    code = cli.main(["run", str(path), "--duration", "2", "--out", str(out), *FAST])
    assert code == 1 and "diverged" in capsys.readouterr().err
    _check_invariants(out, before, replaced=True)
    assert _metrics(out)["completed"] is False


def test_a_model_mujoco_cannot_compile_is_bad_input(earlier, tmp_path, capsys):
    out, before = earlier
    path = tmp_path / "feather.toml"
    path.write_text("[robot]\nlink_mass = 1e-300\n[[formation.robots]]\nid = 1\n")
    code = cli.main(["run", str(path), "--plant", "mujoco", "--duration", "1", "--out", str(out), *FAST])
    err = capsys.readouterr().err
    assert code == 2 and "does not compile" in err and "robot.link_mass" in err
    _check_invariants(out, before, replaced=False)


def test_a_failure_at_the_first_step_still_writes_valid_metrics(tmp_path, monkeypatch):
    from snake_mj.plants.simplified import SimplifiedPlant

    def broken(self):
        raise RuntimeError("no state today")

    monkeypatch.setattr(SimplifiedPlant, "reset", broken)
    out = tmp_path / "out"
    assert cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), *FAST]) == 1
    m = _metrics(out)
    assert m["completed"] is False and "no state today" in m["failure"]
    assert m["duration_s"] == 0.0 and m["robots"][0]["final"]["px"] is None


# -- controllers by import path -------------------------------------------------------------------


@pytest.mark.parametrize("source, needle", [
    ("def broken(:\n", "SyntaxError"),
    ("raise RuntimeError('import-time failure')\n", "import-time failure"),
])
def test_controller_modules_that_fail_to_import_are_bad_input(tmp_path, capsys, source, needle):
    (tmp_path / "brokenctl.py").write_text(source)
    path = tmp_path / "s.toml"
    path.write_text('controller = "brokenctl:C"\n[[formation.robots]]\nid = 1\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--duration", "1", "--out", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert needle in err and "brokenctl" in err and err.count("\n") == 1 and not out.exists()
    sys.modules.pop("brokenctl", None)


def test_a_controller_beside_the_scenario_imports_without_pythonpath(tmp_path, monkeypatch):
    d = tmp_path / "study"
    d.mkdir()
    (d / "besidectl.py").write_text((TESTS / "badcontrollers.py").read_text()
                                    .replace("class RaisesLater", "class Fine(_Wrap):\n    pass\n\n\nclass RaisesLater"))
    (d / "s.toml").write_text('controller = "besidectl:Fine"\n' + SINGLE.read_text())
    monkeypatch.chdir(tmp_path)
    try:
        assert cli.main(["run", str(d / "s.toml"), "--duration", "1", "--out", "o", *FAST]) == 0
    finally:
        sys.modules.pop("besidectl", None)
    assert str(d) not in sys.path


# -- sizes and names ------------------------------------------------------------------------------


@pytest.mark.parametrize("argv, needle", [
    (["--duration", "1000000", "--no-video"], "simulation.record_every"),
    (["--fps", "100000"], "--fps"),
    (["--duration", "0.015"], "whole number of control periods"),
    (["--duration", "10000", "--fps", "30"], "frames"),
    (["--set-nothing"], "unrecognized arguments"),
])
def test_sizes_that_cannot_finish_are_bad_input(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    code = cli.main(["run", str(SINGLE), "--out", str(out), "--no-rrd", "--no-figures", "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1
    assert err.startswith("snake-mj: error: ") and "snake-mj: error: snake-mj" not in err
    assert not out.exists()


def test_long_runs_fit_with_a_record_period(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(SINGLE.read_text() + "\n[simulation]\nrecord_every = 10\n"
                    if "[simulation]" not in SINGLE.read_text() else
                    SINGLE.read_text().replace("[simulation]", "[simulation]\nrecord_every = 10"))
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--duration", "20", "--out", str(out), *FAST]) == 0
    rec = RunRecord.load(out / "timeseries.npz")
    assert len(rec.t) == 201 and rec.t[1] == pytest.approx(0.1) and rec.t[-1] == pytest.approx(20.0)


def test_scenario_names_cannot_escape_the_default_output_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "s.toml"
    path.write_text('name = "../../escape"\n[[formation.robots]]\nid = 1\n')
    assert cli.main(["run", str(path), "--duration", "1", *FAST]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]
    assert (tmp_path / "out" / "escape-simplified" / "metrics.json").exists()


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.startswith("snake-mj ")


# -- signals and the video worker -----------------------------------------------------------------


def _spawn(argv, cwd):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-m", "snake_mj.cli", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
@pytest.mark.parametrize("after", [1.5, 3.0, 4.5])
def test_termination_signals_leave_no_process_no_part_and_a_consistent_directory(
        earlier, sig, after):
    """A signal at any moment (start-up, the run, finishing the video) ends the command with
    exit 1; the directory holds the earlier run or this run's complete files."""
    out, before = earlier
    proc = _spawn(["run", str(TRIANGLE), "--duration", "8", "--out", str(out), "--fps", "60",
                   "--no-figures", "--quiet"], out.parent)
    time.sleep(after)
    workers = _workers_of(proc.pid)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (0, 1), err        # 0: it had already finished
    assert "Traceback" not in err
    deadline = time.time() + 10
    while (_workers_of(proc.pid) or any(os.path.exists(f"/proc/{w}") and _alive(w) for w in workers)) \
            and time.time() < deadline:
        time.sleep(0.1)
    assert not _workers_of(proc.pid), "the video worker or its ffmpeg outlived the command"
    manifest = _check_invariants(out, before, replaced=None)
    if proc.returncode == 1 and _tree(out) != before:   # written: the run's record, no video
        m = _metrics(out)
        assert (m["completed"] is False and sig in m["failure"]) or \
            any(sig in e for e in m.get("output_errors", [])), m
        assert "video.mp4" not in manifest["files"]


def test_an_interrupt_inside_generated_code_is_exit_1_not_death_by_sigint(earlier, tmp_path):
    """A Ctrl-C that lands while code made by ``exec`` of a string runs (dataclasses, numba's
    generated code) is answered like any other (exit 1, one line); CPython would otherwise end
    ``python -m`` by killing itself with SIGINT after the exit code was decided (seen as a
    -2 return code under load, after the "interrupted" line)."""
    out, before = earlier
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(TESTS)]))
    proc = subprocess.run([sys.executable, "-m", "snake_mj.cli", "run",
                           str(_with_controller(tmp_path, "InterruptedInGeneratedCode")),
                           "--duration", "1", "--out", str(out), *FAST], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "interrupted (SIGINT)" in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    _check_invariants(out, before, replaced=False)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_an_in_process_interrupt_stops_the_video_worker(tmp_path, monkeypatch):
    from snake_mj.plants.simplified import SimplifiedPlant
    original = SimplifiedPlant.step

    def step(self, command, dt):
        if self.time >= 1.0:
            raise KeyboardInterrupt
        return original(self, command, dt)

    monkeypatch.setattr(SimplifiedPlant, "step", step)
    out = tmp_path / "out"
    assert cli.main(["run", str(TRIANGLE), "--duration", "3", "--out", str(out), "--quiet",
                     "--no-figures", "--no-rrd", "--size", "160x120", "--fps", "10"]) == 1
    assert not _children()
    assert not (out / "video.mp4").exists() and not list(tmp_path.rglob("*.part*"))
    assert np.isfinite(RunRecord.load(out / "timeseries.npz")["vt"]).all()


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_during_the_final_renames_is_absorbed(earlier, monkeypatch, sig):
    """The race CI once hit: a signal whose handler runs between the renames of commit()."""
    import snake_mj.core.output_dir as outputs
    out, before = earlier
    real, real_commit, sent, committing = os.replace, outputs.OutputDir.commit, [], []

    def replace(src, dst, **kw):   # kw: commit moves files in by directory descriptor
        if committing and not sent:
            sent.append(True)
            os.kill(os.getpid(), getattr(signal, sig))
        return real(src, dst, **kw)

    def commit(self, *a, **kw):
        committing.append(True)
        return real_commit(self, *a, **kw)

    monkeypatch.setattr(outputs.os, "replace", replace)
    monkeypatch.setattr(outputs.OutputDir, "commit", commit)
    code = cli.main(["run", str(TRIANGLE), "--duration", "1", "--out", str(out), *FAST])
    assert sent and code == 0
    manifest = _check_invariants(out, before, replaced=True)
    assert manifest["files"] == ["scenario.toml", "timeseries.npz", "metrics.json"]


def test_force_replaces_files_but_never_turns_a_file_into_a_folder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "figures").write_text("mine")
    code = cli.main(["run", str(SINGLE), "--duration", "1", "--out", str(out), "--no-video",
                     "--no-rrd", "--quiet", "--force"])
    assert code == 2 and "figures is a file" in capsys.readouterr().err
    assert _tree(out) == {"figures": b"mine"}


def test_a_signal_that_changes_shape_is_left_out_and_fails_the_run(earlier, tmp_path,
                                                                   controllers_on_path):
    out, before = earlier
    code = cli.main(["run", str(_with_controller(tmp_path, "SignalShapeChanges")), "--duration", "1",
                     "--out", str(out), "--no-video", "--quiet"])
    assert code == 1
    _check_invariants(out, before, replaced=True)
    m = _metrics(out)
    assert m["completed"] is False and "phi_o changed shape" in m["failure"]
    rec = RunRecord.load(out / "timeseries.npz")
    assert "phi_o" not in rec.signals and len(rec.t) == 101


def test_a_signal_during_compilation_is_delivered_once_it_is_done():
    """An exception raised inside numba's compiler is swallowed by a callback of llvmlite, so
    the CLI's handlers send a signal that comes while a kernel compiles again afterwards."""
    compiler_lock = pytest.importorskip("numba.core.compiler_lock").global_compiler_lock
    got = []
    old = signal.signal(signal.SIGUSR1, lambda signum, frame: got.append(signum))
    try:
        with compiler_lock:                   # as while a kernel compiles on this thread
            assert cli._deferred(signal.SIGUSR1, None)
            time.sleep(0.2)
            assert got == []                  # held back while compiling
        deadline = time.time() + 5
        while not got and time.time() < deadline:
            time.sleep(0.01)
        assert got == [signal.SIGUSR1]
        assert not cli._deferred(signal.SIGUSR1, None)   # not compiling now
    finally:
        signal.signal(signal.SIGUSR1, old)


def test_a_signal_inside_a_finaliser_is_delivered_after_it():
    """An exception a handler raises inside ``__del__`` (e.g. a rerun stream's, run by the
    garbage collector) is printed as "Exception ignored" and lost: the CLI's handler delivers
    the signal again once the finaliser has returned (CI once saw it lost this way)."""
    from snake_mj.simulation.runner import Interrupted
    old = {n: signal.signal(getattr(signal, n), cli._on_signal) for n in ("SIGTERM", "SIGHUP")}
    finished = []

    class Finalised:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.1)                   # the handler runs in here
            finished.append(True)

    try:
        with pytest.raises(Interrupted, match="SIGTERM"):
            Finalised()                       # finalised at once
            time.sleep(2.0)
        assert finished == [True]             # the finaliser ran to its end
    finally:
        for n, h in old.items():
            signal.signal(getattr(signal, n), h)


def test_a_signal_during_an_import_is_delivered_after_it(tmp_path, monkeypatch):
    """A signal whose exception would surface inside an import (a lazy ``import mujoco``
    interrupted in its C extension's initialisation failed as "ImportError: initialization
    failed", a traceback, in `transfer` under SIGTERM) is delivered once the import is done."""
    from snake_mj.simulation.runner import Interrupted
    (tmp_path / "slow_module_for_the_signal_test.py").write_text(
        "import os, signal, time\nos.kill(os.getpid(), signal.SIGTERM)\ntime.sleep(0.1)\n"
        "DONE = True\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    old = {n: signal.signal(getattr(signal, n), cli._on_signal) for n in ("SIGTERM", "SIGHUP")}
    try:
        with pytest.raises(Interrupted, match="SIGTERM"):
            import slow_module_for_the_signal_test as m   # the handler runs inside the import
            assert m.DONE                     # the module's code ran to its end
            time.sleep(2.0)
    finally:
        for n, h in old.items():
            signal.signal(getattr(signal, n), h)
    assert sys.modules["slow_module_for_the_signal_test"].DONE


@pytest.mark.slow
def test_sigterm_while_the_kernels_compile_ends_the_run_cleanly(tmp_path):
    """A fresh numba cache: the signal comes during compilation and still ends the run as
    SIGTERM does, with no traceback."""
    pytest.importorskip("numba")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "snake_mj.cli", "run", str(TRIANGLE),
                             "--plant", "mujoco", "--duration", "2", "--out", str(tmp_path / "o"),
                             "--no-video", "--no-figures", "--no-rrd", "--quiet"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60               # the first kernels are in: the rest compile now
    while not list((tmp_path / "numba").rglob("*.nbi")) and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err and "SIGTERM" in err, err
