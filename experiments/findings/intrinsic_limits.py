"""The mechanisms of the limits no start-up option or calibration removes (docs/transfer_envelope.md,
"What limits remain, and why").

    PYTHONPATH=. python experiments/findings/intrinsic_limits.py [OUT.json]

For each limit of the committed variant envelope (N ≤ 5, c_n/c_t = 1.5, c_n/c_t = 5, the 2 ms
physics step, low speed), at the envelope's base point otherwise (experiments/paper_formation.toml:
N = 10, c_n/c_t = 3, v_d = 0.2 m/s, viscous ground, 1 ms):

1. **Open loop** (snake_mj.control.paper.OpenLoopGait, one robot, 24 s, every sample): the steady
   v_t at the gait frequency 10 rad/s and the steady turning rate v_θ at φ_o = 0.1 α, on MuJoCo
   and on the paper's simplified model (the model the paper's controller believes), and their
   ratio; and the gait frequency ω0 at which MuJoCo's snake would move at v_d (v_t ∝ ω, as the
   calibration's probe takes it), and whether an open-loop run at ω0 completes.
2. **Closed loop** (the triangle, 60 s, MuJoCo) under the paper's controller, the envelope
   variants soft20 and calibrated_soft20 (its model read from the committed envelope's table),
   and soft20 ramped from zero (``startup.ramp_from = "zero"``, not in the envelope): the outcome,
   the failure time, the largest |δ2| at t = 0 (the λ̇ the speed loop asks for at once), the
   peak |λ̇| before the end, the first heading loss and the smallest v_t of any robot in the
   first 2 s.

One simulation at a time (~2 min in all). With OUT, the numbers as JSON as well.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

import snake_mj
from snake_mj.analysis.metrics import compute_metrics, run_outcome
from snake_mj.control.paper import OpenLoopGait
from snake_mj.simulation.runner import RunFailed
from snake_mj.studies.calibrate import single_robot, snap
from snake_mj.studies.sweep.table import read_table

ROOT = Path(__file__).resolve().parents[2]
ENVELOPE = ROOT / "docs" / "envelope" / "sweep.parquet"
CASES = (("N = 4", {"robot.n_links": 4}), ("N = 5", {"robot.n_links": 5}),
         ("c_n/c_t = 1.5", {"robot.c_n": 1.5}), ("c_n/c_t = 5", {"robot.c_n": 5.0}),
         ("2 ms step", {"mujoco.timestep": 0.002}), ("v_d = 0.05 m/s", {"formation.v_d": 0.05}),
         ("base point", {}))
OMEGA = 10.0
DURATION_S = 24.0


def base() -> snake_mj.Scenario:
    return snake_mj.load(ROOT / "experiments" / "paper_formation.toml")


def _run(sc, plant, controller=None):
    try:
        return snake_mj.simulate(sc, plant=plant, link_poses=False, controller=controller), None
    except RunFailed as exc:
        return exc.record, exc


def _steady(rec, name: str, omega: float, dt: float) -> float:
    x = np.asarray(rec[name], dtype=float)[:, 0]
    n_w = max(1, round(2 * math.pi / omega / dt))
    k = max(1, (len(x) // 2) // n_w)
    return float(np.mean(x[len(x) - k * n_w:]))


def open_loop(sc) -> dict:
    one = single_robot(sc).replace(**{"simulation.duration": DURATION_S})
    dt = one.simulation.dt
    omega = snap(OMEGA, dt)
    phi = 0.1 * one.gait.amplitude
    out = {}
    for plant in ("mujoco", "simplified"):
        straight, err = _run(one, plant, OpenLoopGait(one, omega=omega))
        turning, err2 = _run(one, plant, OpenLoopGait(one, omega=omega, phi_o=phi))
        out[plant] = {"vt": _steady(straight, "vt", omega, dt) if err is None else None,
                      "v_theta": _steady(turning, "v_theta", omega, dt) if err2 is None else None}
    mj, sim = out["mujoco"], out["simplified"]
    out["vt_ratio"] = mj["vt"] / sim["vt"] if mj["vt"] and sim["vt"] else None
    out["v_theta_ratio"] = mj["v_theta"] / sim["v_theta"] if mj["v_theta"] and sim["v_theta"] else None
    out["omega0"] = omega * sc.formation.v_d / mj["vt"] if mj["vt"] and mj["vt"] > 0 else None
    if out["omega0"] is not None:
        w0 = snap(out["omega0"], dt)
        rec, err = _run(one, "mujoco", OpenLoopGait(one, omega=w0))
        out["omega0_run"] = {"omega": w0, "completed": err is None,
                             "failure_time_s": rec.meta.get("failure_time_s"),
                             "failure_signal": rec.meta.get("failure_signal")}
    return out


def calibrated_model(changes: dict) -> dict | None:
    """The calibrated variant's model at the point (from the committed envelope), or None."""
    want = {"axis.robot.n_links": 10, "axis.robot.c_n": 3.0, "axis.formation.v_d": 0.2,
            "axis.mujoco.friction": "viscous", "axis.mujoco.timestep": 0.001}
    want.update({f"axis.{k}": v for k, v in changes.items()})
    for r in read_table(ENVELOPE):
        if r["variant"] == "calibrated_soft20" and all(r.get(k) == v for k, v in want.items()):
            if r.get("calibrated.c_n") is None:
                return None
            return {n: r[f"calibrated.{n}"] for n in ("c_t", "c_n", "lambda1", "lambda2")}
    return None


