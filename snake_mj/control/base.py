"""The controller interface: what any controller (the paper's or a user's) must provide.

A controller is constructed from the :class:`~snake_mj.core.config.Scenario`, is reset with the
initial reduced state and is then stepped every control period. It sees only the
:class:`~snake_mj.core.interface.ReducedState` of all robots (leading axis ``R``) and knows nothing of
the plant that produced it. Its output is held over the period (zero-order hold).

Signals: besides the joint command, a controller returns named per-robot arrays that the
runner records. The metrics and figures read these names when present (NaN otherwise):

  ``theta_ref`` [rad], ``vt_ref`` [m/s], ``pt_ref`` [m], ``lambda`` [rad],
  ``lambda_dot`` [rad/s], ``phi_o`` [m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from snake_mj.core.interface import JointCommand, ReducedState


@dataclass(frozen=True)
class ControlOutput:
    """One control step's result.

    Attributes:
      command: the joint command held over the next period.
      signals: name -> (R,) or (R, N-1) array recorded with the run.
    """

    command: JointCommand
    signals: dict[str, np.ndarray] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """Interface of a snake_mj controller. ``__init__(scenario)`` builds it."""

    def reset(self, state: ReducedState) -> None:
        """Set the internal state for a run starting at ``state`` (time 0)."""

    def step(self, t: float, state: ReducedState) -> ControlOutput:
        """Compute the command at time ``t`` [s] from ``state`` and advance the controller's
        internal state by one control period (``scenario.simulation.dt``)."""
