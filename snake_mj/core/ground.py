"""Ground patches: rectangles of the floor with other friction than the scenario's.

:class:`GroundPatch` is the value the ``ground`` faults of a scenario resolve to and what the
plants' ``set_ground_patches`` take (the contract: docs/faults.md). It owns the geometry test
and nothing else; the plants decide per control period which patch a link or a robot is in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GroundPatch:
    """The axis-aligned rectangle [x_min, x_max] x [y_min, y_max] [m] (world frame) with the
    friction ``friction``: {"c_t", "c_n"} [kg/s] (viscous ground) or {"mu_t", "mu_n"} [-]
    (Coulomb contacts), tangential first."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    friction: dict[str, float]

    def contains(self, x, y) -> np.ndarray:
        """Whether the points (x, y) [m] (arrays of one shape) lie in the patch, borders included."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)


def patch_index(patches, x, y) -> np.ndarray:
    """Index (int, the shape of x) of the last patch of ``patches`` containing each point, -1 for
    none (where patches overlap the last listed wins)."""
    out = np.full(np.shape(x), -1, dtype=np.int64)
    for i, p in enumerate(patches):
        out[p.contains(x, y)] = i
    return out
