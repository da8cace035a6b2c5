"""Benchmark the MuJoCo plant against the bare mj_step loop: CPU time per physics step.

    python experiments/bench_mujoco.py                    # R = 1, 3, 8, 32, 64; Coulomb, servo at R = 3
    python experiments/bench_mujoco.py --robots 3 --rounds 9 --duration 2

Columns, each in CPU time of the calling thread (``time.thread_time``: MuJoCo and the loop are
single-threaded; OpenBLAS's idle helper threads, which spin after the controller's numpy
calls, are left out) per physics step, the minimum over ``--rounds`` interleaved rounds (every
case and column once per round, so the machine's load hits them alike):

- closed: ``simulate`` with the scenario's controller (the paper's), recorder included;
- plant: the plant's ``step`` + ``state`` under a fixed command (the controller's first);
- bare: ``mujoco.mj_step`` on the plant's model from the same initial state, nothing else;
- held: the same with the plant's generalised forces of its last step held in ``qfrc_applied``;
- closed/bare, plant/bare: the ratios.

Scenarios: R = 3 is the paper's triangle (experiments/paper_formation.toml); other R put R
robots side by side on the paths y = 0, 1, ..., R-1 with the triangle's settings (pair
coupling scaled, see :func:`scenario`). Each measurement simulates ``--duration`` seconds,
8 / R of it for R > 8 (the column "s"). Rows
"coulomb" and "servo" are the triangle with ``mujoco.friction = "coulomb"`` / ``mujoco.actuation
= "servo"``. Then the compile time of the plant's kernels in a fresh process with an empty
numba cache (``NUMBA_CACHE_DIR``), and the cache load in a second one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from snake_mj.core import compiled  # noqa: E402
from snake_mj.core.config import Scenario, load  # noqa: E402
from snake_mj.plants.mujoco import MujocoPlant  # noqa: E402
from snake_mj.simulation.runner import make_controller, simulate  # noqa: E402

TRIANGLE = ROOT / "experiments" / "paper_formation.toml"


def scenario(n_robots: int, **changes) -> Scenario:
    """The triangle (R = 3) or R robots side by side, coupling γ = min(1, 2 / (R - 1)) (with
    γ = 1 the 64-robot line diverges in its first second, on today's plant as on the old)."""
    sc = load(TRIANGLE)
    if n_robots != 3:
        sc = sc.replace(**{"formation.robots": [{"id": i + 1, "y_path": float(i)}
                                                for i in range(n_robots)],
                           "formation.gamma": min(1.0, 2.0 / max(n_robots - 1, 1))})
    return sc.replace(**changes) if changes else sc


class Case:
    """One scenario's four measurements (each returns CPU seconds per physics step)."""

    def __init__(self, label: str, sc: Scenario, duration: float):
        self.label, self.sc = label, sc
        self.plant = MujocoPlant(sc)
        self.n_ctrl = int(round(duration / sc.simulation.dt))
        self.n_phys = self.n_ctrl * self.plant.n_sub
        self.duration = self.n_ctrl * sc.simulation.dt
        state = self.plant.reset()
        ctrl = make_controller(sc)
        ctrl.reset(state)
        self.command = ctrl.step(0.0, state).command
        self.plant.step(self.command, sc.simulation.dt)
        self.held = self.plant.data.qfrc_applied.copy()
        m = self.plant.model
        self.bare = mujoco.MjData(m)
        self.plant.reset()
        self.qpos0, self.qvel0 = self.plant.data.qpos.copy(), self.plant.data.qvel.copy()

    def closed(self) -> float:
        ctrl = make_controller(self.sc)
        t0 = time.thread_time()
        rec = simulate(self.sc, plant=self.plant, controller=ctrl, duration=self.duration)
        t = time.thread_time() - t0
        if not rec.meta["completed"]:
            raise RuntimeError(f"{self.label}: closed loop failed: {rec.meta['failure']}")
        return t / self.n_phys

    def plant_only(self) -> float:
        plant, cmd, dt = self.plant, self.command, self.sc.simulation.dt
        plant.reset()
        t0 = time.thread_time()
        for _ in range(self.n_ctrl):
            plant.step(cmd, dt)
            plant.state()
        return (time.thread_time() - t0) / self.n_phys

    def _bare(self, applied) -> float:
        m, d = self.plant.model, self.bare
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = self.qpos0, self.qvel0
        d.qfrc_applied[:] = applied
        step = mujoco.mj_step
        t0 = time.thread_time()
        for _ in range(self.n_phys):
            step(m, d)
        return (time.thread_time() - t0) / self.n_phys

    def bare_step(self) -> float:
        return self._bare(0.0)

    def bare_held(self) -> float:
        return self._bare(self.held)


COLUMNS = ("closed", "plant", "bare", "held")


def compile_times() -> tuple[float, float]:
    """(fresh cache, warm cache) seconds of the MuJoCo plant's kernels, each in a new process."""
    code = ("import json; from snake_mj.core import compiled; from snake_mj.core.config import load;"
            "from snake_mj.plants.mujoco import MujocoPlant;"
            f"MujocoPlant(load({str(TRIANGLE)!r}));"
            "print(json.dumps(compiled.compile_times().get('mujoco plant')))")
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        for _ in range(2):
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            out.append(json.loads(res.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="1,3,8,32,64", help="robot counts (viscous, computed torque)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per measurement")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--no-extra", action="store_true", help="skip the Coulomb and servo rows")
    ap.add_argument("--no-compile", action="store_true", help="skip the compile-time measurement")
    args = ap.parse_args(argv)
    print(compiled.status())
    cases = [Case(f"R={r}", scenario(r), args.duration * min(1.0, 8.0 / r))
             for r in map(int, args.robots.split(","))]
    if not args.no_extra:
        cases += [Case("R=3 coulomb", scenario(3, **{"mujoco.friction": "coulomb"}), args.duration),
                  Case("R=3 servo", scenario(3, **{"mujoco.actuation": "servo"}), args.duration)]
    best = {(c.label, col): float("inf") for c in cases for col in COLUMNS}
    for _ in range(args.rounds):
        for c in cases:
            for col, fn in zip(COLUMNS, (c.closed, c.plant_only, c.bare_step, c.bare_held)):
                best[c.label, col] = min(best[c.label, col], fn())
    sc = cases[0].sc
    print(f"CPU time per physics step [us], min over {args.rounds} rounds; {sc.robot.n_links} "
          f"links, timestep {sc.mujoco.timestep} s, control period {sc.simulation.dt} s; "
          "viscous + computed torque unless named")
    print(f"{'case':<13}{'s':>5}{'closed':>9}{'plant':>9}{'bare':>9}{'held':>9}"
          f"{'closed/bare':>13}{'plant/bare':>12}")
    for c in cases:
        v = [best[c.label, col] * 1e6 for col in COLUMNS]
        print(f"{c.label:<13}{c.duration:5.2g}{v[0]:9.1f}{v[1]:9.1f}{v[2]:9.1f}{v[3]:9.1f}"
              f"{v[0] / v[2]:13.2f}{v[1] / v[2]:12.2f}")
    if not args.no_compile:
        fresh, cached = compile_times()
        print(f"plant kernels: {fresh:.1f} s to compile (fresh numba cache), {cached:.2f} s to "
              "load from the cache")
    return 0


if __name__ == "__main__":
    sys.exit(main())
