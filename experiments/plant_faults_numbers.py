"""The numbers docs/plant_faults.md quotes: joint-lock rigidity, push momentum, default-path cost.

    python experiments/plant_faults_numbers.py [--repeat 7] [--steps 1000] [--speed-only]
                                               [--lock-study]

- lock: on the default single snake (N = 10) under the open-loop gait (ω = 8 rad/s), joint 5
  is locked at t = 1 s; the largest |q - q_lock| over the next 5 s [rad] and over 0.1 .. 5 s
  after the lock (the first steps stop the joint's motion through the soft constraint), for
  the viscous, Coulomb and servo scenes;
- push: a resting snake on a viscous ground of c_t = 1e-9, c_n = 2e-9 kg/s, joints held, a
  force (3, -2) N on link 4 for one period of 0.01 s: the momentum change against F dt;
- speed: plant-only time per control period of the paper triangle (the controller's first
  command held), best of ``--repeat`` rounds of ``--steps`` periods, for the simplified plant
  (rk4) and the MuJoCo viscous plant. With ``--speed-only`` it runs on a tree without the
  fault API too (to compare this tree with main: run it with either on PYTHONPATH,
  alternately, and compare the ratio side by side).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from snake_mj.core import config
from snake_mj.core.interface import JointCommand
from snake_mj.plants.mujoco import MujocoPlant
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.simulation.runner import make_controller

HERE = Path(__file__).resolve().parent
DT = 0.01


def _scenario(**changes) -> config.Scenario:
    return config.Scenario().replace(**{"formation.robots": [{"id": 1, "y_path": 0.0}], **changes})


def lock_drift(kind: dict, solimp=None, integrator=None) -> tuple[float, float]:
    """(max |q - q_lock| over 5 s, the same from 0.1 s on) [rad]; ``solimp`` and ``integrator``
    (a mujoco.mjtIntegrator) replace the scene's (the lock study)."""
    from snake_mj.control.paper import OpenLoopGait
    sc = _scenario(**kind)
    p = MujocoPlant(sc, lockable=True)
    if solimp is not None:
        p.model.eq_solimp[:] = solimp
    if integrator is not None:
        p.model.opt.integrator = integrator
    ctl = OpenLoopGait(sc, omega=8.0)
    p.reset()
    t = 0.0
    for _ in range(100):
        p.step(ctl.step(t, p.state()).command, DT)
        t += DT
    K = p.torque.shape[1]
    locked = np.zeros((1, K), dtype=bool)
    locked[0, 4] = True
    q0 = p._q[0, 4]
    p.lock_joints(locked)
    err = []
    for _ in range(500):
        p.step(ctl.step(t, p.state()).command, DT)
        t += DT
        err.append(abs(p._q[0, 4] - q0))
    return max(err), max(err[10:])


def push_error(plant: str) -> np.ndarray:
    sc = _scenario(**{"formation.robots": [{"id": 1, "y_path": 0.0, "vt0": 0.0}]})
    p = MujocoPlant(sc) if plant == "mujoco" else SimplifiedPlant(sc)
    p.set_friction(c_t=1e-9, c_n=2e-9)
    s0 = p.reset()
    nm = sc.robot.n_links * sc.robot.link_mass
    z = np.zeros((1, sc.robot.n_links - 1))
    f = np.array([3.0, -2.0])
    p.set_push(f[None], np.array([3]))
    p.step(JointCommand(z, z, z, z, 20.0, 5.0), DT)
    s1 = p.state()

    def momentum(s):
        c, sn = np.cos(s.theta[0]), np.sin(s.theta[0])
        return nm * np.array([s.vt[0] * c - s.vn[0] * sn, s.vt[0] * sn + s.vn[0] * c])
    return momentum(s1) - momentum(s0) - f * DT


