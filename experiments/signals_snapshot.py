"""Every recorded signal of short triangle runs on each plant variant, to compare code versions
bit for bit (docs/plant_faults.md: the healthy path is unchanged).

    PYTHONPATH=<tree A> python experiments/signals_snapshot.py a.npz
    PYTHONPATH=<tree B> python experiments/signals_snapshot.py b.npz --compare a.npz

Runs experiments/paper_formation.toml for ``--duration`` seconds (3 by default) on the
simplified plant and on MuJoCo viscous, Coulomb and servo, saves every signal of each record
as ``<variant>/<signal>`` and, with ``--compare``, prints how many signals differ at all
(``np.array_equal``, NaN equal to NaN) and the largest difference of each that does.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from snake_mj.core import config
from snake_mj.simulation.runner import simulate

HERE = Path(__file__).resolve().parent
VARIANTS = (("simplified", "simplified", {}), ("viscous", "mujoco", {"mujoco.friction": "viscous"}),
            ("coulomb", "mujoco", {"mujoco.friction": "coulomb"}),
            ("servo", "mujoco", {"mujoco.actuation": "servo"}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--duration", type=float, default=3.0)
    args = ap.parse_args()
    sc = config.load(HERE / "paper_formation.toml")
    res = {}
    for name, plant, changes in VARIANTS:
        rec = simulate(sc.replace(**changes) if changes else sc, plant=plant,
                       duration=args.duration)
        res.update({f"{name}/{k}": v for k, v in rec.signals.items()})
    np.savez(args.out, **res)
    if args.compare is None:
        return
    ref = np.load(args.compare)
    keys = sorted(set(ref.files) | set(res))
    bad = [k for k in keys if k not in ref.files or k not in res
           or not np.array_equal(ref[k], res[k], equal_nan=True)]
    print(f"{len(keys)} signals, {len(bad)} differ")
    for k in bad:
        if k in ref.files and k in res and ref[k].shape == res[k].shape:
            print(f"  {k}: max |difference| {np.nanmax(np.abs(ref[k] - res[k])):.3g}")
        else:
            print(f"  {k}: only in one of the two, or of another shape")


if __name__ == "__main__":
    main()
