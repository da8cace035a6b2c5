"""The paper's controller as a policy of the gait-level action spec.

:class:`PaperPolicy` rebuilds the :class:`~snake_mj.core.interface.ReducedState` from an
observation, steps :class:`~snake_mj.control.paper.PaperController` on it and returns, as the action,
the joint offset φ_o [m] (its filter (19)) and the gait frequency λ̇ [rad/s] the controller
reaches at the end of the period, clipped to the spec: the env ramps to them, so λ̈ = u_λ
and φ̇_o are as the controller's own command has them (φ̈_o, φ⃛_o of the filter are dropped).
The end values are :meth:`~snake_mj.control.paper.PaperController.period_end`.
"""

from __future__ import annotations

import dm_env
import numpy as np

from snake_mj.control.paper import PaperController
from snake_mj.core.config import Scenario
from snake_mj.core.interface import ReducedState

_FIELDS = ("phi", "v_phi", "theta", "v_theta", "px", "py", "vt", "vn", "pt")


def reduced_state(observation) -> ReducedState:
    """The ReducedState held in an observation of :class:`~snake_mj.envs.tasks.PathTask`."""
    return ReducedState(*(np.ascontiguousarray(observation[k], dtype=float) for k in _FIELDS))


class PaperPolicy:
    """``policy(timestep) -> action`` (R, 2); resets the controller on a FIRST timestep."""

    def __init__(self, scenario: Scenario, action_spec):
        self.controller = PaperController(scenario)
        self.dt = float(scenario.simulation.dt)
        self.spec = action_spec
        self._t = 0.0

    def __call__(self, timestep: dm_env.TimeStep) -> np.ndarray:
        state = reduced_state(timestep.observation)
        if timestep.first():
            self.controller.reset(state)
            self._t = 0.0
        self.controller.step(self._t, state)
        self._t += self.dt
        action = np.stack(self.controller.period_end(), axis=-1)
        return np.clip(action, self.spec.minimum, self.spec.maximum)
