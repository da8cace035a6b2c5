"""The ``snake-mj`` command line.

Exit codes: 0 done, 2 bad input (config values, files, arguments; nothing is written),
1 the run failed (divergence, an exception inside the run, an interruption by Ctrl-C, SIGTERM
or SIGHUP; what ran is written, except by calibrate and regress, which have no partial result
to write), or an output could not be written.

Each subcommand validates everything before it creates a file, then runs, then writes through
:class:`snake_mj.core.output_dir.OutputDir` (staging, manifest, nothing of the user's overwritten).
The parser (flags, defaults, bounds) is :mod:`snake_mj.cli.parser`; ``python -m snake_mj.cli``
is the executable.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import sys
import threading
from pathlib import Path


def _early_signal(signum, frame):
    _EARLY_SIGNALS.append(signum)


_EARLY_SIGNALS: list[int] = []
"""Signals that came while this module imported its (heavy) dependencies, as the executable:
:func:`main` answers them as it would during a run (exit 1, nothing written)."""
if (sys.argv[:1] == ["-m"] or os.path.basename(sys.argv[0]) == "snake-mj") \
        and threading.current_thread() is threading.main_thread():
    for _name in ("SIGTERM", "SIGHUP", "SIGINT"):
        signal.signal(getattr(signal, _name), _early_signal)

from snake_mj.core import config as cfg  # noqa: E402 - after the early signal handlers
from snake_mj.core.output_dir import MANIFEST  # noqa: E402
from snake_mj.cli.parser import build_parser, video_size
from snake_mj.presentation.video import select_gl_backend
from snake_mj.studies.run import OutputOptions

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def safe_name(name: str) -> str:
    """A scenario name as a single, harmless path component (for default output folders)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scenario"


def _scenario(args) -> cfg.Scenario:
    sc = cfg.load(args.config)
    if getattr(args, "duration", None) is not None:
        sc = sc.replace(**{"simulation.duration": args.duration})
    return sc


def _out_dir(args, sc: cfg.Scenario, suffix: str = "") -> Path:
    return args.out if args.out is not None else Path("out") / f"{safe_name(sc.name)}-{args.plant}{suffix}"


def _search(args) -> list[Path]:
    """Where a scenario's controller module is looked for first: the scenario file's folder,
    then the working directory."""
    config = getattr(args, "config", None)
    dirs = ([config.resolve().parent] if config is not None else []) + [Path.cwd()]
    return list(dict.fromkeys(dirs))


def _debug_trace(args, *records) -> None:
    """With --debug, the tracebacks of failed runs on stderr (they are in error.log anyway)."""
    for record in records:
        if args.debug and record.meta.get("traceback"):
            print(record.meta["traceback"], file=sys.stderr, end="")


COMPILE_NOTE_S = 2.0
"""Compilation longer than this [s] is reported at the end of a command."""


def _compile_note(args) -> None:
    """Say so when this command compiled kernels (a machine's first run; numba caches them).
    Only numba's compiler time counts (:func:`snake_mj.core.compiled.compile_seconds`): a cache
    load slowed by a busy machine is no compilation and gets no note."""
    from snake_mj.core import compiled
    total = compiled.compile_seconds()
    if total > COMPILE_NOTE_S and not getattr(args, "quiet", False):
        print(f"snake-mj: {total:.1f} s of this run went to compiling kernels (numba), once per "
              "machine: later runs load them from the cache", file=sys.stderr)


def cmd_run(args) -> int:
    sc = _scenario(args)
    return _run_with_outputs(args, sc, args.plant, _out_dir(args, sc), _search(args))


def cmd_demo(args) -> int:
    from snake_mj.core.paths import experiments_dir
    path = experiments_dir() / "paper_formation.toml"
    sc = cfg.load(path)
    if args.duration is not None:
        sc = sc.replace(**{"simulation.duration": args.duration})
    return _run_with_outputs(args, sc, "mujoco", args.out, [path.parent, Path.cwd()])


