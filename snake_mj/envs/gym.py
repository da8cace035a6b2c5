"""A Gymnasium adapter over the dm_control environments of :func:`snake_mj.envs.load`.

    from snake_mj.envs.gym import SnakeGymEnv
    env = SnakeGymEnv("formation", plant="mujoco", time_limit=5.0)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Needs the optional extra ``pip install -e ".[gym]"`` (``gymnasium>=1.0``).
:class:`SnakeGymEnv` owns the mapping: the action space is the task's action spec as a
float64 ``Box`` of the same shape and bounds; the observation space is either one float64
``Box`` of the observation dict's arrays raveled and concatenated in the spec's key order
(``flatten=True``, the default; :attr:`SnakeGymEnv.observation_keys` says which slice is which)
or a ``spaces.Dict`` of unbounded ``Box`` es. ``reset(seed=)`` reseeds the task's ``random``
(the episode's start and friction draws), so one seed gives one episode. ``step`` returns
``terminated`` when the plant diverged (dm_env discount 0: the episode ended in a
PhysicsError) and ``truncated`` at the time limit (discount 1); ``info`` holds the simulated
``time`` [s], the ``diverged`` message (or None) and the episode's drawn ``friction``.
As Gymnasium's ``OrderEnforcing`` does, ``step`` before the first ``reset`` or after an
episode ended (terminated or truncated) raises ``gymnasium.error.ResetNeeded`` (the dm_env
below would silently start a new episode). An action must have exactly
``action_space.shape`` (a flat array of the right size is refused too: a ConfigError naming
the expected shape, the dm task's one check); its values are clipped to the bounds, not
refused, so this is a shape check, not ``action_space.contains``.
:func:`register` adds ``snake_mj/Track-v0`` and ``snake_mj/Formation-v0`` to
``gymnasium.make`` (their kwargs go to :class:`SnakeGymEnv`).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from snake_mj.envs import load

IDS = {"snake_mj/Track-v0": "track", "snake_mj/Formation-v0": "formation"}


class SnakeGymEnv(gymnasium.Env):
    """``gymnasium.Env`` over ``load(task, plant=plant, **load_kwargs)``; see the module."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "track", *, plant: str = "simplified", flatten: bool = True,
                 **load_kwargs):
        self.dm_env = load(task, plant=plant, **load_kwargs)
        self.flatten = bool(flatten)
        a = self.dm_env.action_spec()
        self.action_space = spaces.Box(np.asarray(a.minimum, np.float64),
                                       np.asarray(a.maximum, np.float64), a.shape, np.float64)
        self._done: str | None = "step() called before reset(); call reset() first"
        """Why ``step`` needs a ``reset`` first (None: an episode is running)."""
        obs_spec = self.dm_env.observation_spec()
        self.observation_keys: dict[str, slice] = {}
        start = 0
        for key, s in obs_spec.items():
            size = int(np.prod(s.shape))
            self.observation_keys[key] = slice(start, start + size)
            start += size
        if self.flatten:
            self.observation_space = spaces.Box(-np.inf, np.inf, (start,), np.float64)
        else:
            self.observation_space = spaces.Dict(
                {k: spaces.Box(-np.inf, np.inf, s.shape, np.float64) for k, s in obs_spec.items()})

    def _obs(self, observation):
        if self.flatten:
            return np.concatenate([np.ravel(observation[k]) for k in self.observation_keys])
        return {k: np.asarray(observation[k], np.float64) for k in self.observation_keys}

    def _info(self) -> dict:
        ph = self.dm_env.physics
        return {"time": ph.time(), "diverged": None if ph.diverged is None else str(ph.diverged),
                "friction": self.dm_env.task.friction}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.dm_env.task.random.seed(seed)
        ts = self.dm_env.reset()
        self._done = None
        return self._obs(ts.observation), self._info()

    def step(self, action):
        if self._done is not None:
            raise ResetNeeded(self._done)
        ts = self.dm_env.step(action)      # the task checks the shape (module docstring)
        last = ts.last()
        terminated = bool(last and ts.discount == 0.0)
        if last:
            self._done = ("step() called after the episode ended ("
                          f"{'terminated' if terminated else 'truncated'}); call reset()")
        return (self._obs(ts.observation), float(ts.reward), terminated,
                bool(last and not terminated), self._info())

    def close(self) -> None:
        self.dm_env.close()


def register() -> None:
    """Add :data:`IDS` to ``gymnasium.make`` (idempotent)."""
    for env_id, task in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=SnakeGymEnv, kwargs={"task": task})
