"""The closed loop: plant -> reduced state -> controller -> joint command -> plant.

This module owns the time loop and nothing else. It is the same for every plant and every
controller: each control period ``dt`` it reads the plant's reduced state, steps the
controller, records both and advances the plant by ``dt`` with the command held.
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Callable
from dataclasses import fields

import numpy as np

from .config import ConfigError, Scenario
from .control.base import ControlOutput, Controller
from .control.paper import PaperController
from .plants import Plant, make_plant
from .plants.base import PlantDiverged
from .record import RunRecord, derive
from .state import ReducedState


class RunFailed(RuntimeError):
    """The run stopped early (divergence or interruption). ``record`` holds what ran."""

    def __init__(self, message: str, record: RunRecord):
        super().__init__(message)
        self.record = record


def load_controller_class(path: str) -> type:
    """Import a controller class from ``"package.module:Class"``."""
    mod_name, sep, cls_name = path.partition(":")
    if not sep or not mod_name or not cls_name:
        raise ConfigError(f"controller = {path!r}: expected 'package.module:Class'")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError(f"controller = {path!r}: cannot import {mod_name!r} ({exc})") from None
    try:
        return getattr(module, cls_name)
    except AttributeError:
        raise ConfigError(f"controller = {path!r}: {mod_name!r} has no attribute {cls_name!r}") from None


def make_controller(scenario: Scenario) -> Controller:
    """The scenario's controller: the paper's by default."""
    return PaperController(scenario)


class _Recorder:
    """Preallocated (T, R, ...) arrays filled one sample at a time."""

    def __init__(self, n_samples: int):
        self.n = n_samples
        self.k = 0
        self.arrays: dict[str, np.ndarray] = {}
        self._state_names = None

    @staticmethod
    def _command_signals(cmd):
        return (("phi_ref", cmd.phi_ref), ("phi_dot_ref", cmd.phi_dot_ref),
                ("phi_ddot_ref", cmd.phi_ddot_ref))

    def add(self, state: ReducedState, out: ControlOutput, u_bar: np.ndarray,
            extra: dict[str, np.ndarray]) -> None:
        k = self.k
        if k == 0:
            for f in fields(state):
                v = getattr(state, f.name)
                self.arrays[f.name] = np.full((self.n,) + v.shape, np.nan)
            for name, v in (("u_bar", u_bar), *self._command_signals(out.command),
                            *out.signals.items(), *extra.items()):
                v = np.asarray(v)
                self.arrays[name] = np.full((self.n,) + v.shape, np.nan if v.dtype.kind == "f" else 0,
                                            dtype=float if v.dtype.kind == "f" else v.dtype)
            self._state_names = [f.name for f in fields(state)]
        a = self.arrays
        for name in self._state_names:
            a[name][k] = getattr(state, name)
        a["u_bar"][k] = u_bar
        for name, v in self._command_signals(out.command):
            a[name][k] = v
        for name, v in out.signals.items():
            a[name][k] = v
        for name, v in extra.items():
            a[name][k] = v
        self.k = k + 1

    def trimmed(self) -> dict[str, np.ndarray]:
        return {name: v[:self.k] for name, v in self.arrays.items()}


def simulate(scenario: Scenario, *, plant: Plant | str = "simplified",
             controller: Controller | None = None, duration: float | None = None,
             progress: Callable[[float, float], None] | None = None) -> RunRecord:
    """Run ``scenario`` in closed loop and return the record.

    Args:
      scenario: the resolved scenario.
      plant: a :class:`~snake_mj.plants.Plant` or its name.
      controller: defaults to the scenario's controller (the paper's).
      duration: overrides ``scenario.simulation.duration`` [s].
      progress: called as ``progress(t, wall_s)`` about every simulated second.

    Raises:
      RunFailed: the plant diverged, the controller produced non-finite values, or the run was
        interrupted (KeyboardInterrupt); ``.record`` holds every sample until then.
    """
    if isinstance(plant, str):
        plant = make_plant(scenario, plant)
    controller = controller if controller is not None else make_controller(scenario)
    dt = scenario.simulation.dt
    duration = scenario.simulation.duration if duration is None else duration
    n_steps = int(round(duration / dt))
    rec = _Recorder(n_steps + 1)
    state = plant.reset()
    controller.reset(state)
    # plants with real links (MuJoCo) report their poses, (R, N, 3) = (x, y, angle)
    link_poses = getattr(plant, "link_poses", None)
    failure = None
    wall0 = _time.perf_counter()
    next_report = 1.0
    try:
        for k in range(n_steps + 1):
            t = k * dt
            out = controller.step(t, state)
            u_bar = out.command.accel(0.0, state.phi, state.v_phi)
            if not math.isfinite(float(u_bar.sum())):
                bad = state.is_finite()
                signal = f"reduced state {bad}" if bad else "controller joint command"
                raise PlantDiverged(t, signal, "non-finite value")
            rec.add(state, out, u_bar, {"link_pose": link_poses()} if link_poses else {})
            if k == n_steps:
                break
            plant.step(out.command, dt)
            state = plant.state()
            if progress is not None and t + dt >= next_report:
                progress(t + dt, _time.perf_counter() - wall0)
                next_report += 1.0
    except PlantDiverged as exc:
        failure = str(exc)
    except KeyboardInterrupt:
        failure = f"interrupted at t = {rec.k * dt:.3f} s"
    finally:
        plant.close()
    wall = _time.perf_counter() - wall0
    signals = rec.trimmed()
    t = np.arange(rec.k) * dt
    if rec.k:
        signals.update(derive(scenario, signals))
    meta = {"wall_s": wall, "completed": failure is None, "failure": failure,
            "controller": f"{type(controller).__module__}:{type(controller).__qualname__}"}
    record = RunRecord(scenario, plant.name, t, signals, meta)
    if failure is not None:
        raise RunFailed(failure, record)
    return record