def push_integrators() -> dict[str, np.ndarray]:
    """The MuJoCo push of :func:`push_error` (F = (0, -2) N on link 4, 0.01 s) with bare
    ``mj_step`` and no torques, momentum from the link Jacobians: (error - F dt) / |F| dt per
    integrator and physics step (the plant's semi-implicit Euler is first order in h)."""
    import mujoco
    sc = _scenario(**{"formation.robots": [{"id": 1, "y_path": 0.0, "vt0": 0.0}]})
    p = MujocoPlant(sc)
    p.set_friction(c_t=1e-9, c_n=2e-9)
    m, d, lay = p.model, p.data, p.layout
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))

    def momentum():
        mujoco.mj_forward(m, d)
        tot = np.zeros(3)
        for b in range(lay.body0, lay.body0 + lay.n_links):
            mujoco.mj_jacBodyCom(m, d, jp, jr, b)
            tot += m.body_mass[b] * jp @ d.qvel
        return tot[:2]
    out = {}
    f = np.array([0.0, -2.0])
    for name, integ in (("euler", mujoco.mjtIntegrator.mjINT_EULER),
                        ("rk4", mujoco.mjtIntegrator.mjINT_RK4)):
        for h in (1e-3, 1e-4):
            m.opt.integrator, m.opt.timestep = integ, h
            p.reset()
            p.set_push(f[None], np.array([3]))
            d.qfrc_applied[:] = 0.0
            p0 = momentum()
            for _ in range(int(round(DT / h))):
                mujoco.mj_step(m, d)
            out[f"{name}, h = {h:g} s"] = (momentum() - p0 - f * DT) / (2.0 * DT)
    return out


def per_period(plant, sc, steps: int, repeat: int, setup=lambda p: None) -> float:
    ctrl = make_controller(sc)
    state = plant.reset()
    ctrl.reset(state)
    cmd = ctrl.step(0.0, state).command
    best = float("inf")
    for _ in range(repeat):
        plant.reset()
        setup(plant)
        t0 = time.perf_counter()
        for _ in range(steps):
            plant.step(cmd, DT)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--lock-study", action="store_true",
                    help="also the lock's give with a softer solimp, other servo kv, Euler")
    args = ap.parse_args()
    sc = config.load(HERE / "paper_formation.toml")
    simp = per_period(SimplifiedPlant(sc), sc, args.steps, args.repeat)
    mj = per_period(MujocoPlant(sc), sc, args.steps // 5, args.repeat)
    print(f"speed, default path, per control period: simplified {simp * 1e6:.2f} us, "
          f"mujoco viscous {mj * 1e6:.1f} us")
    if args.speed_only:
        return
    from snake_mj.core.ground import GroundPatch
    far = [GroundPatch(1e5, 1e5 + 1.0, 0.0, 1.0, {"c_t": 1.0, "c_n": 2.0})]   # under nobody
    faulted = per_period(SimplifiedPlant(sc), sc, args.steps, args.repeat,
                         lambda p: p.set_ground_patches(far))
    print(f"speed: simplified, a patch under nobody (the fault kernel, same numbers): "
          f"{faulted * 1e6:.2f} us ({faulted / simp:.2f} x the default path)")
    for name, kind in (("viscous", {}), ("coulomb", {"mujoco.friction": "coulomb"}),
                       ("servo", {"mujoco.actuation": "servo"})):
        worst, settled = lock_drift(kind)
        print(f"lock, {name}: max |q - q_lock| over 5 s {worst:.2e} rad, after 0.1 s {settled:.2e} rad")
    if args.lock_study:
        import mujoco
        euler = mujoco.mjtIntegrator.mjINT_EULER
        for name, kind, kw in (
                ("viscous, solimp (0.99, 0.999)", {}, {"solimp": (0.99, 0.999, 0.001, 0.5, 2)}),
                ("servo, solimp (0.99, 0.999)", {"mujoco.actuation": "servo"},
                 {"solimp": (0.99, 0.999, 0.001, 0.5, 2)}),
                ("servo, kv = 2", {"mujoco.actuation": "servo", "mujoco.servo_kd": 2.0}, {}),
                ("servo, kv = 2, Euler", {"mujoco.actuation": "servo", "mujoco.servo_kd": 2.0},
                 {"integrator": euler})):
            worst, settled = lock_drift(kind, **kw)
            print(f"lock study, {name}: max over 5 s {worst:.2e} rad, after 0.1 s {settled:.2e} rad")
    for plant in ("mujoco", "simplified"):
        err = push_error(plant)
        print(f"push, {plant}: momentum change - F dt = ({err[0]:.1e}, {err[1]:.1e}) N s "
              f"(F dt = (0.03, -0.02) N s)")
    for name, err in push_integrators().items():
        print(f"push, bare mj_step, {name}: (dp - F dt) / |F| dt = ({err[0]:.1e}, {err[1]:.1e})")


if __name__ == "__main__":
    sys.exit(main())
