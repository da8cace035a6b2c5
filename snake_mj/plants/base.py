"""The plant interface shared by the simplified model and MuJoCo."""

from __future__ import annotations

import math
from typing import Protocol

from snake_mj.core.config import ConfigError
from snake_mj.core.interface import JointCommand, ReducedState


class PlantDiverged(RuntimeError):
    """The plant's state or effort became invalid. ``time`` [s] and ``signal`` say where."""

    def __init__(self, time: float, signal: str, detail: str = ""):
        self.time, self.signal = time, signal
        super().__init__(f"run diverged at t = {time:.3f} s: {signal}" + (f" ({detail})" if detail else ""))


class Plant(Protocol):
    """A plant holding ``R`` robots.

    ``name`` is ``"simplified"`` or ``"mujoco"``; ``time`` is the simulated time [s].
    """

    name: str
    time: float

    def reset(self) -> ReducedState:
        """Put every robot in its initial state (from the scenario) and return it."""

    def state(self) -> ReducedState:
        """The current reduced state (on MuJoCo: estimated from the full state).

        Its arrays are fresh each step and never mutated afterwards: the runner keeps them.
        """

    def step(self, command: JointCommand, dt: float) -> None:
        """Advance by ``dt`` [s] with ``command`` held. Raises :class:`PlantDiverged`."""

    def close(self) -> None:
        """Release resources."""


def merged_friction(current: dict[str, float], changes: dict[str, float | None]) -> dict[str, float]:
    """``current`` ({"c_t": .., "c_n": ..} or {"mu_t": .., "mu_n": ..}: tangential first)
    updated by the non-None ``changes``, validated: keys of ``current`` only, each finite and
    > 0, the normal coefficient greater than the tangential one. Raises ConfigError."""
    out = dict(current)
    (t, n) = tuple(out)
    for key, value in changes.items():
        if value is None:
            continue
        if key not in out:
            raise ConfigError(f"set_friction({key}=...): this plant's friction has {t}, {n} only")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"set_friction({key}={value!r}): must be finite and > 0")
        out[key] = float(value)
    if not out[n] > out[t]:
        raise ConfigError(f"set_friction: {n} = {out[n]!r} must be greater than {t} = {out[t]!r}")
    return out
