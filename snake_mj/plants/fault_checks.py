"""Input checks of the plant-side fault API both plants share (docs/plant_faults.md).

The plants' ``set_actuator_faults``, ``lock_joints``, ``set_ground_patches`` and ``set_push``
(the contract of issue 14) take per-robot, per-joint arrays; this module turns what they are
given into checked float / bool arrays of the plant's shape, or raises one ConfigError naming
the argument and the allowed range. It owns no physics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from snake_mj.core.config import ConfigError
from snake_mj.core.ground import GroundPatch


def joint_array(name: str, value, shape: tuple[int, int], *, dtype=float) -> np.ndarray:
    """``value`` as a C-contiguous array of ``shape`` (R, N-1) and ``dtype`` (a fresh copy), or
    ConfigError naming ``name``."""
    try:
        arr = np.array(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected an array of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise ConfigError(f"{name}: shape {arr.shape}, expected {shape} (robots, joints)")
    return np.ascontiguousarray(arr)


def actuator_faults(gain, limit, limp, shape: tuple[int, int]):
    """Checked (gain, limit, limp): gain finite >= 0 [-], limit >= 0 or inf [N m], limp bool."""
    gain = joint_array("set_actuator_faults(gain)", gain, shape)
    limit = joint_array("set_actuator_faults(limit)", limit, shape)
    limp = joint_array("set_actuator_faults(limp)", limp, shape, dtype=bool)
    if not (np.isfinite(gain).all() and (gain >= 0).all()):
        raise ConfigError(f"set_actuator_faults(gain): must be finite and >= 0, got {gain.tolist()}")
    if np.isnan(limit).any() or not (limit >= 0).all():
        raise ConfigError(f"set_actuator_faults(limit): must be >= 0 [N m] (np.inf: none), "
                          f"got {limit.tolist()}")
    return gain, limit, limp


def ground_patches(patches: Sequence[GroundPatch], keys: tuple[str, str],
                   plant: str) -> tuple[GroundPatch, ...]:
    """The patches as a tuple, each checked: a :class:`GroundPatch` with x_min <= x_max,
    y_min <= y_max and exactly the friction ``keys`` (tangential, normal) of this ``plant``'s
    ground, both finite and > 0. ConfigError otherwise."""
    out = tuple(patches)
    t, n = keys
    for i, p in enumerate(out):
        where = f"set_ground_patches: patch {i}"
        if not isinstance(p, GroundPatch):
            raise ConfigError(f"{where}: expected a snake_mj.core.ground.GroundPatch, got {p!r}")
        if not (p.x_min <= p.x_max and p.y_min <= p.y_max):
            raise ConfigError(f"{where}: needs x_min <= x_max and y_min <= y_max, got {p}")
        if set(p.friction) != {t, n}:
            raise ConfigError(f"{where}: friction {sorted(p.friction)}; the {plant} plant's "
                              f"ground has {t}, {n}")
        for key in keys:
            v = p.friction[key]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{where}: {key} = {v!r} must be finite and > 0")
    return out


def push(force, link, n_robots: int, n_links: int) -> tuple[np.ndarray, np.ndarray]:
    """Checked (force (R, 2) finite [N], link (R,) int in 0 .. N-1)."""
    force = joint_array("set_push(force)", force, (n_robots, 2))
    if not np.isfinite(force).all():
        raise ConfigError(f"set_push(force): must be finite [N], got {force.tolist()}")
    link_arr = np.asarray(link)
    if link_arr.shape != (n_robots,) or not np.issubdtype(link_arr.dtype, np.integer):
        raise ConfigError(f"set_push(link): expected ({n_robots},) link indices, got {link!r}")
    if ((link_arr < 0) | (link_arr >= n_links)).any():
        raise ConfigError(f"set_push(link): link indices are 0 .. {n_links - 1} (0-based), "
                          f"got {link_arr.tolist()}")
    return force, link_arr.astype(np.int64)
