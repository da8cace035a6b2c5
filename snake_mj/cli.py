"""The ``snake-mj`` command line.

Exit codes: 0 done, 2 bad input (config values, files, arguments; nothing is written),
1 the run failed (divergence, an exception inside the run, an interruption by Ctrl-C, SIGTERM
or SIGHUP; what ran is written), or an output could not be written.

Each subcommand validates everything before it creates a file, then runs, then writes through
:class:`snake_mj.core.output_dir.OutputDir` (staging, manifest, nothing of the user's overwritten).
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import threading
from pathlib import Path

from snake_mj.core import config as cfg
from snake_mj.plants import PLANTS

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so every bad input takes one path."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sub = self.prog.partition(" ")[2]
        raise cfg.ConfigError(f"{sub}: {message}" if sub else message)


MAX_FPS = 240.0
"""Upper bound of --fps [1/s]."""
MAX_FRAMES = 200_000
"""Upper bound of a video's frames (duration x fps + 1): about 1.9 h of simulated time at 30 fps."""


def _positive(name: str, high: float = math.inf):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: expected a number") from None
        if not (math.isfinite(v) and 0 < v <= high):
            raise argparse.ArgumentTypeError(
                f"{name} = {text!r}: allowed range is (0, {'inf)' if high == math.inf else f'{high:g}]'}")
        return v
    return conv


def _finite(name: str):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: expected a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be a finite number")
        return v
    return conv


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="snake-mj", description="Formation control of snake robots, validated on "
                "the paper's simplified model and on MuJoCo full dynamics.")
    p.add_argument("--version", action="version", version=f"snake-mj {_version()}")
    p.add_argument("--debug", action="store_true",
                   help="print the traceback of an exception inside a run (it always goes to "
                   "error.log in the output directory)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a scenario in closed loop")
    run.add_argument("config", type=Path, help="scenario TOML file")
    run.add_argument("--plant", choices=PLANTS, default="simplified")
    run.add_argument("--duration", type=_positive("--duration"), help="simulated time [s]")
    run.add_argument("--out", type=Path, help="output directory (default out/<scenario>-<plant>)")
    _add_output_flags(run)

    demo = sub.add_parser("demo", help="the paper's triangle on MuJoCo with every output "
                          "(video, recording, figures, metrics) in out/demo/")
    demo.add_argument("--duration", type=_positive("--duration"))
    demo.add_argument("--out", type=Path, default=Path("out") / "demo")
    _add_output_flags(demo)

    gait = sub.add_parser("gait", help="run the gait open-loop (no heading or speed control)")
    gait.add_argument("config", type=Path)
    gait.add_argument("--plant", choices=PLANTS, default="simplified")
    gait.add_argument("--amplitude", type=_positive("--amplitude"), required=True,
                      help="gait amplitude: metres on the simplified plant, radians on MuJoCo")
    gait.add_argument("--phase", type=_finite("--phase"), required=True,
                      help="phase shift between joints [deg]")
    gait.add_argument("--omega", type=_finite("--omega"), required=True,
                      help="gait frequency λ̇ [rad/s]")
    gait.add_argument("--duration", type=_positive("--duration"))
    gait.add_argument("--kp", type=_positive("--kp"), help="servo gain [N m/rad] (MuJoCo)")
    gait.add_argument("--kd", type=_positive("--kd"), help="servo gain [N m s/rad] (MuJoCo)")
    gait.add_argument("--out", type=Path)
    gait.add_argument("--quiet", action="store_true")
    _add_force(gait)
    rg = sub.add_parser("regress", help="run the regression scenarios against the baseline")
    rg.add_argument("--scenarios", type=Path, help="directory of regression scenario TOMLs "
                    "(default experiments/regression)")
    rg.add_argument("--baseline", type=Path, help="baseline JSON (default <scenarios>/baseline.json)")
    rg.add_argument("--only", help="run only the scenario of this name")
    rg.add_argument("--update", action="store_true",
                    help="rewrite the baseline (with measured tolerances) and print the diff")
    rg.add_argument("--all", action="store_true", help="list every metric, not only failures")
    rg.add_argument("--lenient", action="store_true",
                    help="let improvements of error metrics pass (local use; CI fails on them)")
    rg.add_argument("--check-tolerances", action="store_true",
                    help="re-measure the tolerances (two extra runs per case) and fail when a "
                    "committed one differs from its re-measured value by more than "
                    "snake_mj.analysis.regress.DRIFT_FACTOR")

    tr = sub.add_parser("transfer", help="run a scenario on both plants and compare")
    tr.add_argument("config", type=Path)
    tr.add_argument("--duration", type=_positive("--duration"))
    tr.add_argument("--out", type=Path, help="output directory (default out/<scenario>-transfer)")
    tr.add_argument("--quiet", action="store_true")
    _add_force(tr)

    fg = sub.add_parser("figures", help="the paper's Figs 3-11 (simplified plant)")
    fg.add_argument("--out", type=Path, default=Path("out") / "figures",
                    help="output directory (default out/figures); records go to <out>/data/")
    fg.add_argument("--replot", action="store_true",
                    help="re-plot from the saved <out>/data/*.npz without simulating")
    fg.add_argument("--experiments", type=Path,
                    help="directory of paper_single.toml and paper_formation.toml "
                    "(default the package's experiments/)")
    fg.add_argument("--duration", type=_positive("--duration"),
                    help="simulated time [s] of the runs (default the scenarios')")
    _add_force(fg)
    return p


