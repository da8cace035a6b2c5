"""The sweep engine (snake_mj.studies.sweep): rows stream to disk, a killed sweep resumes to
the same table without running a point twice, the same rows from 1 worker, 2 workers and
Ray, a crashed worker costs only its point, users' files are safe, bad points are exit 2."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from snake_mj.cli import main
from snake_mj.studies.sweep import spec as sweep_spec
from snake_mj.studies.sweep.engine import run_sweep
from snake_mj.studies.sweep.table import read_table
from snake_mj.studies.sweep.task import NONDETERMINISTIC

TESTS = Path(__file__).resolve().parent
FORMATION = TESTS.parent / "experiments" / "paper_formation.toml"


def write_sweep(tmp_path: Path, body: str, name: str = "s") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'scenario = "{FORMATION}"\n' + textwrap.dedent(body), encoding="utf-8")
    return path


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC} for r in rows]


SMALL = """
    duration = 2.0
    plants = ["simplified", "mujoco"]
    [[axis]]
    key = "robot.n_links"
    values = [6, 10]
    [[axis]]
    key = "formation.v_d"
    values = [0.15, 0.2]
"""


@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    """The small sweep, uninterrupted, on one local worker."""
    tmp = tmp_path_factory.mktemp("ref")
    spec = sweep_spec.load_sweep(write_sweep(tmp, SMALL))
    return run_sweep(spec, out=tmp / "out", workers=1)


def test_rows_cover_the_plan_in_order(small_reference):
    rows = small_reference.rows
    assert [(r["point"], r["plant"]) for r in rows] == [
        (p, plant) for p in range(4) for plant in ("simplified", "mujoco")]
    assert small_reference.finished and small_reference.ran == 8
    on_disk = read_table(small_reference.out / "sweep.parquet")
    assert comparable(on_disk) == comparable(rows)
    csv_lines = (small_reference.out / "sweep.csv").read_text().splitlines()
    assert len(csv_lines) == 9 and csv_lines[0].startswith("point,plant,axis.robot.n_links")
    # N = 6 diverges on MuJoCo at start-up (docs/sweeps.md); the row says when and why
    r = rows[1]
    assert r["axis.robot.n_links"] == 6 and r["status"] == "failed"
    assert 0.1 < r["failure_time_s"] < 2.0 and r["failure_signal"] == "joint torque"
    assert all(r["status"] == "completed" for r in rows if r["plant"] == "simplified")


def test_same_rows_with_two_workers(small_reference, tmp_path):
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, SMALL))
    two = run_sweep(spec, out=tmp_path / "out", workers=2)
    assert comparable(two.rows) == comparable(small_reference.rows)
    workers = {r["worker"] for r in two.rows}
    assert len(workers) == 2   # both worked


@pytest.mark.slow
def test_same_rows_on_ray(small_reference, tmp_path):
    pytest.importorskip("ray")
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, SMALL))
    on_ray = run_sweep(spec, out=tmp_path / "out", workers=2, ray="local")
    assert comparable(on_ray.rows) == comparable(small_reference.rows)


def test_rows_already_there_need_resume(small_reference, tmp_path):
    path = write_sweep(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main([ "sweep", str(path), "--out", str(out), "--quiet", "--workers", "1"]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("*.parquet")}
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    assert main(["sweep", str(path), "--out", str(out), "--quiet", "--resume"]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("*.parquet")}
    assert after == before   # nothing ran again
    assert comparable(read_table(out / "sweep.parquet")) == comparable(small_reference.rows)


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_table(tmp_path):
    body = """
        duration = 3.0
        plants = ["mujoco"]
        [[axis]]
        key = "formation.v_d"
        range = {start = 0.15, stop = 0.25, num = 12}
    """
    path = write_sweep(tmp_path, body)
    ref = run_sweep(sweep_spec.load_sweep(path), out=tmp_path / "ref", workers=2)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "snake_mj.cli", "sweep", str(path), "--out",
                             str(out), "--workers", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list((out / "rows").glob("*.parquet"))) < 3:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "--resume" in err
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("*.parquet")}
    assert 3 <= len(kept) < 12
    partial = read_table(out / "sweep.parquet")
    assert len(partial) == len(kept)   # the table holds every finished point
    res = subprocess.run([sys.executable, "-m", "snake_mj.cli", "sweep", str(path), "--out",
                          str(out), "--workers", "2", "--resume"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    n = 12 - len(kept)
    assert f"{n} run{'s' if n != 1 else ''} now, {len(kept)} already done" in res.stdout
    after = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("*.parquet")}
    assert {k: after[k] for k in kept} == kept   # no finished point ran twice
    assert comparable(read_table(out / "sweep.parquet")) == comparable(ref.rows)


def test_a_crashed_worker_costs_only_its_point(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(TESTS))   # spawned workers get the parent's sys.path
    body = """
        duration = 1.0
        plants = ["simplified"]
        [[axis]]
        key = "controller"
        values = ["snake_mj.control.paper:PaperController", "badcontrollers:KillsWorker",
                  "snake_mj.control.paper:PaperController"]
    """
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, body))
    res = run_sweep(spec, out=tmp_path / "out", workers=1)
    assert [r["status"] for r in res.rows] == ["completed", "error", "completed"]
    assert res.ran == 2   # points 0 and 2 are the same run
    assert "worker process died (exit code 3)" in res.rows[1]["failure"]
    # --resume runs the crashed point again (it has no result), and only that one
    again = run_sweep(spec, out=tmp_path / "out", workers=1, resume=True)
    assert again.ran == 1 and again.skipped == 1
    assert [r["status"] for r in again.rows] == ["completed", "error", "completed"]


def test_a_bad_point_is_exit_2_before_anything_runs(tmp_path, capsys):
    body = """
        [[axis]]
        key = "robot.n_links"
        values = [8, 1]
    """
    out = tmp_path / "out"
    assert main(["sweep", str(write_sweep(tmp_path, body)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sweep point 1 (robot.n_links=1)" in err and "allowed range is [2, 1000]" in err
    assert not out.exists()


def test_users_files_are_safe(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL.replace('["simplified", "mujoco"]', '["simplified"]'))
    out = tmp_path / "out"
    (out / "rows").mkdir(parents=True)
    (out / "rows" / "mine.txt").write_text("mine")
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    assert "not a snake_mj sweep's rows directory" in capsys.readouterr().err
    (out / "rows" / "mine.txt").unlink()
    (out / "rows").rmdir()
    (out / "sweep.csv").write_text("my spreadsheet")
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    assert (out / "sweep.csv").read_text() == "my spreadsheet"
    assert not (out / "rows").exists()


def test_replot_needs_no_simulation(small_reference, tmp_path, monkeypatch):
    import shutil
    out = tmp_path / "copy"
    shutil.copytree(small_reference.out, out)
    import snake_mj.studies.sweep.task as task
    monkeypatch.setattr(task, "run_task", None)   # any simulation would fail
    (out / "envelope.md").unlink()
    assert main(["sweep", "unused.toml", "--out", str(out), "--replot", "--quiet"]) == 0
    assert (out / "envelope.md").read_text().startswith("# Envelope: s")
    assert (out / "figures" / "envelope_axis1_robot.n_links.png").stat().st_size > 10_000


def test_points_differing_only_in_mujoco_settings_share_the_simplified_run(tmp_path):
    body = """
        duration = 1.0
        [[axis]]
        key = "mujoco.timestep"
        values = [0.001, 0.0005]
    """
    res = run_sweep(sweep_spec.load_sweep(write_sweep(tmp_path, body)), out=tmp_path / "out",
                    workers=1)
    assert res.ran == 3   # two MuJoCo runs, one simplified run for both points
    simp = [r for r in res.rows if r["plant"] == "simplified"]
    mj = [r for r in res.rows if r["plant"] == "mujoco"]
    assert [r["axis.mujoco.timestep"] for r in simp] == [0.001, 0.0005]
    assert [r["point"] for r in simp] == [0, 1]
    same = comparable(simp)
    assert {k: v for k, v in same[0].items() if k not in ("point", "axis.mujoco.timestep")} == \
        {k: v for k, v in same[1].items() if k not in ("point", "axis.mujoco.timestep")}
    assert mj[0]["key"] != mj[1]["key"]
    assert mj[0]["robot1.final.px"] != mj[1]["robot1.final.px"]


def test_quick_variant(tmp_path):
    body = """
        name = "big"
        duration = 60.0
        [[axis]]
        key = "robot.n_links"
        range = {start = 4, stop = 16, step = 1}
        [[axis]]
        key = "formation.v_d"
        values = [0.1, 0.2, 0.3]
        [quick]
        duration = 5.0
        plants = ["simplified"]
        axis = {"robot.n_links" = [8, 10]}
    """
    path = write_sweep(tmp_path, body)
    full, quick = sweep_spec.load_sweep(path), sweep_spec.load_sweep(path, quick=True)
    assert sweep_spec.count(full) == 39 and sweep_spec.count(quick) == 6
    assert quick.name == "big-quick" and quick.plants == ("simplified",)
    assert quick.base.simulation.duration == 5.0 and full.base.simulation.duration == 60.0
    assert main(["sweep", str(write_sweep(tmp_path, SMALL, "noquick")), "--quick"]) == 2


def test_rows_directory_is_one_parquet_dataset(small_reference):
    """Failed and completed rows have one schema, so the rows/ directory reads as one table
    while the sweep runs (pyarrow.dataset), and number axes keep their types."""
    import pyarrow.dataset as ds
    table = ds.dataset(small_reference.out / "rows").to_table()
    assert table.num_rows == 8
    assert str(table.schema.field("axis.robot.n_links").type) == "int64"
    assert str(table.schema.field("axis.formation.v_d").type) == "double"
    assert str(table.schema.field("failure_time_s").type) == "double"


def test_convergence_gives_richardson_step_errors(tmp_path):
    from snake_mj.analysis.metrics import compute_metrics, flatten
    from snake_mj.simulation.runner import simulate
    body = """
        duration = 1.0
        [[axis]]
        key = "robot.n_links"
        values = [10]
    """
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, body))
    res = run_sweep(spec, out=tmp_path / "out", workers=1, convergence=True)
    simp, mj = res.rows
    assert not any(k.startswith("step_error.") for k in simp)
    sc = sweep_spec.points(spec)[0].scenario
    full = flatten(compute_metrics(simulate(sc, plant="mujoco")))
    half = flatten(compute_metrics(simulate(sc.replace(**{"mujoco.timestep": 0.0005}),
                                            plant="mujoco")))
    key = "robot2.final.px"
    assert mj[key] == full[key]
    assert mj[f"step_error.{key}"] == pytest.approx(2 * (full[key] - half[key]), rel=1e-12)
    assert mj["step_error." + key] != 0 and mj["half_step_completed"] is True
    assert mj["key"] != run_sweep(spec, out=tmp_path / "plain", workers=1).rows[1]["key"]


def test_a_report_that_fails_costs_only_the_report(tmp_path, monkeypatch, caplog):
    import snake_mj.studies.sweep.engine as engine

    def broken(*args, **kwargs):
        raise OverflowError("cannot convert float infinity to integer")
    monkeypatch.setattr(engine, "write_report", broken)
    path = write_sweep(tmp_path, SMALL.replace('["simplified", "mujoco"]', '["simplified"]'))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--quiet", "--workers", "1"]) == 1
    assert len(read_table(out / "sweep.parquet")) == 4 and (out / "sweep.csv").exists()
    assert "--replot" in caplog.text and not (out / "envelope.md").exists()
    monkeypatch.undo()
    assert main(["sweep", str(path), "--out", str(out), "--replot", "--quiet"]) == 0
    assert (out / "envelope.md").exists()


TWO_POINTS = """
    duration = 1.0
    plants = ["simplified"]
    [[axis]]
    key = "formation.v_d"
    values = [0.15, 0.2]
