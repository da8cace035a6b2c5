"""The paper's controller as a policy of the gait-level action spec.

:class:`PaperPolicy` rebuilds the :class:`~snake_mj.core.interface.ReducedState` from an
observation, steps :class:`~snake_mj.control.paper.PaperController` on it and returns its
signals ``phi_o`` (the filtered joint offset (19) [m]) and ``lambda_dot`` [rad/s] as the
action, clipped to the spec. The controller's own command also carries φ̇_o, φ̈_o and
u_λ = λ̈; the env holds φ_o and λ̇ over the period, so this is the controller seen through
the gait-level actuator, not the controller itself.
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
        out = self.controller.step(self._t, state)
        self._t += self.dt
        action = np.stack([out.signals["phi_o"], out.signals["lambda_dot"]], axis=-1)
        return np.clip(action, self.spec.minimum, self.spec.maximum)
