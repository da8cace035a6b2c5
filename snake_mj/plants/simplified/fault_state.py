"""The plant-side faults of the simplified plant: joint gain loss, joint locks, ground patches
(per-robot friction) and pushes on the centre of mass (docs/plant_faults.md).

:class:`SimplifiedFaults` holds the fault state; the plant's one kernel
(:func:`snake_mj.plants.simplified.plant.advance`) takes it every period, healthy or not (a healthy
plant: every joint NOMINAL, no push, its own coefficients, so the terms vanish exactly).
Per joint (``mode``):

- ``NOMINAL``: the closed form of (13), as ``advance``;
- ``GAIN``: φ̈ = g ū (a gain g > 0 on the joint law): with e = φ - φ_ref,
  ë = (g - 1) φ̈_ref(τ) - g k_d ė - g k_p e, φ̈_ref linear in τ, solved exactly: the particular
  solution e_p = α + β τ (β = (g - 1) j / (g k_p), α = ((g - 1) a - g k_d β) / (g k_p), a, j the
  command's φ̈_ref, φ⃛_ref) plus exp(A_g τ) (e(0) - e_p(0)), A_g = [[0, 1], [-g k_p, -g k_d]];
- ``COAST``: g = 0, φ̈ = 0;
- ``LOCKED``: φ = the lock angle, φ̇ = 0.

Per robot: its row of the model's rate coefficients (a ground patch under its centre of mass
gives other c_t, c_n) and a force F (world x-y) [N] on its centre of mass, added to (8), (9)
as F·(cos θ, sin θ) / (N m) and F·(-sin θ, cos θ) / (N m).
"""

from __future__ import annotations

import numpy as np

NOMINAL, GAIN, COAST, LOCKED = 0, 1, 2, 3


class SimplifiedFaults:
    """Fault state of one simplified plant (R robots, K = N-1 joints): the per-joint and
    per-robot arguments of :func:`snake_mj.plants.simplified.plant.advance`; ``active`` says whether
    any fault is set (the plant then works out the ground under each robot and the gain tables)."""

    def __init__(self, n_robots: int, n_joints: int):
        R, K = n_robots, n_joints
        self.shape = (R, K)
        self.gain = np.ones((R, K))
        self.locked = np.zeros((R, K), dtype=bool)
        self.lock_phi = np.zeros((R, K))
        self.mode = np.zeros((R, K), dtype=np.int64)
        self.patches: tuple = ()
        self.patch_of = np.full((R, 1), -1, dtype=np.int64)
        self.push = np.zeros((R, 2))
        self.active = False
        self._gtab_key, self._gtab = None, None

    def update(self) -> None:
        """:attr:`mode` and :attr:`active` from the faults set."""
        self.mode[:] = np.where(self.gain == 1.0, NOMINAL, np.where(self.gain == 0.0, COAST, GAIN))
        self.mode[self.locked] = LOCKED
        self.active = bool(self.mode.any() or self.patches or self.push.any())

    def gain_tables(self, table_of, k_p: float, k_d: float, dt: float, substeps: int) -> np.ndarray:
        """(R, K, 2 substeps, 4) exp(A_g τ) entries of the GAIN joints (``table_of`` is
        plant._period_table, cached per gain); zeros elsewhere."""
        key = (k_p, k_d, dt, substeps, self.mode.tobytes(), self.gain.tobytes())
        if key == self._gtab_key:
            return self._gtab
        out = np.zeros(self.shape + (2 * substeps, 4))
        gain_joints = self.mode == GAIN
        if gain_joints.any() and not k_p > 0:
            raise ValueError(f"a joint gain fault needs the command's k_p > 0, got {k_p!r}")
        for g in np.unique(self.gain[gain_joints]):
            out[gain_joints & (self.gain == g)] = table_of(g * k_p, g * k_d, dt, substeps)[:, 3:]
        self._gtab_key, self._gtab = key, out
        return out

    def clear(self) -> None:
        R, K = self.shape
        self.gain[:], self.locked[:], self.lock_phi[:], self.push[:] = 1.0, False, 0.0, 0.0
        self.patches = ()
        self.patch_of[:] = -1
        self.update()
