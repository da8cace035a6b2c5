"""The closed loop: plant -> reduced state -> controller -> joint command -> plant.

This module owns the time loop and nothing else. It is the same for every plant and every
controller: each control period ``dt`` it reads the plant's reduced state, steps the
controller, records both and advances the plant by ``dt`` with the command held.

Failures: anything that goes wrong inside the loop (a divergence, an exception from the
controller, the plant or an observer, an interrupt) ends the run as a failed run whose record
holds every sample until then (:class:`RunFailed`); bad input found on the first step (a
controller that breaks its contract) is a :class:`~snake_mj.core.config.ConfigError`.
"""

from __future__ import annotations

import importlib
import math
import sys
import time as _time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import fields
from typing import NamedTuple

import numpy as np

from snake_mj.core.config import DEFAULT_CONTROLLER, ConfigError, Scenario
from snake_mj.core.fault_config import check_plant, describe_faults
from snake_mj.control.base import ControlOutput, Controller
from snake_mj.plants import Plant, make_plant
from snake_mj.plants.base import PlantDiverged
from snake_mj.simulation.derived import derive
from snake_mj.simulation.fault_runtime import FaultRuntime
from snake_mj.simulation.record import RunRecord
from snake_mj.core.interface import JointCommand, ReducedState


class RunFailed(RuntimeError):
    """The run stopped early (divergence or interruption). ``record`` holds what ran;
    ``interrupt`` is the KeyboardInterrupt (or :class:`Interrupted`) that stopped it, None for
    a failure: a caller that writes nothing of an unfinished run raises it again
    (``raise exc.interrupt``), so an interrupt is never taken for a failed model."""

    def __init__(self, message: str, record: RunRecord,
                 interrupt: KeyboardInterrupt | None = None):
        super().__init__(message)
        self.record = record
        self.interrupt = interrupt


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop: Ctrl-C, or a termination signal turned into this by the CLI
    (``str()`` names it)."""


def load_controller_class(path: str, search: Iterable[str] = ()) -> type:
    """Import a controller class from ``"package.module:Class"``, looking in the directories
    ``search`` (e.g. the scenario file's folder and the working directory) before sys.path."""
    mod_name, sep, cls_name = path.partition(":")
    if not sep or not mod_name or not cls_name:
        raise ConfigError(f"controller = {path!r}: expected 'package.module:Class'")
    extra = [str(d) for d in search if str(d) not in sys.path]
    sys.path[:0] = extra
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError(f"controller = {path!r}: cannot import {mod_name!r} ({exc}; looked in "
                          f"{', '.join(map(str, search)) or 'sys.path'} and sys.path)") from None
    except Exception as exc:  # noqa: BLE001 - a module that fails to import is bad input
        raise ConfigError(f"controller = {path!r}: importing {mod_name!r} failed "
                          f"({type(exc).__name__}: {exc})") from None
    finally:
        for d in extra:
            if d in sys.path:
                sys.path.remove(d)
    try:
        return getattr(module, cls_name)
    except AttributeError:
        raise ConfigError(f"controller = {path!r}: {mod_name!r} has no attribute {cls_name!r}") from None


def make_controller(scenario: Scenario, search: Iterable[str] = ()) -> Controller:
    """The scenario's controller (``scenario.controller``): the paper's (the default,
    :data:`~snake_mj.core.config.DEFAULT_CONTROLLER`) imported directly, any other imported
    from its string as :func:`load_controller_class` does."""
    if scenario.controller == DEFAULT_CONTROLLER:
        from snake_mj.control.paper import PaperController as cls
    else:
        cls = load_controller_class(scenario.controller, search)
    try:
        controller = cls(scenario)
    except Exception as exc:  # a user's class failing to build is bad input, not a crash
        raise ConfigError(f"controller = {scenario.controller!r}: construction failed "
                          f"({type(exc).__name__}: {exc})") from exc
    missing = [m for m in ("reset", "step") if not callable(getattr(controller, m, None))]
    if missing:
        raise ConfigError(f"controller = {scenario.controller!r}: lacks {', '.join(missing)}() "
                          "(see snake_mj.control.base.Controller)")
    return controller


class _Recorder:
    """Collects one sample per control step; arrays (T, R, ...) are stacked at the end.

    Appending references is the cheapest per-step record (the loop's hot path); it relies on
    plants and controllers returning fresh arrays each step, never mutating returned ones.
    ``k`` counts complete samples: it grows after the last append, and :meth:`arrays` keeps
    the first ``k`` rows of every list, so an interrupt anywhere inside :meth:`add` leaves a
    consistent record.
    """

    def __init__(self):
        self.rows: dict[str, list] = {}
        self.times: list[float] = []
        self.k = 0

    def add(self, t: float, state: ReducedState, out: ControlOutput, u_bar: np.ndarray,
            extra: dict[str, np.ndarray]) -> None:
        rows = self.rows
        self.times.append(t)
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

    def arrays(self) -> tuple[dict[str, np.ndarray], list[str]]:
        """(name -> stacked array, names of signals whose shape changed during the run: those
        cannot be stacked and are left out)."""
        out, ragged = {}, []
        for name, rows in self.rows.items():
            try:
                a = np.array(rows[:self.k])
            except ValueError:
                ragged.append(name)
                continue
            if a.dtype == object:
                ragged.append(name)
                continue
            out[name] = a.astype(float) if a.dtype.kind in "iuf" else a
        return out, ragged


def check_output(out, state: ReducedState, n_joints: int, controller: str) -> None:
    """The controller contract (snake_mj.control.base), checked on the first step: a
    ControlOutput whose command arrays are (R, N-1) and finite, gains finite numbers, and
    signals (R,) or (R, N-1). Raises ConfigError naming the controller, the field and the shape."""
    R = state.n_robots
    where = f"controller = {controller!r}: step()"
    if not isinstance(out, ControlOutput):
        raise ConfigError(f"{where} returned {type(out).__name__}, expected a "
                          "snake_mj.control.base.ControlOutput")
    cmd = out.command
    if not isinstance(cmd, JointCommand):
        raise ConfigError(f"{where}: command is {type(cmd).__name__}, expected a JointCommand")
    for name in ("phi_ref", "phi_dot_ref", "phi_ddot_ref", "phi_dddot_ref"):
        a = np.asarray(getattr(cmd, name))
        if a.shape != (R, n_joints):
            raise ConfigError(f"{where}: command.{name} has shape {a.shape}, expected "
                              f"(R, N-1) = ({R}, {n_joints})")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: command.{name} is not finite at t = 0")
    for name in ("k_p", "k_d"):
        v = getattr(cmd, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
            raise ConfigError(f"{where}: command.{name} = {v!r}, expected a finite number")
    if not isinstance(out.signals, dict):
        raise ConfigError(f"{where}: signals is {type(out.signals).__name__}, expected a dict")
    for name, v in out.signals.items():
        a = np.asarray(v)
        if a.shape not in ((R,), (R, n_joints)) or a.dtype.kind not in "biuf":
            raise ConfigError(f"{where}: signal {name!r} has shape {a.shape} and dtype {a.dtype}, "
                              f"expected numbers of shape (R,) = ({R},) or (R, N-1) = ({R}, {n_joints})")


def record_bytes(scenario: Scenario, n_samples: int, *, links: bool) -> int:
    """Estimated peak memory of a run's record [bytes]: about 45 small arrays per sample while
    the run goes, then the stacked arrays (measured on the triangle: 14-15 kB per sample).
    ``links``: the plant records link poses (MuJoCo)."""
    R, N = scenario.n_robots, scenario.robot.n_links
    floats = R * (10 * (N - 1) + 40 + (3 * N if links else 0))
    return n_samples * (45 * 250 + 2 * 8 * floats)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo [bytes] (None where there is none)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_record_size(scenario: Scenario, n_steps: int, *, links: bool) -> None:
    """Refuse (ConfigError) a run whose record would take more than half the available memory."""
    every = scenario.simulation.record_every
    n_samples = n_steps // every + 2
    need, have = record_bytes(scenario, n_samples, links=links), available_memory()
    if have is not None and need > 0.5 * have:
        fit = max(1, math.ceil(every * need / (0.25 * have)))
        raise ConfigError(
            f"simulation.duration = {scenario.simulation.duration:g} s: the record would take about "
            f"{need / 2**30:.1f} GiB ({n_samples} samples), more than half the memory available "
            f"({have / 2**30:.1f} GiB); record fewer samples, e.g. simulation.record_every = {fit}")


class Sample(NamedTuple):
    """One recorded control step, as :func:`simulate` hands it to its observers.

    Observers read it and must not change it: the arrays are the ones the record keeps."""

    k: int
    """The record's row (the control step's index when every step is recorded)."""
    t: float
    """Time [s] of the control step."""
    state: ReducedState
    output: ControlOutput
    u_bar: np.ndarray
    """(R, N-1) joint accelerations of the command at this sample."""
    extra: dict[str, np.ndarray]
    """Plant signals recorded with the sample: ``link_pose`` (R, N, 3) on MuJoCo."""


def simulate(scenario: Scenario, *, plant: Plant | str = "simplified",
             controller: Controller | None = None, duration: float | None = None,
             progress: Callable[[float, float], None] | None = None,
             observers: Iterable[Callable[[Sample], None]] = (),
             link_poses: bool = True) -> RunRecord:
    """Run ``scenario`` in closed loop and return the record.

    The scenario's ``[[faults]]`` act through a :class:`~snake_mj.simulation.fault_runtime.FaultRuntime`
    (docs/faults.md): the controller reads the measured state, the plant gets the command after
    drops and stops, the record keeps the true state plus ``fault_active`` and
    ``measured_<field>``. Without faults the loop is the fault-free one.

    Args:
      scenario: the resolved scenario.
      plant: a :class:`~snake_mj.plants.Plant` or its name.
      controller: defaults to the scenario's controller (the paper's).
      duration: overrides ``scenario.simulation.duration`` [s].
      progress: called as ``progress(t, wall_s)`` about every simulated second.
      observers: each called as ``observer(sample)`` with every :class:`Sample` as it is
        recorded, in order, from the loop itself (e.g.
        :class:`snake_mj.presentation.video.VideoStream`); keep them quick. An exception from one
        propagates (the plant is closed first); a KeyboardInterrupt ends the run as Ctrl-C
        does.
      link_poses: record the links' poses where the plant has links (MuJoCo; what videos and
        recordings draw). Off, the record has every other signal and the same metrics
        (sweeps turn it off: it is about a fifth of a MuJoCo run's time).

    Raises:
      RunFailed: the plant diverged, the controller produced non-finite values, the
        controller, the plant or an observer raised, or the run was interrupted
        (KeyboardInterrupt, :class:`Interrupted`); ``.record`` holds every sample until then,
        its ``meta["failure"]`` says what and when, ``meta["traceback"]`` has the traceback of
        an exception.
      ConfigError: the controller's first output breaks its contract (:func:`check_output`).
    """
    dt = scenario.simulation.dt
    duration = scenario.simulation.duration if duration is None else duration
    n_steps = int(round(duration / dt))
    check_record_size(scenario, n_steps, links=link_poses and (
        plant == "mujoco" if isinstance(plant, str) else hasattr(plant, "link_poses")))
    if scenario.faults:   # a fault with no meaning on the plant: before anything is built
        check_plant(scenario, plant if isinstance(plant, str) else plant.name)
    if isinstance(plant, str):
        plant = make_plant(scenario, plant)
    controller = controller if controller is not None else make_controller(scenario)
    faults = FaultRuntime(scenario, plant) if scenario.faults else None
    every = scenario.simulation.record_every
    observers = tuple(observers)
    rec = _Recorder()
    # plants with real links (MuJoCo) report their poses, (R, N, 3) = (x, y, angle)
    poses = getattr(plant, "link_poses", None) if link_poses else None
    name = f"{type(controller).__module__}:{type(controller).__qualname__}"
    failure = trace = interrupt = None
    where: tuple[float, str] | None = None   # (time [s], signal) of a failure
    wall0 = _time.perf_counter()
    next_report = 1.0
    t = 0.0
    try:
        state = plant.reset()
        seen = faults.measure(0.0, state) if faults is not None else state
        controller.reset(seen)
        for k in range(n_steps + 1):
            t = k * dt
            if faults is not None and k:
                seen = faults.measure(t, state)
            out = controller.step(t, seen if faults is not None else state)
            if k == 0:
                check_output(out, state, scenario.robot.n_links - 1, name)
            if faults is not None:   # what the plant gets: drops, stops; plant faults at edges
                out = ControlOutput(faults.command(t, out.command), out.signals)
            u_bar = out.command.accel(0.0, state.phi, state.v_phi)
            if not math.isfinite(float(u_bar.sum())):
                bad = state.is_finite()
                signal = f"reduced state {bad}" if bad else "controller joint command"
                raise PlantDiverged(t, signal, "non-finite value")
            if k % every == 0 or k == n_steps:
                extra = {"link_pose": poses()} if poses else {}
                if faults is not None:
                    extra.update(faults.extra(seen))
                row = rec.k
                rec.add(t, state, out, u_bar, extra)
                if observers:
                    sample = Sample(row, t, state, out, u_bar, extra)
                    for observe in observers:
                        observe(sample)
            if k == n_steps:
                break
            if faults is None:
                plant.step(out.command, dt)
            else:
                faults.advance(out.command, dt)
            state = plant.state()
            if progress is not None and t + dt >= next_report:
                progress(t + dt, _time.perf_counter() - wall0)
                next_report += 1.0
    except PlantDiverged as exc:
        failure, where = str(exc), (exc.time, exc.signal)
    except KeyboardInterrupt as exc:
        interrupt = exc
        failure, where = f"interrupted ({str(exc) or 'SIGINT'}) at t = {t:.3f} s", (t, "interrupted")
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - a failed run, with what ran
        failure = f"{type(exc).__name__} at t = {t:.3f} s: {exc}"
        where = (t, f"exception ({type(exc).__name__})")
        trace = traceback.format_exc()
    finally:
        plant.close()
    wall = _time.perf_counter() - wall0
    signals, ragged = rec.arrays()
    if ragged and failure is None:
        failure = (f"controller signals {', '.join(ragged)} changed shape during the run "
                   "(left out of the record)")
        where = (t, "controller signals")
    t = np.array(rec.times[:rec.k], dtype=float)
    if rec.k:
        signals.update(derive(scenario, signals))
    meta = {"wall_s": wall, "completed": failure is None, "failure": failure, "controller": name,
            "seed": scenario.simulation.seed}
    if scenario.faults:
        meta["faults"] = describe_faults(scenario.faults)
    if where is not None:
        meta["failure_time_s"], meta["failure_signal"] = float(where[0]), where[1]
    if trace is not None:
        meta["traceback"] = trace
    record = RunRecord(scenario, plant.name, t, signals, meta)
    if failure is not None:
        raise RunFailed(failure, record, interrupt)
    return record
