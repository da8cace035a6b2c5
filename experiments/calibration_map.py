"""Where even a calibrated simplified model stops describing the MuJoCo snake.

    python experiments/calibration_map.py [--workers 2] [--out docs/calibration_map.md]

Calibrates the simplified model (``snake-mj calibrate``: snake_mj.studies.calibrate) on
the MuJoCo plant at each condition of a small map (N; c_n/c_t; viscous or Coulomb ground;
each on experiments/paper_formation.toml's robot), and prints, per condition, the fitted
c_n and λ2 and each held-out run's error [%] in steady v_t and turning rate v_θ, for the
paper's model and the calibrated one: at the operating amplitude α (where the calibration
was made) and at 0.7 α and 1.3 α (where the model's α² propulsion law is tested); and, in a
second table, the fitted heading sway and the closed-loop check (the triangle for 60 s, with
the soft start :data:`STARTUP`, on MuJoCo and on each model: snake_mj.studies.calibrate_closed_loop), the error in mean λ̇ of the
paper's model, the calibrated c_n, λ2 and those with the sway, and the latter's errors in v_t
and the cross-track bias (worst robot). The map runs the calibrations on ``--workers``
processes; docs/calibration_map.md gives the time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = [
    {"robot.n_links": 6}, {"robot.n_links": 8}, {"robot.n_links": 10}, {"robot.n_links": 12},
    {"robot.n_links": 16},
    {"robot.c_n": 2.0}, {"robot.c_n": 5.0},
    {"mujoco.friction": "coulomb"}, {"mujoco.friction": "coulomb", "robot.n_links": 8},
]
STARTUP = {"startup.ramp_time": 20.0}
"""Every condition's closed loop starts softly (a 20 s ramp of v_t,ref, docs/transfer_envelope.md):
the check compares the steady closed loops, and without the ramp the MuJoCo triangle runs away
at start-up at N ≤ 8, c_n/c_t = 2 and on Coulomb ground. The open-loop calibration runs do not
read it."""


def calibrate(changes: dict) -> dict:
    """One condition's calibration: fitted values and held-out errors (or the error)."""
    import snake_mj
    from snake_mj.core.config import ConfigError
    from snake_mj.studies.calibrate import run_calibration
    sc = snake_mj.load(ROOT / "experiments" / "paper_formation.toml").replace(**changes, **STARTUP)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            study = run_calibration(sc, out=Path(tmp) / "c")
    except ConfigError as exc:
        return {"changes": changes, "error": str(exc)}
    d = study.data
    return {"changes": changes, "estimate": d["estimate"], "fixed": sorted(d["fixed"]),
            "held_out": d["held_out"], "sway": d["sway"], "closed_loop": d["closed_loop"],
            "wall_s": time.perf_counter() - t0}


def _pct(x) -> str:
    return "–" if x is None else f"{x:+.1f}"


def table(results: list[dict]) -> str:
    head = ("| condition | c_n fit [kg/s] | λ2 fit [1/(m s)] | at α: v_t paper / cal. [%] | "
            "at α: v_θ paper / cal. [%] | 0.7 α: v_t cal. [%] | 1.3 α: v_t, v_θ cal. [%] |")
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        cond = ", ".join(f"{k} = {v}" for k, v in r["changes"].items())
        if "error" in r:
            lines.append(f"| {cond} | – | – | {r['error']} | | | |")
            continue
        h = r["held_out"]
        turn = next(x for x in h if x["goal"] and x["turning"])
        straight = next(x for x in h if x["goal"] and not x["turning"])
        low = next(x for x in h if not x["goal"] and x["amplitude"] < turn["amplitude"])
        high = next(x for x in h if not x["goal"] and x["amplitude"] > turn["amplitude"])
        p, c = turn["models"]["paper"], turn["models"]["calibrated"]
        lines.append(
            f"| {cond} | {r['estimate']['c_n']:.3f} | {r['estimate']['lambda2']:.2f} | "
            f"{_pct(straight['models']['paper']['vt_error_pct'])} / "
            f"{_pct(straight['models']['calibrated']['vt_error_pct'])} | "
            f"{_pct(p['v_theta_error_pct'])} / {_pct(c['v_theta_error_pct'])} | "
            f"{_pct(low['models']['calibrated']['vt_error_pct'])} | "
            f"{_pct(high['models']['calibrated']['vt_error_pct'])}, "
            f"{_pct(high['models']['calibrated']['v_theta_error_pct'])} |")
    return "\n".join(lines)


def _worst(xs, fmt: str) -> str:
    return "–" if xs is None else format(max(xs, key=abs), fmt)


def closed_table(results: list[dict]) -> str:
    lines = ["| condition | sway \\|k\\| [rad/m] | explained | closed-loop λ̇ paper / cal. / cal. + sway [%] "
             "| v_t cal. + sway [%] | cross-track bias cal. / cal. + sway [m] | MuJoCo bias [m] |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        cond = ", ".join(f"{k} = {v}" for k, v in r["changes"].items())
        if "error" in r:
            lines.append(f"| {cond} | – | – | {r['error']} | | | |")
            continue
        sw, cl = r["sway"], r["closed_loop"]
        e = cl["errors"]
        lam = " / ".join(_worst(None if e[m] is None else e[m]["lambda_dot_pct"], "+.1f")
                         for m in ("paper", "calibrated", "calibrated_sway"))
        mj = cl["runs"]["mujoco_calibrated"].get("means")
        lines.append(
            f"| {cond} | {sw['amplitude']:.3f} | {100 * sw['explained']:.2f} % | {lam} | "
            f"{_worst(None if e['calibrated_sway'] is None else e['calibrated_sway']['vt_pct'], '+.2f')} | "
            + " / ".join(_worst(None if e[m] is None else e[m]["cross_track_m"], "+.4f")
                         for m in ("calibrated", "calibrated_sway"))
            + f" | {_worst(None if mj is None else mj['cross_track'], '+.4f')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(calibrate, CONDITIONS))
    sys.stdout.write(table(results) + "\n\n" + closed_table(results) + "\n")
    sys.stdout.write(f"\n{len(results)} calibrations in {time.perf_counter() - t0:.0f} s wall "
                     f"on {args.workers} processes\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
