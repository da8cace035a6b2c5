"""A sweep row's name (task_key, run_identity) and its step-error columns, without running
a simulation: which fields of a task change its key and which do not, and the Richardson
estimate on numbers worked out by hand. (tests/test_sweep_engine.py checks the same through
whole sweeps; a key that leaves a field out shows there only as a shared run.)
"""

from __future__ import annotations

import math
import re

import pytest

from snake_mj.core import config as cfg
from snake_mj.studies.sweep.task import Task, run_identity, step_errors, task_key

from conftest import EXPERIMENTS


@pytest.fixture(scope="module")
def sc() -> cfg.Scenario:
    return cfg.load(EXPERIMENTS / "paper_single.toml")


def key(scenario: cfg.Scenario, plant: str = "mujoco", convergence: bool = False) -> str:
    return Task.make(0, plant, scenario, {}, convergence).key


def test_the_key_is_20_hex_digits_of_plant_scenario_and_convergence(sc):
    k = key(sc)
    assert re.fullmatch(r"[0-9a-f]{20}", k)
    assert k == task_key("mujoco", cfg.dumps_toml(run_identity(sc, "mujoco")), False)
    assert key(sc, "simplified") != k                              # the plant
    assert key(sc, "mujoco", True) != k                            # the convergence run
    assert key(sc.replace(**{"gait.amplitude": 0.05})) != k        # the scenario
    assert len({task_key(p, "x", c) for p in ("mujoco", "simplified") for c in (False, True)}) == 4


def test_the_name_of_a_point_is_not_part_of_its_run(sc):
    named = sc.replace(name="point-7")
    for plant in ("mujoco", "simplified"):
        assert key(named, plant) == key(sc, plant)
    assert run_identity(named, "mujoco").name == "scenario"


def test_mujoco_settings_name_only_mujoco_runs(sc):
    """The simplified plant (under snake_mj's own controller) never reads [mujoco]: points
    that differ only there share one simplified run, but not one MuJoCo run."""
    other = sc.replace(**{"mujoco.timestep": sc.mujoco.timestep / 2})
    assert key(other, "simplified") == key(sc, "simplified")
    assert key(other, "mujoco") != key(sc, "mujoco")
    assert run_identity(other, "mujoco").mujoco == other.mujoco
    assert run_identity(other, "simplified").mujoco == cfg.MujocoConfig()


def test_convergence_is_a_mujoco_run_only(sc):
    """--convergence halves the MuJoCo physics step; a simplified task ignores it (its key and
    its ``convergence`` are those of a plain run)."""
    t = Task.make(3, "simplified", sc, {"a": 1}, convergence=True)
    assert t.convergence is False and t.key == key(sc, "simplified", False)
    m = Task.make(3, "mujoco", sc, {"a": 1}, convergence=True)
    assert m.convergence is True and m.key == key(sc, "mujoco", True)
    assert m.values == (("a", 1),) and m.point == 3


def test_step_errors_are_the_richardson_estimate():
    """m(h) = 1.0, m(h/2) = 0.75: first order, m* = 2 m(h/2) - m(h) = 0.5, so the error at the
    sweep's step is m(h) - m* = 2 (m(h) - m(h/2)) = 0.5; m(h) = -0.2, m(h/2) = -0.3: +0.2. A
    metric missing or not finite at either step has no estimate (None)."""
    full = {"a": 1.0, "b": -0.2, "c": 2.0, "d": math.inf, "e": None}
    half = {"a": 0.75, "b": -0.3, "d": 1.0, "e": 1.0}
    assert step_errors(full, half) == {"step_error.a": pytest.approx(0.5, rel=1e-12),
                                       "step_error.b": pytest.approx(0.2, rel=1e-12),
                                       "step_error.c": None, "step_error.d": None,
                                       "step_error.e": None}
