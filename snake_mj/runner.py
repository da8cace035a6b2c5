"""The closed loop: plant -> reduced state -> controller -> joint command -> plant.

This module owns the time loop and nothing else. It is the same for every plant and every
controller: each control period ``dt`` it reads the plant's reduced state, steps the
controller, records both and advances the plant by ``dt`` with the command held.
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Callable, Iterable
from dataclasses import fields
from typing import NamedTuple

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
    """The scenario's controller (``scenario.controller``): the paper's by default."""
    if scenario.controller == "snake_mj.control.paper:PaperController":
        return PaperController(scenario)
    cls = load_controller_class(scenario.controller)
    try:
        controller = cls(scenario)
    except Exception as exc:  # a user's class failing to build is bad input, not a crash
        raise ConfigError(f"controller = {scenario.controller!r}: construction failed ({exc})") from exc
    missing = [m for m in ("reset", "step") if not callable(getattr(controller, m, None))]
    if missing:
        raise ConfigError(f"controller = {scenario.controller!r}: lacks {', '.join(missing)}() "
                          "(see snake_mj.control.base.Controller)")
    return controller


class _Recorder:
    """Collects one sample per control step; arrays (T, R, ...) are stacked at the end.

    Appending references is the cheapest per-step record (the loop's hot path); it relies on
    plants and controllers returning fresh arrays each step, never mutating returned ones.
    """

    def __init__(self):
        self.rows: dict[str, list] = {}
        self.k = 0

    def add(self, state: ReducedState, out: ControlOutput, u_bar: np.ndarray,
            extra: dict[str, np.ndarray]) -> None:
        rows = self.rows
        if not rows:
            names = [f.name for f in fields(state)]
            names += ["u_bar", "phi_ref", "phi_dot_ref", "phi_ddot_ref", *out.signals, *extra]
            rows.update({name: [] for name in names})
            self._state_names = [f.name for f in fields(state)]
        for name in self._state_names:
            rows[name].append(getattr(state, name))
        cmd = out.command
        rows["u_bar"].append(u_bar)
        rows["phi_ref"].append(cmd.phi_ref)
        rows["phi_dot_ref"].append(cmd.phi_dot_ref)
        rows["phi_ddot_ref"].append(cmd.phi_ddot_ref)
        for name, v in out.signals.items():
            rows[name].append(v)
        for name, v in extra.items():
            rows[name].append(v)
        self.k += 1

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for name, rows in self.rows.items():
            a = np.array(rows)
            out[name] = a.astype(float) if a.dtype.kind in "iuf" else a
        return out


class Sample(NamedTuple):
    """One recorded control step, as :func:`simulate` hands it to its observers.

    Observers read it and must not change it: the arrays are the ones the record keeps."""

    k: int
    """Step index (the record's row)."""
    t: float
    """Time [s], ``k * dt``."""
    state: ReducedState
    output: ControlOutput
    u_bar: np.ndarray
    """(R, N-1) joint accelerations of the command at this sample."""
    extra: dict[str, np.ndarray]
    """Plant signals recorded with the sample: ``link_pose`` (R, N, 3) on MuJoCo."""


def simulate(scenario: Scenario, *, plant: Plant | str = "simplified",
             controller: Controller | None = None, duration: float | None = None,
             progress: Callable[[float, float], None] | None = None,
             observers: Iterable[Callable[[Sample], None]] = ()) -> RunRecord:
    """Run ``scenario`` in closed loop and return the record.

    Args:
      scenario: the resolved scenario.
      plant: a :class:`~snake_mj.plants.Plant` or its name.
      controller: defaults to the scenario's controller (the paper's).
      duration: overrides ``scenario.simulation.duration`` [s].
      progress: called as ``progress(t, wall_s)`` about every simulated second.
      observers: each called as ``observer(sample)`` with every :class:`Sample` as it is
        recorded, in order, from the loop itself (e.g.
        :class:`snake_mj.sinks.video.VideoStream`); keep them quick. An exception from one
        propagates (the plant is closed first); a KeyboardInterrupt ends the run as Ctrl-C
        does.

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
    observers = tuple(observers)
    rec = _Recorder()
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
            extra = {"link_pose": link_poses()} if link_poses else {}
            rec.add(state, out, u_bar, extra)
            if observers:
                sample = Sample(k, t, state, out, u_bar, extra)
                for observe in observers:
                    observe(sample)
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
    signals = rec.arrays()
    t = np.arange(rec.k) * dt
    if rec.k:
        signals.update(derive(scenario, signals))
    meta = {"wall_s": wall, "completed": failure is None, "failure": failure,
            "controller": f"{type(controller).__module__}:{type(controller).__qualname__}"}
    record = RunRecord(scenario, plant.name, t, signals, meta)
    if failure is not None:
        raise RunFailed(failure, record)
    return record
