"""Every setting matters: each numeric and choice field of the scenario, perturbed alone from
its default on a short run of the plant where it applies, changes the record.

A config value that is read but ignored (a hard-coded default, a typo in a dotted key) passes
every test that leaves it at its default; this one does not. The fields are enumerated from
the dataclasses, so a new field must get a perturbation here or an entry in NO_EFFECT that
says why it leaves a plant's record alone.
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.simulation.runner import RunFailed, simulate

from conftest import EXPERIMENTS

DURATION = {"simplified": 3.0, "mujoco": 0.5}
"""Short runs [s]: long enough for every law to act (the MuJoCo start-up peak is at 0.38 s)."""

PERTURB: dict[str, tuple[object, dict]] = {
    # field: (perturbed value, other settings it needs to act: a context, not a perturbation)
    "robot.n_links": (12, {}),
    "robot.c_t": (1.3, {}),
    # the controller's model (the plant keeps [robot]: tests/test_calibration.py checks that)
    "model.c_t": (1.3, {}),
    "model.c_n": (3.6, {}),
    "model.lambda1": (0.6, {}),
    "model.lambda2": (25.0, {}),
    "gait.phase_shift_deg": (45.0, {}),
    "guidance.reference_derivatives": ("model", {}),
    "guidance.vt_min": (0.15, {}),                 # above vt0 = 0.1: the guard acts at the start
    "filter.delta1_min": (0.03, {}),               # above δ1 ≈ 0.018: the guard acts
    "simulation.dt": (0.02, {}),
    "simulation.integrator": ("euler", {}),
    "simulation.substeps": (2, {}),
    # the seed of the run's generator: it acts through a random fault (tests/test_faults_effects.py)
    "simulation.seed": (1, {"faults": [{"kind": "noise", "field": "theta", "sigma": 0.01}]}),
    "formation.gamma": (0.5, {}),
    # the soft start's shape and origin act while it ramps (startup.ramp_time: 0 -> 0.1 s by the rule)
    "startup.ramp_shape": ("linear", {"startup.ramp_time": 1.0}),
    "startup.ramp_from": ("zero", {"startup.ramp_time": 1.0}),
    "mujoco.friction": ("coulomb", {}),
    "mujoco.actuation": ("servo", {}),
    "mujoco.timestep": (0.0005, {}),
    "mujoco.link_radius": (0.03, {"mujoco.friction": "coulomb"}),
    "mujoco.joint_map": ("linear", {}),            # its only choice: see NO_EFFECT
    "mujoco.joint_map_length": (0.2, {}),
    "mujoco.mu_t": (0.13, {"mujoco.friction": "coulomb"}),
    "mujoco.mu_n": (0.39, {"mujoco.friction": "coulomb"}),
    "mujoco.servo_kp": (3900.0, {"mujoco.actuation": "servo"}),
    "mujoco.servo_kd": (26.0, {"mujoco.actuation": "servo"}),
    "mujoco.torque_limit": (30.0, {"mujoco.actuation": "servo"}),
    "mujoco.servo_setpoint": ("reference", {"mujoco.actuation": "servo"}),
    # the divergence guard acts when crossed; torque_limit (servos only) must stay below it
    "mujoco.max_torque": (10.0, {"mujoco.torque_limit": 5.0}),
}

MUJOCO_ONLY = "MuJoCo plant setting"
NO_EFFECT: dict[tuple[str, str], str] = {
    **{("simplified", f"mujoco.{f.name}"): MUJOCO_ONLY for f in dataclasses.fields(cfg.MujocoConfig)},
    ("mujoco", "simulation.integrator"): "the simplified plant's integrator (MuJoCo's is its own)",
    ("mujoco", "simulation.substeps"): "the simplified plant's RK4 steps (MuJoCo's step is mujoco.timestep)",
    ("simplified", "mujoco.joint_map"): "one choice only ('linear')",
    ("mujoco", "mujoco.joint_map"): "one choice only ('linear')",
}
SHARED_ON_MUJOCO = ("robot.n_links", "robot.link_length", "robot.link_mass", "robot.c_t", "robot.c_n")
"""Non-MuJoCo fields that are also MuJoCo's physics (the model is built from them): perturbed on
MuJoCo too. Every other field reaches MuJoCo only through the controller, which the
simplified runs already exercise."""


def _fields():
    """Dotted names of every numeric and choice field (per-robot fields as robot 1's)."""
    hints = typing.get_type_hints(cfg.Scenario)
    out = []
    for section in dataclasses.fields(cfg.Scenario):
        sub = hints[section.name]
        if not dataclasses.is_dataclass(sub):
            continue  # name; controller (a user's class: tests/test_user_controller.py)
        for f in dataclasses.fields(sub):
            if f.name == "robots":
                out += [f"formation.robots.{g.name}" for g in dataclasses.fields(cfg.RobotInit)
                        if g.name != "id"]
            else:
                out.append(f"{section.name}.{f.name}")
    return out


FIELDS = _fields()


def _base(plant: str) -> cfg.Scenario:
    sc = cfg.load(EXPERIMENTS / "paper_formation.toml")
    return sc.replace(**{"simulation.duration": DURATION[plant]})


def _value(sc: cfg.Scenario, field: str):
    node = cfg.to_dict(sc)
    parts = field.split(".")
    if parts[:2] == ["formation", "robots"]:
        return node["formation"]["robots"][0][parts[2]]
    for p in parts:
        node = node[p]
    return node


def _changes(sc: cfg.Scenario, field: str, value) -> dict:
    if field.startswith("formation.robots."):
        robots = [cfg.to_dict(rb) for rb in sc.formation.robots]
        robots[0][field.rsplit(".", 1)[1]] = value
        return {"formation.robots": robots}
    return {field: value}


def _perturbed(field: str, default):
    if field in PERTURB:
        return PERTURB[field]
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        raise AssertionError(f"{field}: a choice field needs an entry in PERTURB")
    if isinstance(default, int):
        return default + 1, {}
    return (default * 1.3 if default else 0.1), {}


def _fingerprint(sc: cfg.Scenario, plant: str) -> dict[str, np.ndarray]:
    try:
        rec = simulate(sc, plant=plant)
    except RunFailed as exc:
        rec = exc.record
    return {"t": rec.t, **{k: np.asarray(v, dtype=float) for k, v in rec.signals.items()}}


def _differs(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return True
    return any(x.shape != y.shape or not np.array_equal(x, y, equal_nan=True)
               for x, y in ((a[k], b[k]) for k in a))


_cache: dict = {}


def _run(plant: str, changes: dict) -> dict:
    key = (plant, repr(sorted(changes.items(), key=str)))
    if key not in _cache:
        _cache[key] = _fingerprint(_base(plant).replace(**changes), plant)
    return _cache[key]


CASES = [("simplified", f) for f in FIELDS] + \
        [("mujoco", f) for f in FIELDS if f.startswith("mujoco.") or f in SHARED_ON_MUJOCO
         or ("mujoco", f) in NO_EFFECT]


def test_every_field_is_enumerated():
    assert len(FIELDS) >= 45
    assert {"gains.k_theta", "guidance.derivative_filter_omega", "filter.delta2_tau",
            "formation.robots.vt0", "mujoco.servo_setpoint", "simulation.substeps"} <= set(FIELDS)
    assert set(PERTURB) <= set(FIELDS)
    assert {f for _, f in NO_EFFECT} <= set(FIELDS)


@pytest.mark.parametrize("plant, field", CASES, ids=[f"{p}:{f}" for p, f in CASES])
def test_the_setting_changes_the_record(plant, field):
    base = _base(plant)
    value, context = _perturbed(field, _value(base, field))
    if (plant, field) in NO_EFFECT:
        # listed as having no effect: hold the list to it, so it cannot hide a live setting
        same = _run(plant, {**context, **_changes(base.replace(**context), field, value)})
        assert not _differs(_run(plant, context), same), f"{field} has an effect on {plant}: unlist it"
        return
    ref = _run(plant, context)
    now = _run(plant, {**context, **_changes(base.replace(**context), field, value)})
    assert _differs(ref, now), f"{field} = {value!r} left the {plant} record unchanged"