def closed_loop(sc) -> dict:
    rec, _ = _run(sc, "mujoco")
    m = compute_metrics(rec)
    t = rec.t
    lam = np.abs(np.asarray(rec["lambda_dot"], dtype=float))
    head = np.abs(np.asarray(rec["heading_err"], dtype=float))
    vt = np.asarray(rec["vt"], dtype=float)
    early = t <= 2.0
    loss = np.flatnonzero((head > math.pi / 2).any(axis=1))
    d2 = np.abs(np.asarray(rec["delta2"], dtype=float))
    return {"delta2_0": float(np.nanmax(d2[0])), "outcome": run_outcome(m, sc.formation.v_d), "failure_time_s": m["failure_time_s"],
            "peak_lambda_dot": float(np.nanmax(lam)), "heading_loss_s": float(t[loss[0]]) if loss.size else None,
            "min_vt_first_2s": float(np.nanmin(vt[early])),
            "mean_lambda_dot_last_10s": float(np.nanmean(lam[t >= t[-1] - 10])) if m["completed"] else None}


def main() -> None:
    results = []
    for name, changes in CASES:
        sc = base().replace(**changes)
        row = {"case": name, "changes": changes, "open_loop": open_loop(sc), "closed_loop": {}}
        row["closed_loop"]["paper"] = closed_loop(sc)
        row["closed_loop"]["soft20"] = closed_loop(sc.replace(**{"startup.ramp_time": 20.0}))
        row["closed_loop"]["soft20_from_zero"] = closed_loop(
            sc.replace(**{"startup.ramp_time": 20.0, "startup.ramp_from": "zero"}))
        model = calibrated_model(changes)
        row["calibrated_model"] = model
        if model is not None:
            row["closed_loop"]["calibrated_soft20"] = closed_loop(
                sc.replace(**{"startup.ramp_time": 20.0}, model=model))
        results.append(row)
        print(json.dumps(row), flush=True)
    print()
    names = ("paper", "soft20", "soft20_from_zero", "calibrated_soft20")
    print("| case | MuJoCo / model, v_t at 10 rad/s | MuJoCo / model, v_θ at φ_o = 0.1 α | ω0 for v_d [rad/s] | open loop at ω0 | "
          + " | ".join(names) + " |")
    print("|---|---:|---:|---:|---|" + "---|" * len(names))

    def f(x, fmt):
        return "–" if x is None else format(x, fmt)

    def cl(c):
        if c is None:
            return "–"
        end = "completes" if c["failure_time_s"] is None else f"fails {c['failure_time_s']:.2f} s"
        return (f"`{c['outcome']}`, {end}, δ2(0) {c['delta2_0']:.0f} rad/s, peak λ̇ {c['peak_lambda_dot']:.0f} rad/s, "
                f"min v_t (2 s) {c['min_vt_first_2s']:+.3f} m/s"
                + (f", heading lost {c['heading_loss_s']:.2f} s" if c["heading_loss_s"] is not None else ""))
    for r in results:
        o = r["open_loop"]
        run = o.get("omega0_run")
        at = "–" if run is None else ("completes" if run["completed"] else
                                      f"fails {run['failure_time_s']:.2f} s ({run['failure_signal']})")
        print(f"| {r['case']} | {f(o['vt_ratio'], '.2f')} | {f(o['v_theta_ratio'], '.2f')} | {f(o['omega0'], '.1f')} | {at} | "
              + " | ".join(cl(r["closed_loop"].get(v)) for v in names) + " |")
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(json.dumps(results, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
