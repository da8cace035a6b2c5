"""The fault runtime: what the scenario's ``[[faults]]`` do to the closed loop, period by period.

The runner (snake_mj.simulation.runner) builds one :class:`FaultRuntime` for a run with faults
(none without: the fault-free loop is unchanged) and calls it three times per control period:

* :meth:`FaultRuntime.measure` turns the plant's true reduced state into the one the
  controller reads (delay, then noise, bias, quantise, in list order);
* :meth:`FaultRuntime.command` turns the controller's command into the one the plant gets
  (dropped updates hold the last command, a stopped robot's gait is frozen) and, at window
  edges, calls the plant's fault methods (the :class:`~snake_mj.plants.base.FaultablePlant`
  protocol: lock_joints, set_actuator_faults, set_ground_patches, set_push);
* :meth:`FaultRuntime.advance` steps the plant, split at the jitter δ where there is one.

Every random draw comes from one ``numpy.random.default_rng(simulation.seed)``, in list order
each period, and only while a random fault is active. A held command keeps running its own
reference: its third-order Taylor extension (JointCommand) evaluated at its age. A command
the runtime holds, mixes or freezes keeps its type (``dataclasses.replace``), so a
JointCommand subclass keeps running its own law (:func:`~snake_mj.core.interface.evaluated_literally`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import fields, replace

import numpy as np

from snake_mj.core.config import ConfigError, Scenario
from snake_mj.core.fault_config import ACTUATOR, JOINT_FIELDS, MEASUREMENT, check_plant, ground_patch
from snake_mj.core.interface import JointCommand, ReducedState
from snake_mj.plants.base import FaultablePlant

_STATE = tuple(f.name for f in fields(ReducedState))
PLANT_SIDE = ("lock", "ground", "push") + ACTUATOR
"""The fault kinds the plant carries out (through :class:`FaultablePlant`)."""
_EPS = 1e-9


def shifted(cmd: JointCommand, tau: float) -> JointCommand:
    """``cmd`` continued ``tau`` [s] into its period: its reference and derivatives there
    (same type and other fields: a subclass keeps its law)."""
    if tau == 0.0:
        return cmd
    ref, ref_dot, ref_ddot = cmd.reference(tau)
    return replace(cmd, phi_ref=ref, phi_dot_ref=ref_dot, phi_ddot_ref=ref_ddot)


def _rows(mask: np.ndarray, a: JointCommand, b: JointCommand) -> JointCommand:
    """Rows (robots) of ``a``'s reference where ``mask``, of ``b``'s elsewhere; otherwise ``b``
    (its type, gains and other fields)."""
    m = mask[:, None]
    return replace(b, phi_ref=np.where(m, a.phi_ref, b.phi_ref),
                   phi_dot_ref=np.where(m, a.phi_dot_ref, b.phi_dot_ref),
                   phi_ddot_ref=np.where(m, a.phi_ddot_ref, b.phi_ddot_ref),
                   phi_dddot_ref=np.where(m, a.phi_dddot_ref, b.phi_dddot_ref))


class FaultRuntime:
    """The faults of ``scenario`` on ``plant`` (a Plant): measurement, timing, formation and
    plant-side faults, one control period ``dt`` at a time."""

    def __init__(self, scenario: Scenario, plant):
        check_plant(scenario, plant.name)
        plant_side = [(i, f) for i, f in enumerate(scenario.faults) if f.kind in PLANT_SIDE]
        if plant_side and not isinstance(plant, FaultablePlant):
            i, f = plant_side[0]
            raise ConfigError(f"{f.label(i)}: the {plant.name} plant ({type(plant).__name__}) "
                              "does not implement the plant-side fault API "
                              "(snake_mj.plants.base.FaultablePlant, docs/faults.md)")
        self.sc, self.plant, self.faults = scenario, plant, scenario.faults
        self.dt = scenario.simulation.dt
        self.R, self.K = scenario.n_robots, scenario.robot.n_links - 1
        self.rng = np.random.default_rng(scenario.simulation.seed)
        self.step_h = scenario.mujoco.timestep if plant.name == "mujoco" else 0.0
        kinds = {f.kind for f in self.faults}
        depth = max((f.periods for f in self.faults if f.kind == "delay"), default=0)
        self._hist: deque | None = deque(maxlen=depth + 1) if depth else None
        touched = {f.field for f in self.faults if f.kind in MEASUREMENT}
        self.measured = _STATE if "delay" in kinds else tuple(n for n in _STATE if n in touched)
        """The state fields recorded as ``measured_<field>`` (what the controller read)."""
        self._timing = bool(kinds & {"drop", "jitter", "stop"})
        self._plant_side = bool(plant_side)
        self._patches = [(i, ground_patch(f, scenario, plant.name))
                         for i, f in enumerate(self.faults) if f.kind == "ground"]
        self.active = np.zeros(len(self.faults), dtype=bool)
        self._prev: JointCommand | None = None
        self._held: JointCommand | None = None
        self._age = 0.0
        self._delta = 0.0
        self._frozen: dict[int, np.ndarray] = {}
        self._applied: dict[str, object] = {}

    # -- which faults act -----------------------------------------------------------------------

    def _update_active(self, t: float) -> None:
        self.active = np.array([f.active(t, self.dt) for f in self.faults], dtype=bool)

    def _robots(self, f) -> slice | int:
        return slice(None) if f.robot == 0 else f.robot - 1

    def _index(self, f, name: str):
        r = self._robots(f)
        if name in JOINT_FIELDS:
            return (r, slice(None) if f.joint == 0 else f.joint - 1)
        return (r,)

    # -- per period -----------------------------------------------------------------------------

    def measure(self, t: float, state: ReducedState) -> ReducedState:
        """The state the controller reads at time ``t`` [s] (``state``: the plant's; not changed)."""
        self._update_active(t)
        if self._hist is not None:
            self._hist.append(state)
        out: dict[str, np.ndarray] = {}

        def writable(name: str) -> np.ndarray:
            if name not in out:
                out[name] = np.array(getattr(state, name), dtype=float)
            return out[name]

        for i, f in enumerate(self.faults):
            if not self.active[i]:
                continue
            if f.kind == "delay" and f.periods:
                old = self._hist[max(0, len(self._hist) - 1 - f.periods)]
                r = self._robots(f)
                for name in _STATE:
                    writable(name)[r] = getattr(old, name)[r]
            elif f.kind in MEASUREMENT:
                a, idx = writable(f.field), self._index(f, f.field)
                if f.kind == "noise":
                    a[idx] = a[idx] + f.sigma * self.rng.standard_normal(np.shape(a[idx]))
                elif f.kind == "bias":
                    a[idx] = a[idx] + f.value
                else:
                    a[idx] = f.step * np.round(a[idx] / f.step)
        if not out:
            return state
        return ReducedState(**{n: out.get(n, getattr(state, n)) for n in _STATE})

    def command(self, t: float, cmd: JointCommand) -> JointCommand:
        """The command the plant gets this period for the controller's ``cmd``; applies the
        plant-side faults that change at ``t``. Call after :meth:`measure` of the same period."""
        if self._plant_side:
            self._plant_faults()
        self._delta = 0.0
        if not self._timing:
            return cmd
        applied = cmd
        prev = self._prev
        held = shifted(prev, self._age) if prev is not None else None
        for i, f in enumerate(self.faults):
            if not self.active[i]:
                continue
            if f.kind == "drop" and held is not None:
                lost = np.zeros(self.R, dtype=bool)
                sel = np.arange(self.R)[self._robots(f)]
                lost[sel] = self.rng.random(np.size(sel)) < f.probability
                if lost.any():
                    applied = _rows(lost, held, applied)
            elif f.kind == "jitter" and held is not None:
                d = f.max_s * self.rng.random()
                if self.step_h:   # MuJoCo: whole physics steps
                    d = math.floor(d / self.step_h + _EPS) * self.step_h
                self._delta = d
        stops = {f.robot - 1 for i, f in enumerate(self.faults) if f.kind == "stop" and self.active[i]}
        for r in list(self._frozen):
            if r not in stops:
                del self._frozen[r]
        if stops:
            mask = np.zeros(self.R, dtype=bool)
            for r in stops:
                self._frozen.setdefault(r, np.array(applied.phi_ref[r], dtype=float))
                mask[r] = True
            ref = np.array(applied.phi_ref, dtype=float)
            for r in stops:
                ref[r] = self._frozen[r]
            zero = np.zeros_like(ref)
            frozen = replace(applied, phi_ref=ref, phi_dot_ref=zero, phi_ddot_ref=zero,
                             phi_dddot_ref=zero)
            applied = _rows(mask, frozen, applied)
        self._held = held
        return applied

    def advance(self, command: JointCommand, dt: float) -> None:
        """Step the plant over one period ``dt`` with ``command`` (from :meth:`command`): with a
        jitter δ, first δ with the previous command continued, then dt - δ with this one."""
        d = self._delta
        if d > 0.0 and self._held is not None and d < dt:
            self.plant.step(self._held, d)
            self.plant.step(command, dt - d)
        else:
            d = 0.0
            self.plant.step(command, dt)
        if self._timing:
            self._prev, self._age = command, dt - d

    # -- plant-side faults ----------------------------------------------------------------------

    def _plant_faults(self) -> None:
        R, K, act = self.R, self.K, self.active
        gain, limit = np.ones((R, K)), np.full((R, K), np.inf)
        limp, locked = np.zeros((R, K), dtype=bool), np.zeros((R, K), dtype=bool)
        force, link = np.zeros((R, 2)), np.full(R, (K + 2) // 2 - 1, dtype=np.int64)
        for i, f in enumerate(self.faults):
            if not act[i] or f.kind not in PLANT_SIDE:
                continue
            idx = self._index(f, "phi")
            if f.kind == "lock":
                locked[idx] = True
            elif f.kind == "limp":
                limp[idx] = True
            elif f.kind == "torque_limit":
                limit[idx] = np.minimum(limit[idx], f.limit_nm)
            elif f.kind == "gain_loss":
                gain[idx] = gain[idx] * f.gain
            elif f.kind == "push":
                r = self._robots(f)
                if f.impulse:
                    force[r] += np.array([f.impulse_x_ns, f.impulse_y_ns]) / self.dt
                else:
                    force[r] += np.array([f.force_x_n, f.force_y_n])
                if f.link:
                    link[r] = f.link - 1
        kinds = {f.kind for f in self.faults}
        if kinds & set(ACTUATOR):
            self._call("actuators", (gain, limit, limp), lambda: self.plant.set_actuator_faults(
                gain=gain, limit=limit, limp=limp))
        if "lock" in kinds:
            self._call("lock", (locked,), lambda: self.plant.lock_joints(locked))
        if "push" in kinds:
            self._call("push", (force, link), lambda: self.plant.set_push(force, link))
        if self._patches:
            on = tuple(i for i, _ in self._patches if act[i])
            patches = [p for i, p in self._patches if act[i]]
            self._call("ground", (np.array(on),), lambda: self.plant.set_ground_patches(patches))

    def _call(self, key: str, value: tuple[np.ndarray, ...], apply) -> None:
        """``apply()`` when ``value`` differs from the last applied one (healthy at the start)."""
        last = self._applied.get(key)
        if last is None:
            healthy = self._healthy(key)
            last = healthy
        if len(last) == len(value) and all(np.array_equal(a, b) for a, b in zip(last, value)):
            return
        apply()
        self._applied[key] = tuple(np.copy(v) for v in value)

    def _healthy(self, key: str) -> tuple[np.ndarray, ...]:
        R, K = self.R, self.K
        if key == "actuators":
            return (np.ones((R, K)), np.full((R, K), np.inf), np.zeros((R, K), dtype=bool))
        if key == "lock":
            return (np.zeros((R, K), dtype=bool),)
        if key == "push":
            return (np.zeros((R, 2)), np.full(R, (K + 2) // 2 - 1, dtype=np.int64))
        return (np.array(()),)

    # -- the record -----------------------------------------------------------------------------

    def extra(self, seen: ReducedState) -> dict[str, np.ndarray]:
        """What the record keeps this sample: ``fault_active`` (F,) and ``measured_<field>``."""
        out = {"fault_active": self.active.copy()}
        for name in self.measured:
            out[f"measured_{name}"] = getattr(seen, name)
        if self._patches:
            out["ground_patch"] = np.asarray(self.plant.ground_patch_of())
        return out
