"""Benchmark: the episode reset of the MuJoCo triangle env (goal, issue 13: < 2 ms, no recompile).

    python experiments/bench_env_reset.py [--resets 300] [--steps 5]

``env.reset()`` of ``load("formation", plant="mujoco", random=0)``, timed one by one
(``--steps`` random actions between resets, so each reset leaves a moving state), median and
99th percentile, for: the defaults (start poses drawn), ``friction_range=0.2``,
``mass_range=0.2`` (link masses drawn: ``set_link_mass`` with ``mj_setConst``), a given
``initial`` state, and the servo scene with ``servo_gain_range=0.2``. Checks that the MjModel
is the same object throughout. Prints the load average beside the numbers: on a shared
machine compare runs side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchlib import load_average
from snake_mj.core import config
from snake_mj.core.interface import InitialState
from snake_mj.core.paths import experiments_dir
from snake_mj.envs import load


def _initial() -> InitialState:
    rng = np.random.default_rng(0)
    return InitialState(theta=rng.uniform(-0.3, 0.3, 3), px=[0.0, 1.0, 0.0], py=[0.0, 1.0, 2.0],
                        vt=0.1, phi=rng.uniform(-0.03, 0.03, (3, 9)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=300)
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args()
    servo = config.load(experiments_dir() / "paper_formation.toml").replace(
        **{"mujoco.actuation": "servo"})
    cases = [("defaults", {}), ("friction_range=0.2", {"friction_range": 0.2}),
             ("mass_range=0.2", {"mass_range": 0.2}), ("initial", {"initial": _initial()}),
             ("servo, servo_gain_range=0.2", {"scenario": servo, "servo_gain_range": 0.2})]
    print(f"load average: {load_average()}")
    for name, kw in cases:
        env = load("formation", plant="mujoco", random=0, **kw)
        model = env.physics.plant.model
        spec, rs = env.action_spec(), np.random.RandomState(0)
        env.reset()
        times = []
        for _ in range(args.resets):
            for _ in range(args.steps):
                env.step(rs.uniform(spec.minimum, spec.maximum))
            t0 = time.perf_counter()
            env.reset()
            times.append(time.perf_counter() - t0)
        assert env.physics.plant.model is model
        t = np.array(times) * 1e3
        print(f"{name:30s} median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms "
              f"({args.resets} resets)")


if __name__ == "__main__":
    main()