def _run_with_outputs(args, sc: cfg.Scenario, plant: str, out_dir: Path, search) -> int:
    """:func:`snake_mj.studies.run.run` with the command's flags; print its summary."""
    from snake_mj.analysis.metrics import summary_table
    from snake_mj.studies.run import run

    opts = OutputOptions(rrd=args.rrd, video=args.video, figures=args.figures, camera=args.camera,
                         fps=args.fps, size=video_size(args.size),
                         figure_format=args.figure_format, caption=args.caption)
    result = run(sc, out=out_dir, plant=plant, outputs=opts, search=search, force=args.force,
                 progress=not args.quiet)
    _debug_trace(args, result.record)
    _compile_note(args)
    if not args.quiet:
        print(summary_table(result.metrics))
        print(f"wrote {result.out}/:")
        for path in [*result.files, result.out / MANIFEST]:
            print(f"  {path}")
    return EXIT_OK if result.ok else EXIT_FAILED


def _wrote(out: Path, names) -> str:
    """The "wrote" line of a command: its output directory and the files of this run there
    (relative names), the manifest (snake_mj.core.output_dir) last."""
    return f"wrote {out}/ ({', '.join([*map(str, names), MANIFEST])})"


def cmd_gait(args) -> int:
    from snake_mj.studies.gait import gait_scenario, run_gait

    sc = gait_scenario(_scenario(args), plant=args.plant, amplitude_rad=args.amplitude,
                       phase_deg=args.phase, servo_kp=args.kp, servo_kd=args.kd)
    result = run_gait(sc, out=_out_dir(args, sc, "-gait"), plant=args.plant, omega=args.omega,
                      force=args.force, amplitude=args.amplitude, phase_deg=args.phase)
    data = result.data
    if not args.quiet:
        speed = data["mean_forward_speed"]
        drift = data["heading_drift"]
        print(f"mean_forward_speed = {'nan' if speed is None else f'{speed:.4f}'} m/s, "
              f"heading_drift = {'nan' if drift is None else f'{drift:+.4f}'} rad")
        print(_wrote(result.out, [f.relative_to(result.out) for f in result.files]))
    return EXIT_OK if data["completed"] else EXIT_FAILED


def cmd_transfer(args) -> int:
    from snake_mj.analysis.metrics import summary_table
    from snake_mj.analysis.compare import RUN_TITLES, RUNS3
    from snake_mj.studies.transfer import PLANTS as BOTH, check_same_plant, run_transfer

    sc = _scenario(args)
    calibrated = None
    if args.calibrated is not None:
        calibrated = cfg.load(args.calibrated)
        if args.duration is not None:
            calibrated = calibrated.replace(**{"simulation.duration": args.duration})
        check_same_plant(sc, calibrated, what=f"--calibrated {args.calibrated}")
    out = args.out if args.out is not None else Path("out") / f"{safe_name(sc.name)}-transfer"
    video = OutputOptions(camera=args.camera, fps=args.fps, size=video_size(args.size),
                          caption=args.caption) if args.video else None
    result = run_transfer(sc, out=out, search=_search(args), force=args.force,
                          figure_format=args.figure_format, calibrated=calibrated, video=video)
    _debug_trace(args, *result.records.values())
    _compile_note(args)
    if not args.quiet:
        for plant in BOTH if calibrated is None else RUNS3:
            if calibrated is not None:
                print(f"-- {RUN_TITLES[plant]}")
            print(summary_table(result.metrics[plant]))
        runs = [*(BOTH if calibrated is None else RUNS3), *(k for k in result.metrics
                                                            if k not in BOTH + RUNS3)]
        print("outcome: " + ", ".join(f"{k} {result.metrics[k].get('outcome') or '—'}" for k in runs))
        top = [f.name for f in result.files if f.parent == result.out]
        n_plots = sum(1 for f in result.files if f.parent == result.out / "figures")
        print(_wrote(result.out, [*top, f"{n_plots} plots in figures/"]))
    return EXIT_OK if result.completed else EXIT_FAILED


def cmd_calibrate(args) -> int:
    from snake_mj.analysis.calibration import CalibrationFailed
    from snake_mj.studies.calibrate import DURATION_S, run_calibration

    sc = cfg.load(args.config)
    out = args.out if args.out is not None else Path("out") / f"{safe_name(sc.name)}-calibration"
    try:
        study = run_calibration(sc, out=out, force=args.force,
                                duration=args.duration if args.duration is not None else DURATION_S,
                                closed_loop_s=args.closed_loop)
    except CalibrationFailed as exc:
        print(f"snake-mj: calibration failed: {exc}; {out} was left as it was", file=sys.stderr)
        return EXIT_FAILED
    _compile_note(args)
    if not args.quiet:
        print("\n".join(study.summary()))
    return EXIT_OK


