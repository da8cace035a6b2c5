"""A Gymnasium adapter over the dm_control environments of :func:`snake_mj.envs.load`.

    from snake_mj.envs.gym import SnakeGymEnv
    env = SnakeGymEnv("formation", plant="mujoco", time_limit=5.0, render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    frame = env.render()                        # (240, 320, 3) uint8

Needs the optional extra ``pip install -e ".[gym]"`` (``gymnasium>=1.0``; Gymnasium's
``RecordVideo`` needs ``moviepy`` too). :class:`SnakeGymEnv` owns the mapping (its docstring
has the tables). ``reset(seed=)`` reseeds the task's ``random`` (the episode's start and
friction draws), so one seed gives one episode. ``step`` returns ``terminated`` when the plant
diverged (dm_env discount 0: the episode ended in a PhysicsError) and ``truncated`` at the
time limit (discount 1); ``info`` holds the simulated ``time`` [s], the ``diverged`` message
(or None) and the episode's drawn ``friction``. As Gymnasium's ``OrderEnforcing`` does,
``step`` before the first ``reset`` or after an episode ended (terminated or truncated)
raises ``gymnasium.error.ResetNeeded`` (the dm_env below would silently start a new episode).
An action must have exactly ``action_space.shape`` (a flat array of the right size is refused
too: a ConfigError naming the expected shape, the dm task's one check); its values are
clipped to the bounds, not refused, so this is a shape check, not ``action_space.contains``.
:func:`register` adds ``snake_mj/Track-v0`` and ``snake_mj/Formation-v0`` to
``gymnasium.make`` (their kwargs go to :class:`SnakeGymEnv`).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from snake_mj.core.config import ConfigError
from snake_mj.envs import load
from snake_mj.envs.physics import exact_shape

IDS = {"snake_mj/Track-v0": "track", "snake_mj/Formation-v0": "formation"}


class SnakeGymEnv(gymnasium.Env):
    """``gymnasium.Env`` over ``load(task, plant=plant, **load_kwargs)`` (R robots, N links).

    Action: a float32 ``Box`` of the task's action spec's shape, (R, 2) (``action="gait"``) or
    (R, N-1) (``"joints"``). With ``normalize_actions=True`` (the default) every entry is in
    [-1, 1] and maps affinely onto the spec's bounds, u = mid + half a (mid, half: the
    bounds' centre and half-width, :meth:`physical_action`; :meth:`normalized_action` is the
    inverse):

    =====================  ===========  =====================  ===========================
    action column          a            physical value u       bounds of u
    =====================  ===========  =====================  ===========================
    gait 0: φ_o [m]        [-1, 1]      0.05 a                 ±PHI_O_MAX = ±0.05 m
    gait 1: λ̇ [rad/s]      [-1, 1]      20 (a + 1)             [0, LAMBDA_DOT_MAX = 40]
    joints: φ_ref [m]      [-1, 1]      (α + 0.05) a           ±(α + PHI_REF_MARGIN)
    =====================  ===========  =====================  ===========================

    (a = 0 is a straight gait at 20 rad/s, so a policy centred on 0 moves.) With
    ``normalize_actions=False`` the space is the spec itself, physical units, float64. Either
    way out-of-bound values are clipped (after the mapping), as the dm task does.

    Observation (float64): with ``flatten=True`` (the default; what Stable-Baselines3 wants:
    a 1-D ``Box``) the observation dict's arrays raveled and concatenated in the spec's key
    order (:attr:`observation_keys` says which slice is which), else a ``spaces.Dict`` of
    ``Box`` es of the spec's shapes. Bounds from the dm spec
    (:data:`~snake_mj.envs.tasks.OBSERVATION_BOUNDS`):

    ==============================================  ===========  ========================
    keys                                            bounds       why
    ==============================================  ===========  ========================
    gait_phase (cos λ, sin λ)                       [-1, 1]      by construction
    phi, v_phi, theta, v_theta, px, py, vt, vn, pt  unbounded    no physical bound
    cross_track, heading_error, speed_error,        unbounded    errors of those
    sync_error (formation)
    ==============================================  ===========  ========================

    Reward: a float in [0, 1] (:class:`~snake_mj.envs.tasks.PathTask`), 0 on the diverged
    step.

    Rendering: ``render_mode="rgb_array"`` makes :meth:`render` return the current state drawn
    by :meth:`SnakePhysics.render <snake_mj.envs.physics.SnakePhysics.render>` with
    ``render_kwargs`` (``height`` 240, ``width`` 320, ``camera_id`` 0 / ``"track"`` or 1 /
    ``"top"``, ``caption`` False; checked here); ``metadata["render_fps"]`` is one frame per
    step, 1 / dt (100). :meth:`close` frees the OpenGL contexts.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, task: str = "track", *, plant: str = "simplified", flatten: bool = True,
                 normalize_actions: bool = True, render_mode: str | None = None,
                 render_kwargs: dict | None = None, **load_kwargs):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode = {render_mode!r}: allowed values are None, "
                              f"{', '.join(map(repr, self.metadata['render_modes']))}")
        self.render_mode = render_mode
        self.dm_env = load(task, plant=plant, **load_kwargs)   # first: it picks the GL backend
        self.render_kwargs = self._render_kwargs(render_kwargs)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dm_env.physics.dt}
        self.flatten = bool(flatten)
        self.normalize_actions = bool(normalize_actions)
        a = self.dm_env.action_spec()
        self._spec_name, self._shape = a.name, a.shape
        lo, hi = np.broadcast_to(a.minimum, a.shape), np.broadcast_to(a.maximum, a.shape)
        self._mid, self._half = (lo + hi) / 2, (hi - lo) / 2
        self._action = np.empty(a.shape)                 # the physical action, reused
        if self.normalize_actions:
            self.action_space = spaces.Box(-1.0, 1.0, a.shape, np.float32)
        else:
            self.action_space = spaces.Box(lo.astype(np.float64), hi.astype(np.float64),
                                           a.shape, np.float64)
        self._done: str | None = "step() called before reset(); call reset() first"
        """Why ``step`` needs a ``reset`` first (None: an episode is running)."""
        obs_spec = self.dm_env.observation_spec()
        self.observation_keys: dict[str, slice] = {}
        start = 0
        for key, s in obs_spec.items():
            size = int(np.prod(s.shape))
            self.observation_keys[key] = slice(start, start + size)
            start += size
        boxes = {k: spaces.Box(np.broadcast_to(getattr(s, "minimum", -np.inf), s.shape),
                               np.broadcast_to(getattr(s, "maximum", np.inf), s.shape),
                               s.shape, np.float64) for k, s in obs_spec.items()}
        if self.flatten:
            self.observation_space = spaces.Box(
                np.concatenate([b.low.ravel() for b in boxes.values()]),
                np.concatenate([b.high.ravel() for b in boxes.values()]), (start,), np.float64)
        else:
            self.observation_space = spaces.Dict(boxes)

    @staticmethod
    def _render_kwargs(kwargs: dict | None) -> dict:
        from snake_mj.envs.pixels import check_render_args

        out = {"height": 240, "width": 320, "camera_id": 0, "caption": False}
        unknown = set(kwargs or {}) - set(out)
        if unknown:
            raise ConfigError(f"render_kwargs: unknown keys {sorted(unknown)}; allowed: "
                              f"{', '.join(out)}")
        out.update(kwargs or {})
        check_render_args(out["height"], out["width"], out["camera_id"])
        return out

    def physical_action(self, action) -> np.ndarray:
        """The physical action (the dm spec's units) of an action of :attr:`action_space`
        (a new float64 array; with ``normalize_actions=False`` the action itself)."""
        a = exact_shape(f"action ({self._spec_name})", action, self._shape)
        return self._mid + self._half * a if self.normalize_actions else a.copy()

    def normalized_action(self, physical) -> np.ndarray:
        """The inverse of :meth:`physical_action`: the [-1, 1] action (float32) that maps to
        ``physical`` (in the spec's units)."""
        u = exact_shape(f"action ({self._spec_name})", physical, self._shape)
        return ((u - self._mid) / self._half).astype(np.float32)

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
        if self.normalize_actions:      # u = mid + half a, into the reused buffer
            a = exact_shape(f"action ({self._spec_name})", action, self._shape)
            action = np.multiply(self._half, a, out=self._action)
            action += self._mid
        ts = self.dm_env.step(action)      # the task checks the shape (module docstring)
        last = ts.last()
        terminated = bool(last and ts.discount == 0.0)
        if last:
            self._done = ("step() called after the episode ended ("
                          f"{'terminated' if terminated else 'truncated'}); call reset()")
        return (self._obs(ts.observation), float(ts.reward), terminated,
                bool(last and not terminated), self._info())

    def render(self) -> np.ndarray | None:
        """The current state as (height, width, 3) uint8 with ``render_mode="rgb_array"``;
        None without a render mode (Gymnasium's convention)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode: pass "
                                  "SnakeGymEnv(..., render_mode='rgb_array')")
            return None
        return self.dm_env.physics.render(**self.render_kwargs)

    def close(self) -> None:
        self.dm_env.close()


def register() -> None:
    """Add :data:`IDS` to ``gymnasium.make`` (idempotent)."""
    for env_id, task in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=SnakeGymEnv, kwargs={"task": task})
