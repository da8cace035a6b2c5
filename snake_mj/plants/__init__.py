"""Plants: the systems a controller drives. Each produces a ReducedState and takes a JointCommand.

``make_plant(scenario, name)`` builds one by name: ``"simplified"`` or ``"mujoco"``.
"""

from __future__ import annotations

from snake_mj.core.config import Scenario
from snake_mj.plants.base import Plant

PLANTS = ("simplified", "mujoco")


def make_plant(scenario: Scenario, name: str) -> Plant:
    if name == "simplified":
        from snake_mj.plants.simplified import SimplifiedPlant
        return SimplifiedPlant(scenario)
    if name == "mujoco":
        from snake_mj.plants.mujoco import MujocoPlant
        return MujocoPlant(scenario)
    raise ValueError(f"plant = {name!r}: allowed values are {', '.join(map(repr, PLANTS))}")


__all__ = ["PLANTS", "Plant", "make_plant"]
