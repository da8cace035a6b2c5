"""The ``snake-mj`` command line.

Exit codes: 0 done, 2 bad input (config values, files, arguments; nothing is written),
1 the run failed (divergence or interruption; what ran is written).

Each subcommand validates everything before it creates a file, then runs, then writes through
:mod:`snake_mj.outputs`.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import config as cfg
from .plants import PLANTS

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so every bad input takes one path."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise cfg.ConfigError(f"{self.prog}: {message}")


def _positive(name: str):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: expected a number") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: allowed range is (0, inf)")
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
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a scenario in closed loop")
    run.add_argument("config", type=Path, help="scenario TOML file")
    run.add_argument("--plant", choices=PLANTS, default="simplified")
    run.add_argument("--duration", type=_positive("--duration"), help="simulated time [s]")
    run.add_argument("--out", type=Path, help="output directory (default out/<scenario>-<plant>)")
    run.add_argument("--quiet", action="store_true", help="no summary table")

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
    return p


def _scenario(args) -> cfg.Scenario:
    sc = cfg.load(args.config)
    if getattr(args, "duration", None) is not None:
        sc = sc.replace(**{"simulation.duration": args.duration})
    return sc


def _out_dir(args, sc: cfg.Scenario, suffix: str = "") -> Path:
    return args.out if args.out is not None else Path("out") / f"{sc.name}-{args.plant}{suffix}"


def cmd_run(args) -> int:
    from .metrics import summary_table
    from .outputs import prepare_dir, write_run
    from .runner import RunFailed, simulate

    sc = _scenario(args)
    out = prepare_dir(_out_dir(args, sc))
    try:
        record = simulate(sc, plant=args.plant)
        code = EXIT_OK
    except RunFailed as exc:
        record, code = exc.record, EXIT_FAILED
        print(f"snake-mj: {exc}", file=sys.stderr)
    metrics = write_run(record, out)
    if not args.quiet:
        print(summary_table(metrics))
        print(f"wrote {out}/ (metrics.json, timeseries.npz, scenario.toml)")
    return code


def cmd_gait(args) -> int:
    from .control.paper import OpenLoopGait
    from .metrics import gait_metrics, write_json
    from .outputs import prepare_dir, write_text
    from .runner import RunFailed, simulate

    sc = _scenario(args)
    amplitude_m = args.amplitude
    changes = {"gait.phase_shift_deg": args.phase}
    if args.plant == "mujoco":
        from .plants.mujoco.joint_map import JointMap  # the map turns radians into metres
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
    out = prepare_dir(_out_dir(args, sc, "-gait"))
    try:
        record = simulate(sc, plant=args.plant, controller=OpenLoopGait(sc, omega=args.omega))
        code = EXIT_OK
    except RunFailed as exc:
        record, code = exc.record, EXIT_FAILED
        print(f"snake-mj: {exc}", file=sys.stderr)
    data = gait_metrics(record, amplitude=args.amplitude, phase_deg=args.phase, omega=args.omega)
    data["completed"] = code == EXIT_OK
    write_json(data, out / "gait.json")
    write_text(out / "scenario.toml", cfg.dumps_toml(sc))
    if not args.quiet:
        print(f"mean_forward_speed = {data['mean_forward_speed']:.4f} m/s, "
              f"heading_drift = {data['heading_drift']:+.4f} rad")
        print(f"wrote {out}/gait.json")
    return code


COMMANDS = {"run": cmd_run, "gait": cmd_gait}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except cfg.ConfigError as exc:
        print(f"snake-mj: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
