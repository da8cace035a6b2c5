"""Which triangles transfer to MuJoCo with the soft start of v_t,ref (docs/transfer_envelope.md,
"Soft start").

Runs experiments/paper_formation.toml (60 s, MuJoCo viscous, computed torque) at N = 6, 7, 8,
at N = 10 with c_n/c_t = 1.5 and at N = 10 with a 2 ms physics step, each with
``startup.ramp_time`` T = 0 (off), 10 and 20 s (cosine, from the initial speed), and prints
one table row per case: completed or the failure time and signal, the transfer verdict of
snake_mj.analysis.envelope (the criteria it misses) and its summary numbers. With OUT, one
JSON line per run as well. One simulation at a time (~15 s in all).

    PYTHONPATH=. python experiments/findings/soft_start.py [OUT.jsonl] [--set KEY=VALUE ...]

``--set`` adds a setting to every run (``--set startup.ramp_shape=linear``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import snake_mj
from snake_mj.analysis.envelope import failed_criteria, summary, transfers
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.simulation.runner import RunFailed

ROOT = Path(__file__).resolve().parents[2]
POINTS = (("N = 6", {"robot.n_links": 6}), ("N = 7", {"robot.n_links": 7}),
          ("N = 8", {"robot.n_links": 8}),
          ("N = 10, c_n/c_t = 1.5", {"robot.n_links": 10, "robot.c_n": 1.5}),
          ("N = 10, 2 ms step", {"robot.n_links": 10, "mujoco.timestep": 0.002}))
RAMPS = (0.0, 10.0, 20.0)


def run_case(changes: dict) -> dict:
    sc = snake_mj.load(ROOT / "experiments/paper_formation.toml").replace(**changes)
    try:
        rec = snake_mj.simulate(sc, plant="mujoco", link_poses=False)
    except RunFailed as exc:
        rec = exc.record
    m = compute_metrics(rec)
    row = {**flatten(m), "completed": m["completed"], "v_d": sc.formation.v_d}
    return {"changes": changes, "completed": m["completed"], "failure_time_s": m["failure_time_s"],
            "failure_signal": m["failure_signal"], "transfers": transfers(row),
            "misses": failed_criteria(row), "summary": summary(row)}


def cell(r: dict) -> str:
    if r["transfers"]:
        s = r["summary"]
        return f"transfers (sync {s['sync_err']:.4f} m, Δv {s['vt_rel']:.4f})"
    if not r["completed"]:
        return f"fails {r['failure_time_s']:.2f} s ({r['failure_signal']})"
    return "completes, misses " + ", ".join(r["misses"])


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    extra = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    out = args.out.open("w") if args.out else None
    print("| point | " + " | ".join(f"T = {t:g} s" for t in RAMPS) + " |")
    print("|---|" + "---|" * len(RAMPS))
    for name, changes in POINTS:
        cells = []
        for T in RAMPS:
            r = run_case({**changes, **extra, "startup.ramp_time": T})
            cells.append(cell(r))
            if out:
                out.write(json.dumps(r) + "\n")
                out.flush()
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