def cmd_regress(args) -> int:
    try:
        return _regress(args)
    except KeyboardInterrupt as exc:   # it writes only with --update, once every case ran
        print(f"snake-mj: interrupted ({str(exc) or 'SIGINT'}); nothing was written, the "
              "baseline is as it was", file=sys.stderr)
        return EXIT_FAILED


def _regress(args) -> int:
    from snake_mj.analysis import regress
    from snake_mj.core.output_dir import write_json

    directory = args.scenarios
    if directory is None:
        from snake_mj.core.paths import experiments_dir
        directory = experiments_dir() / "regression"
    baseline_path = args.baseline or directory / "baseline.json"
    cases = regress.load_cases(directory, args.only)
    if args.update and (args.check_tolerances or args.lenient):
        raise cfg.ConfigError("--update: cannot be combined with --check-tolerances or --lenient")
    if args.check_tolerances:
        rows = regress.check_tolerances(cases, regress.load_baseline(baseline_path))
        print(regress.tolerance_table(rows))
        if any(r.failed for r in rows):
            print("snake-mj: regression: committed tolerances drifted from their measurement; "
                  "re-measure them with --update", file=sys.stderr)
            return EXIT_FAILED
        return EXIT_OK
    if args.update:
        old = regress.load_baseline(baseline_path) if baseline_path.exists() else None
        new = regress.make_baseline(cases, progress=print)
        if old is not None and args.only is not None:  # keep the other cases
            merged = dict(old, versions=new["versions"])
            merged["cases"] = {**old["cases"], **new["cases"]}
            new = merged
        write_json(new, baseline_path)
        print(regress.diff_baselines(old, new))
        print(f"wrote {baseline_path}")
        return EXIT_OK
    baseline = regress.load_baseline(baseline_path)
    rows = regress.check(cases, baseline, lenient=args.lenient)
    print(regress.table(rows, all_rows=args.all))
    if any(r.failed for r in rows):
        print("snake-mj: regression:\n" + regress.failure_message(rows), file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_figures(args) -> int:
    from snake_mj.core.output_dir import OutputDir
    from snake_mj.studies.paper_figures import FiguresIncomplete, paper_figure_files, paper_figures

    if args.replot and args.duration is not None:
        raise cfg.ConfigError("--duration: --replot re-plots the saved records and simulates nothing")
    files = paper_figure_files(args.figure_format)
    out = OutputDir(args.out, planned=[f for f in files if not (args.replot and f.startswith("data/"))],
                    force=args.force)
    with out as stage:
        try:
            paper_figures(args.out, resimulate=not args.replot, simulate_missing=not args.replot,
                          experiments_dir=args.experiments, duration=args.duration, stage=stage,
                          fmt=args.figure_format)
            code = EXIT_OK
        except FiguresIncomplete as exc:
            code = EXIT_FAILED
            print(f"snake-mj: {exc}", file=sys.stderr)
        written = [f for f in files if (stage / f).is_file()]
        paths = out.commit(written, keep=[f for f in files if f not in written],
                           completed=code == EXIT_OK)
    for path in paths:
        if path.suffix == f".{args.figure_format}":
            print(path)
    return code


def cmd_sweep(args) -> int:
    from snake_mj.studies.sweep import spec as sweep_spec
    from snake_mj.studies.sweep.engine import replot, run_sweep
    from snake_mj.studies.sweep.sheet import parse_points
    parse_points(args.contact_sheet or "boundary")  # bad input before anything runs

    if args.replot and args.out is not None:   # the table is all it needs
        spec, out = None, args.out
    else:
        spec = sweep_spec.load_sweep(args.sweep, quick=args.quick)
        out = args.out if args.out is not None else Path("out") / f"{safe_name(spec.name)}-sweep"
    if args.replot:
        for path in replot(out, figure_format=args.figure_format):
            if not args.quiet:
                print(path)
        return _sheet(args, out)
    wait = {} if args.ray_timeout is None else {"ray_timeout": args.ray_timeout}
    try:
        result = run_sweep(spec, out=out, workers=args.workers, ray=args.ray, resume=args.resume,
                           convergence=args.convergence, force=args.force,
                           figure_format=args.figure_format, progress=not args.quiet, **wait)
    except KeyboardInterrupt as exc:
        print(f"snake-mj: sweep interrupted ({str(exc) or 'SIGINT'}); {_kept(exc, out)}",
              file=sys.stderr)
        return EXIT_FAILED
    if not args.quiet:
        for note in result.notes:
            print(note)
        print(sweep_summary(spec.name, result))
        print(_wrote(result.out, ["sweep.parquet", "sweep.csv", "sweep.json", "envelope.md"]))
    errors = result.counts.get("error", 0)
    if not result.report_written:
        return EXIT_FAILED   # logged: the report could not be drawn; --replot redraws it
    if errors:
        print(f"snake-mj: {errors} runs could not be done (status error; see the table's error "
              "column); --resume runs them again", file=sys.stderr)
    return _sheet(args, out, EXIT_FAILED if errors else EXIT_OK)


def sweep_summary(name: str, result) -> str:
    """The sweep's one-line summary: the table's rows by status, then the runs behind them
    (fewer than the rows where points share a run) and how many ran now."""
    rows, runs = len(result.rows), result.ran + result.skipped
    counts = ", ".join(f"{n} {k}" for k, n in sorted(result.counts.items()))
    share = ("one run each" if runs == rows else
             f"from {runs} run{'s' if runs != 1 else ''} (points whose runs are the same share one)")
    return (f"sweep {name}: {rows} table row{'s' if rows != 1 else ''} ({counts}), {share}; "
            f"{result.ran} run{'s' if result.ran != 1 else ''} now, {result.skipped} already done")


def _kept(exc: KeyboardInterrupt, out: Path) -> str:
    """What an interrupted sweep left in ``out``, counted (run_sweep's ``exc.sweep``, else the
    row files on disk)."""
    res = getattr(exc, "sweep", None)
    if res is not None and any(p.name == "sweep.parquet" for p in res.files):
        n = len(res.rows)
        return (f"{out}/sweep.parquet holds the {n} row{'s' if n != 1 else ''} finished "
                f"({res.ran} run now); continue with --resume" if n else
                f"no run had finished ({out}/sweep.parquet is empty); run it again")
    n = len(list((out / "rows").glob("*.parquet"))) if (out / "rows").is_dir() else 0
    return (f"{out}/rows holds {n} finished run{'s' if n != 1 else ''} (no table was written); "
            "continue with --resume" if n else f"nothing was written to {out}")


def _sheet(args, out: Path, code: int = EXIT_OK) -> int:
    """--contact-sheet: ``contact_sheet.png`` of chosen points (simulated again)."""
    if args.contact_sheet:
        from snake_mj.studies.sweep.sheet import sheet_for
        path = sheet_for(args.sweep, out, args.contact_sheet, quick=args.quick, force=args.force)
        if not args.quiet:
            print(_wrote(path.parent, [path.name]))
    return code


def cmd_warmup(args) -> int:
    from snake_mj.plants import PLANTS
    from snake_mj.simulation.warmup import warm_up
    done = warm_up(plants=tuple(dict.fromkeys(args.plant)) if args.plant else PLANTS)
    print("\n".join(done.lines()))
    return EXIT_OK


def cmd_models(args) -> int:
    from snake_mj.plants.mujoco.mjcf import generated_files, write_models

    if args.write:   # the output policy of every command (core.output_dir): --force, manifest
        from snake_mj.core.output_dir import OutputDir
        files = sorted(generated_files())
        out = OutputDir(args.write, planned=files, force=args.force, flag="--write")
        changed = write_models(args.write, check=True)
        with out as stage:
            write_models(stage)
            out.commit(files, completed=True)
        print(_wrote(args.write, changed) if changed else
              f"wrote {args.write / MANIFEST} (the models were up to date)")
        return EXIT_OK
    changed = write_models(args.check, check=True)
    for rel in changed:
        print(f"snake-mj: out of date: {args.check / rel}", file=sys.stderr)
    return EXIT_FAILED if changed else EXIT_OK


COMMANDS = {"regress": cmd_regress, "run": cmd_run, "demo": cmd_demo, "gait": cmd_gait, "transfer": cmd_transfer,
            "calibrate": cmd_calibrate, "figures": cmd_figures, "models": cmd_models, "sweep": cmd_sweep,
            "warmup": cmd_warmup}


class _StderrHandler(logging.Handler):
    """The library's log records on the current ``sys.stderr`` as ``snake-mj: <message>``
    (warnings and errors; everything with --debug)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.setFormatter(logging.Formatter("snake-mj: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno >= logging.WARNING or self.level <= logging.DEBUG:
            print(self.format(record), file=sys.stderr)


_SIGNALS = ("SIGTERM", "SIGHUP")
"""Termination signals handled like Ctrl-C: the run stops and what ran is written."""


def _deferred(signum: int, frame) -> bool:
    """Whether a signal is delivered again later instead of now, where an exception raised by
    its handler would be swallowed: while numba compiles a kernel (by one of llvmlite's
    callbacks; delivered again once it is done), inside a finaliser (``__del__``, e.g. a
    rerun stream's, run by the garbage collector: printed as "Exception ignored" and lost) and
    inside numba's own Python code outside the compiler (a kernel's first call: its dispatcher
    types the arguments and loads the cache; an exception there came back as a SystemError,
    or not at all) and inside an import (a lazy ``import mujoco`` interrupted in its C
    extension's initialisation fails as "ImportError: initialization failed"); in these three
    delivered again 10 ms later, until that code has returned."""
    from snake_mj.core import compiled
    if compiled.compiling():
        compiled.after_compile(lambda: os.kill(os.getpid(), signum))
        return True
    while frame is not None:
        module = frame.f_globals.get("__name__") or ""
        if (frame.f_code.co_name == "__del__" or module.partition(".")[0] in ("numba", "llvmlite")
                or module == "importlib._bootstrap"):
            timer = threading.Timer(0.01, os.kill, (os.getpid(), signum))
            timer.daemon = True
            timer.start()
            return True
        frame = frame.f_back
    return False


def _on_signal(signum, frame):
    if _deferred(signum, frame):
        return
    from snake_mj.simulation.runner import Interrupted
    for name in _SIGNALS:  # once: the clean-up that follows is not interrupted again
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    raise Interrupted(signal.Signals(signum).name)


def _on_sigint(signum, frame):
    if _deferred(signum, frame):
        return
    raise KeyboardInterrupt


def main(argv: list[str] | None = None, *, restore_signals: bool = True) -> int:
    """Run one ``snake-mj`` command; return its exit code. SIGTERM and SIGHUP are handled like
    Ctrl-C while it runs (the handlers before it are put back unless ``restore_signals`` is
    False)."""
    select_gl_backend()  # before anything imports mujoco: headless rendering (EGL or OSMesa)
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for name in _SIGNALS:
            handlers[name] = signal.signal(getattr(signal, name), _on_signal)
        if signal.getsignal(signal.SIGINT) in (signal.default_int_handler, _early_signal):
            handlers["SIGINT"] = signal.signal(signal.SIGINT, _on_sigint)
    log_handler = _StderrHandler()
    library_log = logging.getLogger("snake_mj")
    library_log.addHandler(log_handler)
    try:
        if _EARLY_SIGNALS:   # a signal before main: nothing ran, nothing is written
            raise KeyboardInterrupt(signal.Signals(_EARLY_SIGNALS[0]).name)
        args = build_parser().parse_args(argv)
        if args.debug:
            log_handler.setLevel(logging.DEBUG)
            library_log.setLevel(logging.DEBUG)
        return COMMANDS[args.command](args)
    except cfg.ConfigError as exc:
        print(f"snake-mj: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:  # outside the run's loop: while writing, nothing replaced
        print(f"snake-mj: interrupted ({str(exc) or 'SIGINT'}); the output directory holds "
              "the earlier run, or this run's complete files if they were already in place",
              file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # the disk filled, a file vanished: the output directory is as it was
        from snake_mj.core.output_dir import file_of
        print(f"snake-mj: error: {file_of(exc) or '(no file named)'}: {exc.strerror or exc}; the "
              "output directory was left as it was", file=sys.stderr)
        return EXIT_FAILED
    finally:
        library_log.removeHandler(log_handler)
        for name, old in handlers.items():
            signal.signal(getattr(signal, name), old if restore_signals else signal.SIG_IGN)


def console_main() -> int:
    """The ``snake-mj`` executable: :func:`main`, then termination signals ignored while the
    interpreter exits (the outputs are in place by then; a signal in those last moments would
    otherwise end the process with -SIGTERM instead of main's exit code).

    CPython remembers a KeyboardInterrupt that left code run by ``exec`` of a string (as
    dataclasses and numba run their generated code) even when :func:`main` caught it, and
    then ends ``python -m`` by killing itself with SIGINT after the interpreter has exited; a
    last ``exec`` of a string clears that flag (CPython's ``run_eval_code_obj``)."""
    code = main(restore_signals=False)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exec("pass")  # noqa: S102 - clears the uncaught-KeyboardInterrupt flag (docstring)
    return code
