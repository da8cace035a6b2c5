"""Physics-step convergence of the MuJoCo triangle: metrics at mujoco.timestep h, h/2, h/4, ...

Runs experiments/paper_formation.toml (N = 10 by default, viscous, computed torque, 60 s)
on MuJoCo at each step of STEPS and writes, for the metrics of KEYS, their values, the
differences between successive steps and the observed order
p = log2((m(h) - m(h/2)) / (m(h/2) - m(h/4))) to a JSON file (the first argument,
default out/findings/step_order.json). Measures whether task.step_errors' first-order
Richardson formula fits (docs/transfer_envelope.md, finding B).

    PYTHONPATH=. python experiments/findings/step_order.py [OUT.json] [--n-links N]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import snake_mj
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.simulation.runner import RunFailed

ROOT = Path(__file__).resolve().parents[2]
STEPS = (0.002, 0.001, 0.0005, 0.00025, 0.000125)
KEYS = [f"robot{r}.{k}" for r in (1, 2, 3) for k in (
    "mean_last_10s.vt", "mean_last_10s.cross_track", "rms_last_10s.cross_track",
    "rms_last_10s.heading_err", "mean_last_10s.lambda_dot", "final.sync_err")]


def metrics_at(scenario, step: float) -> dict:
    """Flattened metrics of the run at physics step ``step`` [s], plus outcome and wall time."""
    sc = scenario.replace(**{"mujoco.timestep": step})
    t0 = time.perf_counter()
    try:
        record = snake_mj.simulate(sc, plant="mujoco", link_poses=False)
    except RunFailed as exc:
        record = exc.record
    m = compute_metrics(record)
    row = {k: v for k, v in flatten(m).items() if k in KEYS}
    row.update(completed=m["completed"], failure=m["failure"], failure_time_s=m["failure_time_s"],
               failure_signal=m["failure_signal"], wall_s=time.perf_counter() - t0)
    return row


def orders(rows: list[dict]) -> dict:
    """For each key: differences d_i = m(h_i) - m(h_{i+1}) and p_i = log2(d_i / d_{i+1})."""
    out = {}
    done = [r for r in rows if r["completed"]]
    for k in KEYS:
        vals = [r.get(k) for r in done]
        d = [a - b for a, b in zip(vals, vals[1:])]
        p = [math.log2(a / b) if b and a / b > 0 else None for a, b in zip(d, d[1:])]
        out[k] = {"values": vals, "diffs": d, "p": p}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default="out/findings/step_order.json")
    ap.add_argument("--n-links", type=int, default=10)
    args = ap.parse_args()
    sc = snake_mj.load(ROOT / "experiments/paper_formation.toml").replace(
        **{"robot.n_links": args.n_links})
    rows = [dict(timestep=h, **metrics_at(sc, h)) for h in STEPS]
    result = {"n_links": args.n_links, "runs": rows,
              "steps_completed": [r["timestep"] for r in rows if r["completed"]],
              "orders": orders(rows)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
