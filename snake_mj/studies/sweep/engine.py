"""Running a sweep: plan the tasks, skip the finished ones, run the rest, write the table.

:func:`run_sweep` is what ``snake-mj sweep`` does. Every point is resolved and validated
first (a bad point is a ConfigError before anything runs); each (point, variant, plant) becomes a
:class:`~.task.Task` keyed by its hash. Rows go to ``<out>/rows/`` the moment they finish
(studies.sweep.table), so a killed sweep keeps them and ``resume=True`` runs only the
missing ones (and those whose worker crashed); a row file is used only when the row in it
is the run its name says (key, plant, code version, axis values), else it runs again. At the end (and after an interruption) the
plan's rows, in plan order, become ``sweep.parquet`` / ``sweep.csv`` and the envelope report,
written through :class:`~snake_mj.core.output_dir.OutputDir` (a user's files are never
replaced); ``sweep.json`` records the sweep, the code version and the plan.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.core.output_dir import OutputDir, write_json
from snake_mj.plants import PLANTS
from snake_mj.studies.sweep import calibrated, columns, spec as sweep_spec
from snake_mj.studies.sweep.keys import assign
from snake_mj.studies.sweep.executors import RAY_TIMEOUT_S, LocalExecutor, RayExecutor
from snake_mj.studies.sweep.report import planned_report_files, write_report
from snake_mj.studies.sweep.table import ROWS, RowStore, write_tables
from snake_mj.studies.sweep.task import Task, code_version, with_outcome

log = logging.getLogger(__name__)

TABLES = ("sweep.parquet", "sweep.csv", "sweep.json")


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the plan's ``rows`` found or made (plan order, one per
    point, variant and plant), how many runs ran now (``ran``) and were already there (``skipped``;
    points that share a run count once), whether it ``finished`` (every task has a row;
    False after an interruption), the output directory and files written."""

    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    finished: bool
    out: Path
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """What the executor reports besides rows (a Ray sweep: each node's kernel warm-up)."""

    @property
    def report_written(self) -> bool:
        """Whether ``envelope.md`` was drawn (a failure to draw it leaves the table whole)."""
        return any(p.name == "envelope.md" for p in self.files)

    @property
    def counts(self) -> dict[str, int]:
        """Rows per status (completed, failed, error)."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out


def plan(spec: sweep_spec.SweepSpec, *, convergence: bool = False) -> list[Task]:
    """Every task of the sweep, in order (point by point; at each point every variant in
    ``spec.variants`` order, each on every plant in ``spec.plants``). Every variant's points
    are resolved and validated first (a bad one is a ConfigError naming the variant)."""
    if not spec.variants:
        return [Task.make(p.index, plant, p.scenario, p.values, convergence)
                for p in sweep_spec.points(spec) for plant in spec.plants]
    per_variant = [(v, sweep_spec.points(spec, v)) for v in spec.variants]
    jobs: dict[str, calibrated.CalibrationJob] = {}

    def job_of(v, sc: cfg.Scenario):
        if v.calibrate is None:
            return None
        csc = calibrated.calibration_scenario(sc, v.calibrate, assign)
        key = calibrated.calibration_key(csc, v.calibrate)
        return jobs.setdefault(key, calibrated.CalibrationJob(key, cfg.dumps_toml(csc),
                                                               v.calibrate.duration))

    return [Task.make(p.index, plant, p.scenario, p.values, convergence and v.convergence,
                      v.name, job)
            for i in range(len(per_variant[0][1])) for v, pts in per_variant
            for p in [pts[i]] for job in [job_of(v, p.scenario)]
            for plant in (v.plants or spec.plants)]


def run_sweep(spec: sweep_spec.SweepSpec, *, out: str | Path, workers: int | None = None,
              ray: str | None = None, resume: bool = False, convergence: bool = False,
              force: bool = False, figure_format: str = "png", progress: bool = False,
              ray_timeout: float = RAY_TIMEOUT_S) -> SweepResult:
    """Run ``spec`` into ``out`` (module docstring).

    ``workers``: local processes (default: the machine's cores), or Ray's CPUs with
    ``ray="local"``; ``ray``: a Ray address, ``"auto"`` or ``"local"`` (default: no Ray);
    ``resume``: continue the sweep already in ``out`` (without it, rows already there are an
    error: nothing of an earlier sweep is replaced silently); ``convergence``: each MuJoCo
    point also runs at half the physics step (``step_error.*`` columns); ``ray_timeout``: how
    long to wait for the Ray cluster at ``ray`` [s] (connected to before anything is created:
    no cluster there is a ConfigError).

    An interruption (KeyboardInterrupt) writes the table of the rows there are and is raised
    again with the :class:`SweepResult` of what was written as its ``sweep`` attribute.
    """
    out = Path(out)
    tasks = plan(spec, convergence=convergence)
    plants = {t.plant for t in tasks} | (set(PLANTS) if any(t.calibration for t in tasks) else set())
    executor = (RayExecutor(ray, num_cpus=workers, timeout=ray_timeout,
                            plants=[p for p in PLANTS if p in plants]) if ray is not None
                else LocalExecutor(workers))
    executor.connect()   # before anything is created
    try:
        return _run(spec, tasks, executor, out, resume, convergence, force, figure_format, progress)
    finally:
        executor.close()


def _run(spec, tasks: list[Task], executor, out: Path, resume: bool, convergence: bool,
         force: bool, figure_format: str, progress: bool) -> SweepResult:
    files = [*TABLES, *planned_report_files({**sweep_spec.to_dict(spec), "convergence": convergence},
                                            figure_format)]
    out_dir = OutputDir(out, planned=files, force=force)   # refuses a user's files now
    store = RowStore(out_dir.subdir(ROWS), create=False)   # a link there: refused (output_dir)
    wanted = {t.key for t in tasks}
    on_disk = store.keys() & wanted
    if on_disk and not resume:
        raise cfg.ConfigError(f"--out {out}: holds {len(on_disk)} rows of this sweep already; "
                              "pass --resume to continue it (or choose another --out)")
    done = _owned(store.read(on_disk), tasks, store.path)
    for key in [k for k, r in done.items() if r.get("status") == "error"]:
        done.pop(key)   # the worker crashed there: run it again
    todo, queued = [], set()
    for t in tasks:   # one run per key: points whose runs are the same share it
        if t.key not in done and t.key not in queued:
            queued.add(t.key)
            todo.append(t)
    store = RowStore(out_dir.subdir(ROWS), name=spec.name)
    jobs = {t.calibration.key: t.calibration for t in todo if t.calibration is not None}
    log.info("sweep %s: %d tasks (%d runs), %d runs done, %d to run (%d calibrations) on %s",
             spec.name, len(tasks), len(wanted), len(done), len(todo), len(jobs),
             executor.description)
    finished = False
    ran = settled = 0
    bar = _bar(len(todo) + len(jobs), progress)
    interrupt = None
    try:
        if jobs:   # calibrations first; a point whose calibration failed has its row now
            n_todo, todo = len(todo), _calibrate(jobs, todo, store, executor, bar, done)
            ran, settled = n_todo - len(todo), n_todo - len(todo)
        def on_row(row: dict[str, Any]) -> None:
            nonlocal ran
            store.write(row)
            done[row["key"]] = row
            ran += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{row['plant']} point {row['point']}"
                                    + (f" ({row['variant']})" if row.get("variant") else "")
                                    + f": {row['status']}",
                                    refresh=False)
        executor.run(todo, on_row)
        finished = True
    except KeyboardInterrupt as exc:
        interrupt = exc
        raise
    finally:
        if bar is not None:
            bar.close()
        rows = [with_outcome(t.as_row_of(done[t.key]), spec.criteria) for t in tasks
                if t.key in done]
        paths = _write(spec, rows, tasks, out_dir, figure_format, convergence, finished)
        result = SweepResult(rows, ran, len(wanted) - len(todo) - settled, finished, out, paths,
                             list(getattr(executor, "warmed", [])))
        if interrupt is not None:
            interrupt.sweep = result   # what was written, for the caller's message
    return result


def _calibrate(jobs: dict[str, calibrated.CalibrationJob], todo: list[Task], store: RowStore,
               executor, bar, done: dict[str, dict[str, Any]]) -> list[Task]:
    """Run the calibrations ``todo`` needs (those in ``rows/`` from an earlier run of this
    code are used as they are), then return ``todo`` with each calibrated task's model set;
    a task whose calibration did not complete gets its ``failed`` row now (into ``done``)."""
    results = {k: r for k, r in store.read(jobs).items() if calibrated.usable(r)}
    missing = [j for k, j in jobs.items() if k not in results]
    log.info("%d calibrations: %d done, %d to run", len(jobs), len(results), len(missing))

    def on_result(result: dict[str, Any]) -> None:
        if result.get("status") != "error":
            store.write(result)
        results[result["key"]] = result
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"calibration: {result['status']}", refresh=False)

    executor.run(missing, on_result)
    out = []
    for t in todo:
        if t.calibration is None:
            out.append(t)
            continue
        result = results[t.calibration.key]
        if result.get("status") == "error":   # a crashed calibration: its tasks are errors
            row = t.crash_result(f"calibration failed: {result.get('failure')}")
            done[t.key] = row   # not written: --resume runs it again
            continue
        applied = calibrated.apply(t, result)
        if isinstance(applied, Task):
            out.append(applied)
        else:
            store.write(applied)
            done[t.key] = applied
    return out


def _owned(rows: dict[str, dict[str, Any]], tasks: list[Task], where: Path) -> dict[str, dict[str, Any]]:
    """The rows read from ``where`` that hold the run their file name says: a file whose row
    belongs to another run (copied, restored, edited) is dropped, so its task runs again,
    and reported in one warning."""
    by_key: dict[str, list[Task]] = {}
    for t in tasks:
        by_key.setdefault(t.key, []).append(t)
    kept, bad = {}, []
    for key, row in rows.items():
        why = [t.mismatch(row) for t in by_key[key]]   # points sharing a run: any of them
        if None in why:
            kept[key] = row
        else:
            bad.append(f"{key}.parquet ({why[0]})")
    if bad:
        log.warning("%d row file(s) in %s not used, run again (each holds another run than its "
                    "name says): %s", len(bad), where,
                    "; ".join(bad[:3]) + ("; ..." if len(bad) > 3 else ""))
    return kept


def _write(spec, rows, tasks, out_dir: OutputDir, fmt: str, convergence: bool,
           finished: bool) -> list[Path]:
    """The tables, sweep.json and the report of the rows there are."""
    with out_dir as stage:
        write_tables(rows, stage / "sweep.parquet", stage / "sweep.csv",
                     axes=columns.axis_columns(spec.axes, spec.base))
        info = sweep_spec.to_dict(spec)
        info.update({"code_version": code_version(), "convergence": convergence,
                     "finished": finished, "tasks": len(tasks), "rows": len(rows),
                     "plan": [{"point": t.point, "plant": t.plant, "key": t.key,
                               **({"variant": t.variant} if t.variant is not None else {})}
                              for t in tasks]})
        try:
            report = write_report(rows, info, stage, fmt=fmt)
        except Exception as exc:  # noqa: BLE001 - the table is the result; the report can be redrawn
            info["report_error"] = f"{type(exc).__name__}: {exc}"
            log.error("the envelope report could not be drawn (%s); the table is complete: "
                      "redraw it with --replot", info["report_error"])
            report = []
        write_json(info, stage / "sweep.json")
        return out_dir.commit([*TABLES, *report], completed=finished)


def replot(out: str | Path, *, figure_format: str = "png") -> list[Path]:
    """Redraw the report of the sweep in ``out`` from its table alone (no simulation)."""
    import json

    from snake_mj.studies.sweep.table import read_table
    out = Path(out)
    try:
        info = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise cfg.ConfigError(f"--out {out}: no readable sweep.json ({exc})") from None
    rows = read_table(out / "sweep.parquet")
    files = planned_report_files(info, figure_format)
    out_dir = OutputDir(out, planned=files)
    with out_dir as stage:
        written = write_report(rows, info, stage, fmt=figure_format)
        return out_dir.commit(written, keep=[f for f in TABLES if (out / f).exists()])


def _bar(total: int, enabled: bool):
    if not (enabled and total and sys.stderr.isatty()):
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="run", leave=False, smoothing=0.1)
