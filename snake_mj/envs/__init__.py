"""dm_control environments over snake_mj's plants, suite-style (like dm_control.suite.swimmer).

    from snake_mj.envs import load
    env = load("formation", plant="mujoco", random=0, time_limit=5.0)
    ts = env.reset()
    ts = env.step(np.tile([0.0, 10.0], (3, 1)))     # per robot (φ_o [m], λ̇ [rad/s])

``load(task, *, plant, scenario=None, random=None, time_limit=..., **task_kwargs)`` returns a
:class:`dm_control.rl.control.Environment`; ``task`` is one of :data:`TASKS` (``track``: one
robot, experiments/paper_single.toml; ``formation``: the paper's triangle,
experiments/paper_formation.toml). ``scenario`` replaces the task's scenario (a validated
:class:`~snake_mj.core.config.Scenario`); ``task_kwargs`` go to the task
(:class:`~snake_mj.envs.tasks.PathTask`: specs, observations, reward, randomisation).
One environment step is one control period ``scenario.simulation.dt`` (0.01 s).
Task kwargs include ``action="gait"|"joints"`` (the action spec), ``friction_range``,
``mass_range``, ``servo_gain_range`` (seeded ground friction, link masses, servo gains per
episode, off by default) and ``initial`` (an InitialState every episode starts from). :mod:`snake_mj.envs.gym` adapts these environments to
Gymnasium (optional extra ``[gym]``; not imported here).
"""

from __future__ import annotations

from dm_control.rl import control

from snake_mj.core import config as cfg
from snake_mj.core.paths import experiments_dir
from snake_mj.envs.physics import SnakePhysics
from snake_mj.envs.tasks import Formation, PathTask, Track

TASKS = {"track": (Track, "paper_single.toml"), "formation": (Formation, "paper_formation.toml")}
DEFAULT_TIME_LIMIT = 20.0
"""Episode length [s] of simulated time (2000 steps)."""


def load(task: str, *, plant: str = "simplified", scenario: cfg.Scenario | None = None,
         random=None, time_limit: float = DEFAULT_TIME_LIMIT, **task_kwargs) -> control.Environment:
    """The ``task`` environment on ``plant``; ``random``: seed or np.random.RandomState."""
    if task not in TASKS:
        raise cfg.ConfigError(f"task = {task!r}: allowed values are {', '.join(map(repr, TASKS))}")
    cls, file = TASKS[task]
    sc = scenario if scenario is not None else cfg.load(experiments_dir() / file)
    physics = SnakePhysics(sc, plant)
    return control.Environment(physics, cls(random=random, **task_kwargs), time_limit=time_limit)


__all__ = ["TASKS", "Formation", "PathTask", "SnakePhysics", "Track", "load"]
