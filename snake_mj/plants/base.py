"""The plant interface shared by the simplified model and MuJoCo."""

from __future__ import annotations

from typing import Protocol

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
