"""Benchmark: ``env.step`` against ``snake_mj.simulate`` of the same simulated time (issue 27 goal:
env / simulate <= 1.3 on the MuJoCo triangle).

    python experiments/bench_env_step.py [--plant mujoco] [--steps 1000] [--rounds 5]

Per round, side by side: ``--steps`` calls of ``env.step`` of ``load("formation", plant=...)``
(a constant gait action, φ_o = 0 and λ̇ = 10 rad/s for every robot; one step is one control
period) after a reset, and ``snake_mj.simulate`` of experiments/paper_formation.toml for the
same simulated time on the same plant (the paper's compiled controller, the record, no link
poses). Prints each round's wall times and their ratio, the median ratio, the same for the
thread's CPU time (less sensitive to other work on the machine), and the load average: on a
shared machine compare only ratios taken in one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import snake_mj
from benchlib import load_average
from snake_mj.core.paths import experiments_dir
from snake_mj.envs import load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="mujoco", choices=("mujoco", "simplified"))
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    env = load("formation", plant=args.plant, random=0)
    dt = env.physics.dt
    sc = snake_mj.load(experiments_dir() / "paper_formation.toml").replace(
        **{"simulation.duration": args.steps * dt})
    action = np.tile([0.0, 10.0], (env.physics.n_robots, 1))
    env.reset()
    env.step(action)                                         # warm: kernels, first-step paths
    snake_mj.simulate(sc, plant=args.plant, link_poses=False)
    print(f"load average: {load_average()}")
    ratios, cpu = [], []
    for r in range(args.rounds):
        env.reset()
        env.step(action)                                     # dm_control's FIRST step (no physics)
        t0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(args.steps):
            env.step(action)
        t_env, c_env = time.perf_counter() - t0, time.thread_time() - c0
        t0, c0 = time.perf_counter(), time.thread_time()
        snake_mj.simulate(sc, plant=args.plant, link_poses=False)
        t_sim, c_sim = time.perf_counter() - t0, time.thread_time() - c0
        ratios.append(t_env / t_sim)
        cpu.append(c_env / c_sim)
        print(f"round {r + 1}: {args.steps} env.step {t_env:.3f} s, simulate {t_sim:.3f} s, "
              f"ratio {ratios[-1]:.2f} (CPU time {c_env:.3f} s / {c_sim:.3f} s = {cpu[-1]:.2f})")
    print(f"{args.plant}: env.step / simulate median {np.median(ratios):.2f} "
          f"(range {min(ratios):.2f}-{max(ratios):.2f}); CPU time median {np.median(cpu):.2f} "
          f"(range {min(cpu):.2f}-{max(cpu):.2f}; load average {load_average()})")


if __name__ == "__main__":
    main()
