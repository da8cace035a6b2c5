"""The simplified plant (see plant.py) and its fault state.

- plant.py: :class:`SimplifiedPlant`, the paper's model (1)-(9) advanced over each control
  period by one compiled kernel (:func:`~snake_mj.plants.simplified.plant.advance`)
- fault_state.py: the plant-side faults it holds (joint gain loss, locks, per-robot ground
  patches, pushes on the centre of mass) in the form that kernel reads
"""

from snake_mj.plants.simplified.plant import SimplifiedPlant

__all__ = ["SimplifiedPlant"]
