"""Where the paper's triangle stops transferring to MuJoCo (docs/transfer_envelope.md, finding A).

Runs experiments/paper_formation.toml (60 s, viscous, computed torque unless a case says
otherwise) with one or two settings changed per case, on the plants a case names, and writes
one JSON line per run: the changes, completed, failure time and signal, peak |λ̇| and when,
the recorded δ1 range, the transfer verdict of snake_mj.analysis.envelope (judge, summary)
and the wall time. One simulation at a time.

    PYTHONPATH=. python experiments/findings/transfer_boundary.py [OUT.jsonl] [--group G ...]

Groups: n (N = 4..16, both plants), delta1 (filter.delta1_min at N = 4..8 and at larger N),
nonfix (k_z*, delta2_tau, servo, finer step at N = 6, 7), vd (v_d at N = 10), cn
(c_n/c_t at N = 10), coulomb (N = 8, 10, 12), all (default).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import snake_mj
from snake_mj.analysis.envelope import judge, summary, transfers
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.simulation.runner import RunFailed

ROOT = Path(__file__).resolve().parents[2]
BOTH, MJ = ("simplified", "mujoco"), ("mujoco",)
NS = (4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16)
DELTA1 = {4: (0.03, 0.04, 0.05, 0.08), 5: (0.022, 0.026, 0.03), 6: (0.013, 0.016, 0.018, 0.019, 0.022),
          7: (0.013, 0.015, 0.0155, 0.016, 0.018), 8: (0.013, 0.015, 0.0155, 0.016, 0.018),
          9: (0.022,), 10: (0.022,), 12: (0.022,), 16: (0.022,)}
NONFIX = (("gains.k_z2", (0.5, 1.0, 2.0, 5.0)), ("gains.k_z1", (0.1, 2.0)),
          ("gains.k_z0", (1.0, 2.0)), ("filter.delta2_tau", (0.3, 1.0)),
          ("mujoco.actuation", ("servo",)), ("mujoco.timestep", (0.0005, 0.00025)))


def cases(group: str) -> list[tuple[dict, tuple[str, ...]]]:
    """(changes, plants) of each run of ``group``."""
    if group == "n":
        return [({"robot.n_links": n}, BOTH) for n in NS]
    if group == "delta1":
        return [({"robot.n_links": n, "filter.delta1_min": d}, MJ) for n, ds in DELTA1.items() for d in ds]
    if group == "nonfix":
        return [({"robot.n_links": n, k: v}, MJ) for n in (6, 7) for k, vs in NONFIX for v in vs]
    if group == "vd":
        return [({"formation.v_d": v}, BOTH) for v in (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)]
    if group == "cn":
        return [({"robot.c_n": c, "robot.c_t": 1.0}, BOTH) for c in (1.5, 2.0, 3.0, 5.0, 10.0)]
    if group == "coulomb":
        return [({"robot.n_links": n, "mujoco.friction": "coulomb"}, MJ) for n in (8, 10, 12)]
    raise SystemExit(f"unknown group {group!r}")


def run_case(changes: dict, plant: str) -> dict:
    """One run -> one result line (see the module docstring)."""
    sc = snake_mj.load(ROOT / "experiments/paper_formation.toml").replace(**changes)
    t0 = time.perf_counter()
    try:
        rec = snake_mj.simulate(sc, plant=plant, link_poses=False)
    except RunFailed as exc:
        rec = exc.record
    wall = time.perf_counter() - t0
    m = compute_metrics(rec)
    row = {**flatten(m), "completed": m["completed"], "v_d": sc.formation.v_d}
    ld, d1 = np.abs(rec.get("lambda_dot")), rec.get("delta1")
    i = np.unravel_index(np.nanargmax(ld), ld.shape)
    return {"changes": changes, "plant": plant, "completed": m["completed"],
            "failure_time_s": m["failure_time_s"], "failure_signal": m["failure_signal"],
            "failure": m["failure"], "peak_lambda_dot": float(ld[i]), "peak_at_s": float(rec.t[i[0]]),
            "peak_robot": int(i[1]) + 1, "delta1_range": [float(np.nanmin(d1)), float(np.nanmax(d1))],
            "delta2_t0": [float(x) for x in rec.get("delta2")[0]],
            "summary": summary(row), "judge": judge(row), "transfers": transfers(row), "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default="out/findings/transfer_boundary.jsonl")
    ap.add_argument("--group", nargs="*", default=["all"])
    args = ap.parse_args()
    groups = ["n", "delta1", "nonfix", "vd", "cn", "coulomb"] if args.group == ["all"] else args.group
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w") as f:
        for g in groups:
            for changes, plants in cases(g):
                for plant in plants:
                    f.write(json.dumps({"group": g, **run_case(changes, plant)}) + "\n")
                    f.flush()


if __name__ == "__main__":
    main()