"""


def test_a_row_file_holding_another_points_row_is_run_again(tmp_path, caplog):
    import pyarrow.parquet as pq
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, TWO_POINTS))
    out = tmp_path / "out"
    ref = run_sweep(spec, out=out, workers=1)
    first, second = (out / "rows" / f"{r['key']}.parquet" for r in ref.rows)
    second.write_bytes(first.read_bytes())   # copied (or restored) under the other's name
    with caplog.at_level("WARNING", logger="snake_mj"):
        again = run_sweep(spec, out=out, workers=1, resume=True)
    assert again.ran == 1 and again.skipped == 1
    assert comparable(again.rows) == comparable(ref.rows)   # not point 0's metrics twice
    warned = [r.getMessage() for r in caplog.records if "not used, run again" in r.getMessage()]
    assert len(warned) == 1 and warned[0].startswith("1 row file(s) in ") and second.name in warned[0]
    assert f"its key is '{first.stem}'" in warned[0], warned
    # a row file with its own key but another point's axis value (edited): run again too
    table = pq.read_table(second).to_pylist()
    table[0]["axis.formation.v_d"] = 0.15
    from snake_mj.studies.sweep.table import to_arrow
    pq.write_table(to_arrow(table), second)
    caplog.clear()
    with caplog.at_level("WARNING", logger="snake_mj"):
        third = run_sweep(spec, out=out, workers=1, resume=True)
    assert third.ran == 1 and comparable(third.rows) == comparable(ref.rows)
    assert any("axis.formation.v_d is 0.15, not 0.2" in r.getMessage() for r in caplog.records)


def test_an_interrupt_raised_inside_a_worker_is_an_error_row_resume_retries(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(TESTS))   # spawned workers get the parent's sys.path
    body = """
        duration = 1.0
        plants = ["simplified"]
        [[axis]]
        key = "controller"
        values = ["snake_mj.control.paper:PaperController", "badcontrollers:RaisesKeyboardInterrupt"]
    """
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, body))
    res = run_sweep(spec, out=tmp_path / "out", workers=1)
    assert res.finished and [r["status"] for r in res.rows] == ["completed", "error"]
    assert "KeyboardInterrupt inside the worker at t = 0.500 s" in res.rows[1]["failure"]
    again = run_sweep(spec, out=tmp_path / "out", workers=1, resume=True)
    assert again.ran == 1 and again.skipped == 1   # no result: run again


def test_an_interrupted_sweep_says_what_it_wrote(tmp_path, monkeypatch, capsys):
    from snake_mj.studies.sweep.executors import LocalExecutor
    path = write_sweep(tmp_path, TWO_POINTS)
    calls = []

    def interrupted(self, tasks, on_row):
        calls.append(1)
        raise KeyboardInterrupt("SIGTERM")
    monkeypatch.setattr(LocalExecutor, "run", interrupted)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--quiet", "--workers", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert calls and err == [f"snake-mj: sweep interrupted (SIGTERM); no run had finished "
                             f"({out}/sweep.parquet is empty); run it again"]
    assert read_table(out / "sweep.parquet") == [] and not list((out / "rows").glob("*.parquet"))


def test_contact_sheet_point_errors_name_the_flag(tmp_path):
    from snake_mj.core.config import ConfigError
    from snake_mj.studies.sweep.sheet import write_contact_sheet
    spec = sweep_spec.load_sweep(write_sweep(tmp_path, TWO_POINTS))
    with pytest.raises(ConfigError) as info:
        write_contact_sheet(spec, [], tmp_path / "out", points=[99])
    assert str(info.value) == "--contact-sheet 99: no such point; the sweep's points are 0 .. 1"
    with pytest.raises(ConfigError, match=r"^--contact-sheet: 13 points, at most 12$"):
        write_contact_sheet(spec, [], tmp_path / "out", points=[0] * 13)


def test_the_summary_counts_rows_and_runs_apart(tmp_path):
    """The rows of the table (by status) and the runs behind them are two numbers, said apart:
    16 rows from 12 runs where points share runs, not "12 runs ... 9 completed, 7 failed"."""
    from snake_mj.cli import sweep_summary
    from snake_mj.studies.sweep.engine import SweepResult
    rows = [{"status": "completed"}] * 9 + [{"status": "failed"}] * 7
    shared = SweepResult(rows, ran=10, skipped=2, finished=True, out=tmp_path)
    assert sweep_summary("s", shared) == (
        "sweep s: 16 table rows (9 completed, 7 failed), from 12 runs (points whose runs are the "
        "same share one); 10 runs now, 2 already done")
    one_each = SweepResult(rows[:12], ran=12, skipped=0, finished=True, out=tmp_path)
    assert sweep_summary("s", one_each) == (
        "sweep s: 12 table rows (9 completed, 3 failed), one run each; 12 runs now, 0 already done")
