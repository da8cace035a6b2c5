"""The plant interface shared by the simplified model and MuJoCo."""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from snake_mj.core.config import ConfigError
from snake_mj.core.interface import InitialState, JointCommand, ReducedState


class PlantDiverged(RuntimeError):
    """The plant's state or effort became invalid. ``time`` [s] and ``signal`` say where."""

    def __init__(self, time: float, signal: str, detail: str = ""):
        self.time, self.signal = time, signal
        super().__init__(f"run diverged at t = {time:.3f} s: {signal}" + (f" ({detail})" if detail else ""))


class Plant(Protocol):
    """A plant holding ``R`` robots.

    ``name`` is ``"simplified"`` or ``"mujoco"``; ``time`` is the simulated time [s].
    """

    name: str
    time: float

    def reset(self, initial: InitialState | None = None) -> ReducedState:
        """Put every robot in its initial state (the scenario's, or ``initial``) and return it.

        Physical parameters changed by ``set_friction`` / ``set_link_mass`` (and MuJoCo's
        ``set_servo_gains``) stay; nothing is recompiled."""

    def state(self) -> ReducedState:
        """The current reduced state (on MuJoCo: estimated from the full state).

        Its arrays are fresh each step and never mutated afterwards: the runner keeps them.
        """

    def step(self, command: JointCommand, dt: float) -> None:
        """Advance by ``dt`` [s] with ``command`` held. Raises :class:`PlantDiverged`."""

    def close(self) -> None:
        """Release resources."""


@runtime_checkable
class FaultablePlant(Protocol):
    """The plant-side fault API (docs/faults.md, docs/plant_faults.md) that the fault runtime
    (:class:`snake_mj.simulation.fault_runtime.FaultRuntime`) calls at a fault window's edges.
    Both plants implement it; the runtime checks ``isinstance(plant, FaultablePlant)`` before
    a run with a plant-side fault (lock, limp, torque_limit, gain_loss, ground, push).

    Every argument is per robot (R) and, where it says so, per joint (R, N-1); the healthy
    values (gain 1, no limit, nothing limp or locked, no patch, no push) change nothing."""

    def set_actuator_faults(self, *, gain, limit, limp) -> None:
        """From the next period on, per joint: ``gain`` [-] on the joint law (or actuator
        torque), saturation ±``limit`` [N m] (np.inf: none), ``limp`` (no actuator torque)."""

    def lock_joints(self, locked) -> None:
        """Hold the True joints (R, N-1) at their angles now, release the False ones."""

    def set_ground_patches(self, patches) -> None:
        """Ground patches (:class:`snake_mj.core.ground.GroundPatch`) from the next period on;
        empty: the uniform ground."""

    def ground_patch_of(self) -> np.ndarray:
        """The index of the patch under each robot (or link) this period, -1: none."""

    def set_push(self, force, link) -> None:
        """Hold the force (R, 2) [N] (world x-y) on each robot (link ``link[r]``; the simplified
        plant: its centre of mass) from now on; zeros: none."""


def merged_friction(current: dict[str, float], changes: dict[str, float | None]) -> dict[str, float]:
    """``current`` ({"c_t": .., "c_n": ..} or {"mu_t": .., "mu_n": ..}: tangential first)
    updated by the non-None ``changes``, validated: keys of ``current`` only, each finite and
    > 0, the normal coefficient greater than the tangential one. Raises ConfigError."""
    out = dict(current)
    (t, n) = tuple(out)
    for key, value in changes.items():
        if value is None:
            continue
        if key not in out:
            raise ConfigError(f"set_friction({key}=...): this plant's friction has {t}, {n} only")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"set_friction({key}={value!r}): must be finite and > 0")
        out[key] = float(value)
    if not out[n] > out[t]:
        raise ConfigError(f"set_friction: {n} = {out[n]!r} must be greater than {t} = {out[t]!r}")
    return out


def per_robot(method: str, name: str, value, full: tuple[int, ...], unit: str, *,
              zero: bool = False) -> np.ndarray:
    """``value`` (a number, (R,) per robot, or up to ``full`` = (R, ...) itself) as a fresh
    float array of shape ``full``, each entry finite and > 0 (``zero``: >= 0). ConfigError
    naming ``method(name=...)``, the shapes allowed and the range."""
    if isinstance(full, int):
        full = (full,)
    a = np.array(value, dtype=float)
    if a.ndim > len(full) or a.shape != tuple(full[:a.ndim]):
        allowed = ", ".join(str(tuple(full[:k])) for k in range(len(full) + 1))
        raise ConfigError(f"{method}({name}=...): shape {a.shape}; allowed {allowed} "
                          "(a number, per robot, ...)")
    a = np.array(np.broadcast_to(a.reshape(a.shape + (1,) * (len(full) - a.ndim)), full))
    bad = ~np.isfinite(a) | ((a < 0) if zero else (a <= 0))
    if bad.any():
        raise ConfigError(f"{method}({name}={value!r}): must be finite and {'>=' if zero else '>'} 0 "
                          f"[{unit}]")
    return a
