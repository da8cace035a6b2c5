"""Plants: the systems a controller drives. Each produces a ReducedState and takes a JointCommand.

``make_plant(scenario, name)`` builds one by name: ``"simplified"`` or ``"mujoco"``.
"""

from __future__ import annotations

from ..config import Scenario
from .base import Plant

PLANTS = ("simplified", "mujoco")


def make_plant(scenario: Scenario, name: str) -> Plant:
    if name == "simplified":
        from .simplified import SimplifiedPlant
        return SimplifiedPlant(scenario)
    if name == "mujoco":
        from .mujoco import MujocoPlant
        return MujocoPlant(scenario)
    raise ValueError(f"plant = {name!r}: allowed values are {', '.join(map(repr, PLANTS))}")


__all__ = ["PLANTS", "Plant", "make_plant"]
