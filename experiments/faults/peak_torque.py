"""Healthy peak hinge torques on MuJoCo: what a torque_limit fault has to stay above.

    python experiments/faults/peak_torque.py [--duration 30]

Runs the triangle (experiments/faults/torque_limit.toml without its fault) in closed loop and
one snake (the default scenario) at the open-loop gait of ω = 11 rad/s, computed torque, viscous
ground, and writes per joint the largest |τ| [N m] over every physics step, in three windows
(the start-up transient, its tail, the rest). Sizes the grid of sweep_torque_limit.toml and the
thresholds of tests/test_faults_effects.py.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import snake_mj
from snake_mj.control.paper import OpenLoopGait
from snake_mj.core import config as cfg
from snake_mj.plants.mujoco.plant import MujocoPlant
from snake_mj.simulation.runner import RunFailed


class _Peaks(MujocoPlant):
    """The MuJoCo plant keeping, per control period, the largest |τ| of its physics steps."""

    def step(self, *args, **kwargs):
        out = super().step(*args, **kwargs)
        if self._trace_steps:
            self.__dict__.setdefault("peaks", []).append(np.abs(self.steps["torque"]).max(0))
        return out


def peaks(sc, controller, duration: float) -> list[tuple[float, float, np.ndarray]]:
    plant = _Peaks(sc)
    plant.record_steps(True)
    plant.peaks = []
    kw = {} if controller is None else {"controller": controller}
    try:
        r = snake_mj.simulate(sc, plant=plant, duration=duration, **kw)
    except RunFailed as failed:
        r = failed.record
    p, t = np.array(plant.peaks), r.t[1:len(plant.peaks) + 1]
    return [(a, b, p[(t > a) & (t <= b)].max((0, 1))) for a, b in ((0, 0.5), (0.5, 2.0), (2.0, duration))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    root = __import__("pathlib").Path(__file__).resolve().parent
    tri = cfg.from_dict({**cfg.to_dict(cfg.load(root / "torque_limit.toml")), "faults": []})
    one = cfg.from_dict({})
    for name, sc, ctl in (("triangle, closed loop", tri, None),
                          ("one snake, open loop 11 rad/s", one, OpenLoopGait(one, omega=11.0))):
        for a, b, tau in peaks(sc, ctl, args.duration):
            sys.stdout.write(f"{name}, t in ({a:g}, {b:g}] s: max |tau| per joint [N m] "
                             + " ".join(f"{x:.2f}" for x in tau) + "\n")


if __name__ == "__main__":
    main()