def _add_output_flags(p: argparse.ArgumentParser) -> None:
    for name, what in (("video", "the offscreen MP4 video"), ("rrd", "the rerun recording run.rrd"),
                       ("figures", "the PNG figures")):
        p.add_argument(f"--{name}", action=argparse.BooleanOptionalAction, default=True,
                       help=f"write {what} (default: yes)")
    p.add_argument("--camera", choices=("track", "top"), default="track",
                   help="video camera: 'track' follows the formation, 'top' is fixed")
    p.add_argument("--fps", type=_positive("--fps", MAX_FPS), default=30.0,
                   help=f"video frame rate [1/s], at most {MAX_FPS:g}")
    p.add_argument("--size", default="640x480", help="video resolution WIDTHxHEIGHT [px]")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary table")
    _add_force(p)


def _add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="replace files in --out that an earlier snake_mj run did not write "
                   "(by default such a name clash is refused)")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("snake_mj")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "unknown"


def safe_name(name: str) -> str:
    """A scenario name as a single, harmless path component (for default output folders)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scenario"


def _video_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and 16 <= int(w) <= 4096 and 16 <= int(h) <= 4096):
        raise cfg.ConfigError(f"--size = {text!r}: expected WIDTHxHEIGHT with each in [16, 4096]")
    return int(w), int(h)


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


def _report_failure(args, record, out_dir: Path, what: str = "run") -> None:
    where = f"; traceback in {out_dir / 'error.log'}" if record.meta.get("traceback") else ""
    print(f"snake-mj: {what} failed: {record.meta['failure']}{where}; writing what ran",
          file=sys.stderr)
    if args.debug and record.meta.get("traceback"):
        print(record.meta["traceback"], file=sys.stderr, end="")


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
    """Run ``sc`` on ``plant`` and write every requested output into ``out_dir``."""
    from snake_mj.analysis.metrics import summary_table
    from snake_mj.core.output_dir import OutputDir, OutputOptions, planned_files, write_outputs
    from snake_mj.presentation.progress import progress_bar
    from snake_mj.simulation.runner import RunFailed, make_controller, simulate

    opts = OutputOptions(rrd=args.rrd, video=args.video, figures=args.figures, camera=args.camera,
                         fps=args.fps, size=_video_size(args.size))
    if opts.video:
        frames = int(sc.simulation.duration * opts.fps) + 1
        if frames > MAX_FRAMES:
            raise cfg.ConfigError(f"--fps {opts.fps:g}: the video would have {frames} frames over "
                                  f"{sc.simulation.duration:g} s (at most {MAX_FRAMES}); lower --fps "
                                  "or pass --no-video")
    controller = make_controller(sc, search)  # a user's controller that fails to load is bad input
    out = OutputDir(out_dir, planned=planned_files(opts), force=args.force)
    video = None
    code = EXIT_OK
    with out as stage:
        try:
            if opts.video:  # drawn while the run goes, by a worker process
                from snake_mj.presentation.video import VideoStream
                try:  # the run never waits for it when files follow: its backlog is drawn meanwhile
                    video = VideoStream(sc, stage / "video.mp4", fps=opts.fps,
                                        width=opts.size[0], height=opts.size[1], camera=opts.camera,
                                        max_lag=None if opts.rrd or opts.figures else 1.0)
                except ValueError as exc:
                    raise cfg.ConfigError(f"video: {exc}") from None
                video.start()
            with progress_bar(sc.simulation.duration, enabled=not args.quiet) as progress:
                try:
                    record = simulate(sc, plant=plant, controller=controller, progress=progress,
                                      observers=[video] if video is not None else ())
                except RunFailed as exc:
                    record, code = exc.record, EXIT_FAILED
            if code != EXIT_OK:
                _report_failure(args, record, out.path)
            metrics, written, errors = write_outputs(record, stage, opts, video=video)
            for e in errors:
                print(f"snake-mj: could not write {e}", file=sys.stderr)
            code = EXIT_FAILED if errors else code
            paths = out.commit(written, completed=bool(metrics["completed"]))
        finally:
            if video is not None:
                video.abort()  # nothing once closed; on any error: no worker, no partial file
    if not args.quiet:
        print(summary_table(metrics))
        print(f"wrote {out.path}/:")
        for path in paths:
            print(f"  {path}")
    return code


def cmd_gait(args) -> int:
    from snake_mj.control.paper import OpenLoopGait
    from snake_mj.analysis.metrics import gait_metrics, write_json
    from snake_mj.core.output_dir import OutputDir, write_error_log, write_text
    from snake_mj.simulation.runner import RunFailed, simulate

    sc = _scenario(args)
    amplitude_m = args.amplitude
    changes = {"gait.phase_shift_deg": args.phase}
    if args.plant == "mujoco":
        from snake_mj.core.joint_map import JointMap  # the map turns radians into metres
        amplitude_m = JointMap.from_scenario(sc).to_phi(args.amplitude)
        changes["mujoco.actuation"] = "servo" if (args.kp or args.kd) else sc.mujoco.actuation
        if args.kp:
            changes["mujoco.servo_kp"] = args.kp
        if args.kd:
            changes["mujoco.servo_kd"] = args.kd
    elif args.kp or args.kd:
        raise cfg.ConfigError("--kp/--kd: servo gains apply to --plant mujoco only")
    changes["gait.amplitude"] = float(amplitude_m)
    sc = sc.replace(**changes)
    out = OutputDir(_out_dir(args, sc, "-gait"), planned=["gait.json", "scenario.toml"],
                    force=args.force)
    with out as stage:
        try:
            record = simulate(sc, plant=args.plant, controller=OpenLoopGait(sc, omega=args.omega))
            code = EXIT_OK
        except RunFailed as exc:
            record, code = exc.record, EXIT_FAILED
            _report_failure(args, record, out.path)
        data = gait_metrics(record, amplitude=args.amplitude, phase_deg=args.phase, omega=args.omega)
        data["completed"] = code == EXIT_OK
        write_json(data, stage / "gait.json")
        write_text(stage / "scenario.toml", cfg.dumps_toml(sc))
        out.commit(["gait.json", "scenario.toml", *write_error_log(record, stage)],
                   completed=data["completed"])
    if not args.quiet:
        speed = data["mean_forward_speed"]
        drift = data["heading_drift"]
        print(f"mean_forward_speed = {'nan' if speed is None else f'{speed:.4f}'} m/s, "
              f"heading_drift = {'nan' if drift is None else f'{drift:+.4f}'} rad")
        print(f"wrote {out.path}/gait.json")
    return code


def cmd_transfer(args) -> int:
    from snake_mj.analysis.metrics import compute_metrics, summary_table, write_json
    from snake_mj.core.output_dir import ERROR_LOG, OutputDir, write_text
    from snake_mj.simulation.runner import RunFailed, make_controller, simulate
    from snake_mj.analysis import compare as transfer

    sc = _scenario(args)
    controllers = {plant: make_controller(sc, _search(args)) for plant in ("simplified", "mujoco")}
    files = ["timeseries_simplified.npz", "timeseries_mujoco.npz", "transfer.json", "transfer.md",
             "scenario.toml", *(f"figures/{n}" for n in transfer.OVERLAY_FILES)]
    out = OutputDir(args.out if args.out is not None else
                    Path("out") / f"{safe_name(sc.name)}-transfer", planned=files, force=args.force)
    records, code, traces = {}, EXIT_OK, []
    with out as stage:
        for plant in ("simplified", "mujoco"):
            try:
                records[plant] = simulate(sc, plant=plant, controller=controllers[plant])
            except RunFailed as exc:
                records[plant], code = exc.record, EXIT_FAILED
                _report_failure(args, exc.record, out.path, what=f"{plant} run")
                if exc.record.meta.get("traceback"):
                    traces.append(f"{plant}: {exc.record.meta['failure']}\n\n{exc.record.meta['traceback']}")
            records[plant].save(stage / f"timeseries_{plant}.npz")
        metrics = {plant: compute_metrics(rec) for plant, rec in records.items()}
        result = transfer.compare(metrics["simplified"], metrics["mujoco"])
        settings = transfer.mujoco_settings(records["mujoco"])
        result["mujoco_settings"] = settings
        write_json(result, stage / "transfer.json")
        write_text(stage / "transfer.md", transfer.markdown(result, settings))
        write_text(stage / "scenario.toml", cfg.dumps_toml(sc))
        plots = transfer.plot_overlays(records["simplified"], records["mujoco"], stage / "figures")
        if traces:
            write_text(stage / ERROR_LOG, "\n\n".join(traces))
        out.commit(files + ([ERROR_LOG] if traces else []), completed=code == EXIT_OK)
    if not args.quiet:
        for plant in ("simplified", "mujoco"):
            print(summary_table(metrics[plant]))
        print(f"wrote {out.path}/ (transfer.json, transfer.md, timeseries_*.npz, {len(plots)} plots in figures/)")
    return code


def cmd_regress(args) -> int:
    from snake_mj.analysis import regress
    from snake_mj.analysis.metrics import write_json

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
        new = regress.make_baseline(cases)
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
    from snake_mj.presentation.figures import FiguresIncomplete, paper_figure_files, paper_figures
    from snake_mj.core.output_dir import OutputDir

    if args.replot and args.duration is not None:
        raise cfg.ConfigError("--duration: --replot re-plots the saved records and simulates nothing")
    files = paper_figure_files()
    out = OutputDir(args.out, planned=[f for f in files if not (args.replot and f.startswith("data/"))],
                    force=args.force)
    with out as stage:
        try:
            paper_figures(args.out, resimulate=not args.replot, simulate_missing=not args.replot,
                          experiments_dir=args.experiments, duration=args.duration, stage=stage)
            code = EXIT_OK
        except FiguresIncomplete as exc:
            code = EXIT_FAILED
            print(f"snake-mj: {exc}", file=sys.stderr)
        written = [f for f in files if (stage / f).is_file()]
        paths = out.commit(written, keep=[f for f in files if f not in written],
                           completed=code == EXIT_OK)
    for path in paths:
        if path.suffix == ".png":
            print(path)
    return code


COMMANDS = {"regress": cmd_regress, "run": cmd_run, "demo": cmd_demo, "gait": cmd_gait, "transfer": cmd_transfer,
            "figures": cmd_figures}


_SIGNALS = ("SIGTERM", "SIGHUP")
"""Termination signals handled like Ctrl-C: the run stops and what ran is written."""


def _on_signal(signum, frame):
    from snake_mj.simulation.runner import Interrupted
    for name in _SIGNALS:  # once: the clean-up that follows is not interrupted again
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    raise Interrupted(signal.Signals(signum).name)


def main(argv: list[str] | None = None, *, restore_signals: bool = True) -> int:
    """Run one ``snake-mj`` command; return its exit code. SIGTERM and SIGHUP are handled like
    Ctrl-C while it runs (the handlers before it are put back unless ``restore_signals`` is
    False)."""
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for name in _SIGNALS:
            handlers[name] = signal.signal(getattr(signal, name), _on_signal)
    try:
        args = build_parser().parse_args(argv)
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
        print(f"snake-mj: error: {exc.filename or ''}: {exc.strerror or exc}; the output "
              "directory was left as it was", file=sys.stderr)
        return EXIT_FAILED
    finally:
        for name, old in handlers.items():
            signal.signal(getattr(signal, name), old if restore_signals else signal.SIG_IGN)


def console_main() -> int:
    """The ``snake-mj`` executable: :func:`main`, then termination signals ignored while the
    interpreter exits (the outputs are in place by then; a signal in those last moments would
    otherwise end the process with -SIGTERM instead of main's exit code)."""
    code = main(restore_signals=False)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console_main())
