"""dm_control environments over snake_mj's plants, suite-style (like dm_control.suite.swimmer).

    from snake_mj.envs import load
    env = load("formation", plant="mujoco", random=0, time_limit=5.0)
    ts = env.reset()                                # FIRST: reward and discount None
    ts = env.step(np.tile([0.0, 10.0], (3, 1)))     # per robot (φ_o [m], λ̇ [rad/s])
    frame = env.physics.render(240, 320, camera_id="track")   # (240, 320, 3) uint8

``load(task, *, plant, scenario=None, random=None, time_limit=..., **task_kwargs)`` returns a
:class:`SnakeEnvironment`, a :class:`dm_control.rl.control.Environment` (as there, ``step`` on
a fresh or ended environment is the reset: FIRST, reward None, the action ignored) whose
``reward_spec()`` is bounded, [0, 1], and whose ``close()`` frees the renderer's contexts;
``task`` is one of :data:`TASKS` (``track``: one robot, experiments/paper_single.toml;
``formation``: the paper's triangle,
experiments/paper_formation.toml). ``scenario`` replaces the task's scenario (a validated
:class:`~snake_mj.core.config.Scenario`); ``task_kwargs`` go to the task
(:class:`~snake_mj.envs.tasks.PathTask`: specs, observations, reward, randomisation).
One environment step is one control period ``scenario.simulation.dt`` (0.01 s).
Task kwargs include ``action="gait"|"joints"`` (the action spec), ``friction_range``,
``mass_range``, ``servo_gain_range`` (seeded ground friction, link masses, servo gains per
episode, off by default) and ``initial`` (an InitialState every episode starts from, the
random heading and lateral draws on top unless ``heading_range=0, lateral_range=0``).
The actions keep physical units (the action spec's bounds, dm_control's convention: φ_o in
±0.05 m, λ̇ in [0, 40] rad/s); a learner that wants [-1, 1] maps a ↦ min + (a + 1)(max -
min)/2 with the spec's ``minimum`` and ``maximum``, which :mod:`snake_mj.envs.gym` does by
default (``SnakeGymEnv(normalize_actions=True)``, optional extra ``[gym]``; not imported here).
Pixels: ``env.physics.render`` (:class:`SnakePhysics`), so
``dm_control.suite.wrappers.pixels.Wrapper(load(...))`` adds them as an observation.
"""

from __future__ import annotations

import numpy as np
from dm_control.rl import control
from dm_env import specs

from snake_mj.core import config as cfg
from snake_mj.core.paths import experiments_dir
from snake_mj.envs.physics import SnakePhysics
from snake_mj.envs.tasks import REWARD_RANGE, Formation, PathTask, Track

TASKS = {"track": (Track, "paper_single.toml"), "formation": (Formation, "paper_formation.toml")}
DEFAULT_TIME_LIMIT = 20.0
"""Episode length [s] of simulated time (2000 steps)."""


class SnakeEnvironment(control.Environment):
    """dm_control's ``control.Environment`` with the tasks' reward spec and a ``close``."""

    def reward_spec(self) -> specs.BoundedArray:
        """A float64 scalar in [0, 1] (:class:`~snake_mj.envs.tasks.PathTask`'s reward)."""
        return specs.BoundedArray((), np.float64, REWARD_RANGE[0], REWARD_RANGE[1],
                                  name="reward")

    def close(self) -> None:
        """Free the physics' rendering contexts (:meth:`SnakePhysics.free`)."""
        self.physics.free()


def load(task: str, *, plant: str = "simplified", scenario: cfg.Scenario | None = None,
         random=None, time_limit: float = DEFAULT_TIME_LIMIT, **task_kwargs) -> SnakeEnvironment:
    """The ``task`` environment on ``plant``; ``random``: seed or np.random.RandomState."""
    if task not in TASKS:
        raise cfg.ConfigError(f"task = {task!r}: allowed values are {', '.join(map(repr, TASKS))}")
    cls, file = TASKS[task]
    sc = scenario if scenario is not None else cfg.load(experiments_dir() / file)
    physics = SnakePhysics(sc, plant)
    return SnakeEnvironment(physics, cls(random=random, **task_kwargs), time_limit=time_limit)


__all__ = ["TASKS", "Formation", "PathTask", "SnakeEnvironment", "SnakePhysics", "Track", "load"]
