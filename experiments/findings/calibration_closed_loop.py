"""Why the calibrated model needs more gait frequency than MuJoCo in closed loop (docs/calibration.md).

    PYTHONPATH=. python experiments/findings/calibration_closed_loop.py [SCENARIO] [OUT.json]

On SCENARIO (default experiments/paper_single.toml, 60 s), with the model ``snake-mj calibrate``
identifies there (snake_mj.studies.calibrate.identify):

1. the closed loops: MuJoCo under the calibrated controller, and the simplified plant with the
   calibrated parameters under the same controller; mean λ̇ and v_t over the last 10 s, and
   the within-cycle oscillations each loop feeds back and commands (standard deviations and
   gait harmonics of λ̇, φ_o, θ, v_t);
2. gait inputs replayed open loop on both plants (robot 1; single-robot scenarios only): the
   MuJoCo closed loop's own, one part at a time (the gait phase λ(t) with its ripple or at its
   mean frequency; the joint offset φ_o(t) as recorded, at its mean, or zero), and the
   calibrated model's closed-loop input: mean v_t over the last 10 s on MuJoCo and on the
   calibrated model, their ratio, and each plant's heading sway (θ's standard deviation). A
   ratio near 1 says the model responds to that input as MuJoCo does; the rows' speeds say
   which part of the input makes the gait faster per unit mean λ̇;
3. the calibrated model with the heading sway the calibration fits (``robot.sway_sin``,
   ``robot.sway_cos``: snake_mj.analysis.sway) in the same closed loop.

One simulation at a time (about 40 s on the 2-core machine). With OUT, the numbers as JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import snake_mj
from snake_mj.control.gait import gait_reference, gait_vectors, scenario_phases
from snake_mj.control.base import ControlOutput
from snake_mj.core.interface import JointCommand
from snake_mj.simulation.runner import RunFailed
from snake_mj.studies.calibrate import identify

ROOT = Path(__file__).resolve().parents[2]
LAST_S = 10.0


class ReplayGait:
    """The gait (10) driven by given per-period λ, λ̇, λ̈ and φ_o (one robot's, (K,) each, K
    control periods; φ̇_o, φ̈_o by differences of φ_o): the closed loop's input without its
    feedback."""

    def __init__(self, scenario, lam, lam_dot, lam_ddot, phi_o):
        self.sc, self.dt = scenario, scenario.simulation.dt
        self.lam, self.lam_dot, self.lam_ddot, self.phi_o = lam, lam_dot, lam_ddot, phi_o
        self.phi_o_dot = np.gradient(phi_o, self.dt)
        self.phi_o_ddot = np.gradient(self.phi_o_dot, self.dt)
        self.phases = scenario_phases(scenario)

    def reset(self, state) -> None:
        pass

    def step(self, t, state) -> ControlOutput:
        k = min(int(round(t / self.dt)), len(self.lam) - 1)
        one = lambda x: np.array([x[k]], dtype=float)  # noqa: E731
        S, C = gait_vectors(one(self.lam), float(self.sc.gait.amplitude), self.phases)
        refs = gait_reference(S, C, one(self.lam_dot), one(self.lam_ddot), one(self.phi_o),
                              one(self.phi_o_dot), one(self.phi_o_ddot), np.zeros(1))
        return ControlOutput(JointCommand(*refs, self.sc.gains.k_p, self.sc.gains.k_d),
                             {"lambda": one(self.lam), "lambda_dot": one(self.lam_dot),
                              "phi_o": one(self.phi_o)})


def run(sc, plant, controller=None):
    try:
        return snake_mj.simulate(sc, plant=plant, link_poses=False, controller=controller)
    except RunFailed as exc:
        raise SystemExit(f"{plant} run failed: {exc}") from None


def last(rec, name: str) -> np.ndarray:
    """Robot 1's ``name`` over the last :data:`LAST_S` seconds."""
    t = rec.t
    return np.asarray(rec[name], dtype=float)[t >= t[-1] - LAST_S][:, 0]


def harmonic(rec, name: str, k: int) -> complex:
    """``name``'s k-th harmonic in the gait phase over the last :data:`LAST_S` seconds, c with
    x ≈ mean + Re(c e^{ikλ}): c = 2 mean((x - mean) e^{-ikλ})."""
    x, lam = last(rec, name), last(rec, "lambda")
    return complex(2 * np.mean((x - x.mean()) * np.exp(-1j * k * lam)))


def harmonics(rec, name: str) -> list[float]:
    """Amplitudes of ``name``'s first and second harmonic in the gait phase λ over the last
    :data:`LAST_S` seconds: |2 mean(x e^{-i k λ})|, k = 1, 2 (the oscillation locked to the
    gait; the gait itself is α sin(λ + (i-1)δ))."""
    x, lam = last(rec, name), last(rec, "lambda")
    x = x - x.mean()
    return [float(abs(2 * np.mean(x * np.exp(-1j * k * lam)))) for k in (1, 2)]


