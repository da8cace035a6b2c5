"""The ``snake-mj`` argument parser: every subcommand, flag, default and bound.

It owns the command line's shape and the per-flag checks (a bad value is a ConfigError naming the
flag and its allowed range: exit 2); what each command does is :mod:`snake_mj.cli`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from snake_mj.core import config as cfg
from snake_mj.plants import PLANTS
from snake_mj.presentation.figures.style import FIGURE_FORMATS
from snake_mj.presentation.video.cameras import CAMERAS
from snake_mj.studies.run import MAX_FPS, SIZE_RANGE


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so every bad input takes one path."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sub = self.prog.partition(" ")[2]
        raise cfg.ConfigError(f"{sub}: {message}" if sub else message)




def _number(name: str, cast, ok, allowed: str):
    def conv(text: str):
        try:
            v = cast(text)
        except ValueError:
            what = "an integer" if cast is int else "a number"
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: expected {what}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: {allowed}")
        return v
    return conv


def _positive(name: str, high: float = math.inf):
    return _number(name, float, lambda v: math.isfinite(v) and 0 < v <= high,
                   f"allowed range is (0, {'inf)' if high == math.inf else f'{high:g}]'}")


def _declared(name: str, path: str):
    """A flag that sets the scenario field ``path``: held to the range declared for it
    (:func:`snake_mj.core.config.field_range`), so the flag and the scenario state one range."""
    rng = cfg.field_range(path)
    return _number(name, float, lambda v: v in rng, f"allowed range is {rng}")


def _count(name: str, high: int):
    return _number(name, int, lambda v: 1 <= v <= high, f"allowed range is [1, {high}]")


def _finite(name: str):
    return _number(name, float, math.isfinite, "must be a finite number")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="snake-mj", description="Formation control of snake robots, validated on "
                "the paper's simplified model and on MuJoCo full dynamics.")
    p.add_argument("--version", action="version", version=f"snake-mj {_version()}")
    p.add_argument("--debug", action="store_true",
                   help="print the traceback of an exception inside a run (it always goes to "
                   "error.log in the output directory)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a scenario in closed loop (simplified plant unless --plant mujoco)")
    run.add_argument("config", type=Path, help="scenario TOML file")
    run.add_argument("--plant", choices=PLANTS, default="simplified",
                     help="default: simplified, the paper's model (the reference the transfer is measured "
                     "against); mujoco: the N-link rigid-body snakes (what snake-mj demo runs)")
    run.add_argument("--duration", type=_declared("--duration", "simulation.duration"), help="simulated time [s]")
    run.add_argument("--out", type=Path, help="output directory (default out/<scenario>-<plant>)")
    _add_output_flags(run)

    demo = sub.add_parser("demo", help="the paper's triangle on MuJoCo with every output "
                          "(video, recording, figures, metrics) in out/demo/")
    demo.add_argument("--duration", type=_declared("--duration", "simulation.duration"))
    demo.add_argument("--out", type=Path, default=Path("out") / "demo")
    _add_output_flags(demo)

    gait = sub.add_parser("gait", help="run the gait open-loop (no heading or speed control)")
    gait.add_argument("config", type=Path)
    gait.add_argument("--plant", choices=PLANTS, default="simplified")
    gait.add_argument("--amplitude", type=_positive("--amplitude"), required=True,
                      help="gait amplitude: metres on the simplified plant, radians on MuJoCo")
    gait.add_argument("--phase", type=_declared("--phase", "gait.phase_shift_deg"), required=True,
                      help="phase shift between joints [deg]")
    gait.add_argument("--omega", type=_finite("--omega"), required=True,
                      help="gait frequency λ̇ [rad/s]")
    gait.add_argument("--duration", type=_declared("--duration", "simulation.duration"))
    gait.add_argument("--kp", type=_declared("--kp", "mujoco.servo_kp"), help="servo gain [N m/rad] (MuJoCo)")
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
    tr.add_argument("--duration", type=_declared("--duration", "simulation.duration"))
    tr.add_argument("--out", type=Path, help="output directory (default out/<scenario>-transfer)")
    tr.add_argument("--calibrated", type=Path, metavar="FILE",
                    help="a scenario TOML with a calibrated [model] (everything else as CONFIG): "
                    "also runs MuJoCo under that controller model, three columns")
    tr.add_argument("--video", action="store_true", help="also video.mp4: the simplified run's "
                    "snakes as ghosts over MuJoCo's (--camera, --fps, --size, --no-caption)")
    _add_video_flags(tr)
    tr.add_argument("--quiet", action="store_true")
    _add_figure_format(tr)
    _add_force(tr)

    ca = sub.add_parser("calibrate", help="fit the simplified model (c_t, c_n, λ1, λ2) to "
                        "open-loop MuJoCo runs; write a scenario whose controller believes it")
    ca.add_argument("config", type=Path, help="scenario TOML file")
    ca.add_argument("--duration", type=_declared("--duration", "simulation.duration"),
                    help="simulated time of each experiment [s] (default 24)")
    ca.add_argument("--closed-loop", type=_finite("--closed-loop"), metavar="S",
                    help="the closed-loop check's runs [s]: the scenario on MuJoCo and on the "
                    "calibrated model (default the scenario's duration, at least 20; 0: no check)")
    ca.add_argument("--out", type=Path,
                    help="output directory (default out/<scenario>-calibration)")
    ca.add_argument("--quiet", action="store_true")
    _add_force(ca)

    sw = sub.add_parser("sweep", help="run every point of a sweep file on its plants: the "
                        "table (Parquet, CSV) and the envelope report")
    sw.add_argument("sweep", type=Path, help="sweep TOML file (docs/sweeps.md)")
    sw.add_argument("--out", type=Path, help="output directory (default out/<sweep>-sweep)")
    sw.add_argument("--workers", type=_count("--workers", 1024),
                    help="local worker processes (default: the machine's cores); with --ray "
                    "local, the local Ray instance's CPUs")
    sw.add_argument("--ray", metavar="ADDRESS",
                    help="run on Ray: a cluster address, 'auto' (the cluster `ray start` runs "
                    "here or RAY_ADDRESS names) or 'local' (a fresh local instance)")
    sw.add_argument("--ray-timeout", type=_positive("--ray-timeout", 3600), metavar="S",
                    help="how long to wait for the Ray cluster at --ray ADDRESS to answer [s] "
                    "(default 30); then exit 2")
    sw.add_argument("--resume", action="store_true",
                    help="continue the sweep in --out: run only the points without a row")
    sw.add_argument("--convergence", action="store_true",
                    help="run each MuJoCo point at half the physics step too: Richardson "
                    "estimates of each metric's step error (step_error.* columns)")
    sw.add_argument("--quick", action="store_true",
                    help="the sweep file's [quick] variant (fewer points, shorter runs)")
    sw.add_argument("--replot", action="store_true",
                    help="redraw the report from --out's table; simulate nothing")
    sw.add_argument("--contact-sheet", nargs="?", const="boundary", metavar="POINTS",
                    help="also contact_sheet.png: a frame of each point either side of the "
                    "failure boundary, or of POINTS (indices: 3,4,9), each simulated again")
    sw.add_argument("--quiet", action="store_true")
    _add_figure_format(sw)
    _add_force(sw)

    wu = sub.add_parser("warmup", help="compile the numba kernels now (or load them from the "
                        "cache) and say what it did: a machine's first run or sweep task then "
                        "does not spend its first minute or two compiling (docs/sweeps.md)")
    wu.add_argument("--plant", choices=PLANTS, action="append",
                    help="only this plant's kernels (repeat for both; default both)")

    md = sub.add_parser("models", help="regenerate or check the committed MJCF files (models/)")
    mg = md.add_mutually_exclusive_group(required=True)
    mg.add_argument("--write", metavar="DIR", type=Path, help="write the models under DIR")
    mg.add_argument("--check", metavar="DIR", type=Path,
                    help="exit 1 if regenerating DIR would change it")
    _add_force(md)

    fg = sub.add_parser("figures", help="the paper's Figs 3-11 (simplified plant)")
    fg.add_argument("--out", type=Path, default=Path("out") / "figures",
                    help="output directory (default out/figures); records go to <out>/data/")
    fg.add_argument("--replot", action="store_true",
                    help="re-plot from the saved <out>/data/*.npz without simulating")
    fg.add_argument("--experiments", type=Path,
                    help="directory of paper_single.toml and paper_formation.toml "
                    "(default the package's experiments/)")
    fg.add_argument("--duration", type=_declared("--duration", "simulation.duration"),
                    help="simulated time [s] of the runs (default the scenarios')")
    _add_figure_format(fg)
    _add_force(fg)
    return p


def _add_output_flags(p: argparse.ArgumentParser) -> None:
    for name, what in (("video", "the offscreen MP4 video"), ("rrd", "the rerun recording run.rrd"),
                       ("figures", "the figures")):
        p.add_argument(f"--{name}", action=argparse.BooleanOptionalAction, default=True,
                       help=f"write {what} (default: yes)")
    _add_video_flags(p)
    _add_figure_format(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary table")
    _add_force(p)


def _add_video_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--caption", action=argparse.BooleanOptionalAction, default=True,
                   help="captions (scenario, plant, time, errors) in the video (default: yes)")
    p.add_argument("--camera", choices=CAMERAS, default="track",
                   help="video camera: 'track' follows the formation, 'top' is fixed")
    p.add_argument("--fps", type=_positive("--fps", MAX_FPS), default=30.0,
                   help=f"video frame rate [1/s], at most {MAX_FPS:g}")
    p.add_argument("--size", default="640x480", help="video resolution WIDTHxHEIGHT [px]")


def _add_figure_format(p: argparse.ArgumentParser) -> None:
    p.add_argument("--figure-format", choices=FIGURE_FORMATS, default="png",
                   help="file format of the figures (default png)")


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


def video_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    lo, hi = SIZE_RANGE
    if not (sep and w.isdigit() and h.isdigit() and lo <= int(w) <= hi and lo <= int(h) <= hi):
        raise cfg.ConfigError(f"--size = {text!r}: expected WIDTHxHEIGHT with each in [{lo}, {hi}]")
    return int(w), int(h)