def loop_stats(rec) -> dict:
    """Mean λ̇ and v_t, and the within-cycle oscillations the closed loop feeds back and
    commands: standard deviations and gait harmonics of λ̇, φ_o, θ and v_t (last 10 s)."""
    out = {"lambda_dot": float(last(rec, "lambda_dot").mean()), "vt": float(last(rec, "vt").mean()),
           "cross_track": float(last(rec, "cross_track").mean())}
    for name in ("lambda_dot", "phi_o", "theta", "vt"):
        out[f"{name}_std"] = float(last(rec, name).std())
        out[f"{name}_harmonics"] = harmonics(rec, name)
    return out


def gait_inputs(rec):
    """Robot 1's per-period λ, λ̇, λ̈ (the compensator input u_λ) and φ_o of a closed-loop run."""
    return tuple(np.asarray(rec[n], dtype=float)[:, 0]
                 for n in ("lambda", "lambda_dot", "u_lambda", "phi_o"))


def replay(cal, as_model, inputs) -> dict:
    """``inputs`` (λ, λ̇, λ̈, φ_o) open loop on MuJoCo and on the calibrated model: mean v_t,
    the heading's and v_t's within-cycle oscillation (last 10 s) on each, and the speed ratio."""
    v = {}
    for key, plant, scen in (("mujoco", "mujoco", cal), ("calibrated_model", "simplified", as_model)):
        rec = run(scen, plant, ReplayGait(scen, *inputs))
        v[key + "_record"] = rec
        v[key] = {"vt": float(last(rec, "vt").mean()), "theta_std": float(last(rec, "theta").std()),
                  "vt_std": float(last(rec, "vt").std())}
    v["ratio"] = v["mujoco"]["vt"] / v["calibrated_model"]["vt"]
    return v


def _public(row: dict) -> dict:
    return {k: x for k, x in row.items() if not k.endswith("_record")}


def replay_inputs(mj, sim) -> dict:
    """The replayed inputs of part 2 (module docstring) from the closed loops' records."""
    lam, lam_dot, lam_ddot, phi_o = gait_inputs(mj)
    t = mj.t
    tail = t >= t[-1] - LAST_S
    w = float(np.mean(lam_dot[tail]))
    steady_lam = lam[0] + w * t
    zero, const = np.zeros_like(t), np.full_like(t, w)
    return {
        "mean λ̇, φ_o = 0": (steady_lam, const, zero, zero),
        "mean λ̇, mean φ_o": (steady_lam, const, zero, np.full_like(t, float(np.mean(phi_o[tail])))),
        "mean λ̇, φ_o(t)": (steady_lam, const, zero, phi_o),
        "λ(t), φ_o = 0": (lam, lam_dot, lam_ddot, zero),
        "λ(t), φ_o(t) (MuJoCo's closed-loop input)": (lam, lam_dot, lam_ddot, phi_o),
        "the calibrated model's closed-loop input": gait_inputs(sim),
    }


def main() -> None:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "experiments" / "paper_single.toml"
    sc = snake_mj.load(path).replace(**{"simulation.record_every": 1})
    ident = identify(sc)
    model = ident.model()
    cal = sc.replace(model=model)                                   # the controller believes it
    robot = snake_mj.core.config.to_dict(sc)["robot"]
    as_model = cal.replace(robot={**robot, **model})
    swaying = cal.replace(robot={**robot, **ident.plant_robot()})
    mj = run(cal, "mujoco")
    sim = run(as_model, "simplified")
    out = {"model": model, "closed_loop": {"mujoco": loop_stats(mj), "calibrated_model": loop_stats(sim)}}
    for k, v in out["closed_loop"].items():
        print(f"closed loop on {k}: " + ", ".join(
            f"{n} {x:.4g}" if not isinstance(x, list) else f"{n} {x[0]:.3g}/{x[1]:.3g}"
            for n, x in v.items()), flush=True)
    inputs = {} if sc.n_robots > 1 else replay_inputs(mj, sim)
    rows = {}
    for name, ins in inputs.items():
        v = rows[name] = replay(cal, as_model, ins)
        print(f"{name}: v_t MuJoCo {v['mujoco']['vt']:.4f}, model {v['calibrated_model']['vt']:.4f} "
              f"m/s (ratio {v['ratio']:.4f}); θ std MuJoCo {v['mujoco']['theta_std']:.4f}, model "
              f"{v['calibrated_model']['theta_std']:.4f} rad", flush=True)
    out["replay"] = {k: _public(v) for k, v in rows.items()}
    # 3. the calibrated model with the heading sway snake-mj calibrate fits (robot.sway_*)
    out["sway"] = {"estimate": ident.sway.estimate, "explained": ident.sway.explained,
                   "closed_loop": loop_stats(run(swaying, "simplified"))}
    st = out["sway"]["closed_loop"]
    print(f"heading sway {ident.sway.estimate} rad/m (explains {100 * ident.sway.explained:.2f} % "
          f"of MuJoCo's open-loop heading sway); the calibrated model with it in closed loop: "
          f"λ̇ {st['lambda_dot']:.3f} rad/s ({st['lambda_dot'] / out['closed_loop']['mujoco']['lambda_dot'] - 1:+.1%} "
          f"of MuJoCo's), v_t {st['vt']:.4f}, λ̇ std {st['lambda_dot_std']:.3f}, φ_o std "
          f"{st['phi_o_std']:.5f}, θ std {st['theta_std']:.4f}", flush=True)
    if len(sys.argv) > 2:
        Path(sys.argv[2]).write_text(json.dumps(out, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
