"""Sweep files (snake_mj.studies.sweep.spec): grid, random and lhs designs, coupled, zipped and
per-robot axes, the base scenario with ``duration`` and ``[set]``, and one ConfigError naming
the field (or the point) and what is allowed for every bad input. Nothing is simulated."""

from __future__ import annotations

import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.core.params import ConfigError
from snake_mj.studies.sweep import spec as S

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "experiments" / "paper_formation.toml"


def sweep(axes, *, scenario=None, **top) -> S.SweepSpec:
    """A sweep from Python tables: the triangle (or ``scenario``) and ``axes``."""
    data = {"scenario": str(FORMATION) if scenario is None else scenario, "axis": axes, **top}
    return S.from_dict(data)


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def error(fn, *args, **kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def column(pts, key):
    return [p.values[key] for p in pts]


# --------------------------------------------------------------------------------------------
# Grid designs
# --------------------------------------------------------------------------------------------


def test_grid_crosses_axes_first_axis_slowest():
    sp = sweep([{"key": "robot.c_t", "values": [1.0, 2.0]},
                {"key": "gait.amplitude", "values": [0.03, 0.04, 0.05]}],
               set={"robot.c_n": 9.0})
    pts = S.points(sp)
    assert S.count(sp) == len(pts) == 6
    assert [p.index for p in pts] == list(range(6))
    assert [(p.values["robot.c_t"], p.values["gait.amplitude"]) for p in pts] == [
        (1.0, 0.03), (1.0, 0.04), (1.0, 0.05), (2.0, 0.03), (2.0, 0.04), (2.0, 0.05)]
    for p in pts:                                  # the scenario holds what the point says
        assert p.scenario.robot.c_t == p.values["robot.c_t"]
        assert p.scenario.gait.amplitude == p.values["gait.amplitude"]
        assert list(p.values) == ["robot.c_t", "gait.amplitude"]   # axis order, as in the table
    assert pts[4].describe() == "robot.c_t=2, gait.amplitude=0.04"


def test_grid_leaves_the_rest_of_the_base_alone():
    sp = sweep([{"key": "gains.k_p", "values": [10.0, 30.0]}])
    for p in S.points(sp):
        assert p.scenario.replace(**{"gains.k_p": sp.base.gains.k_p}) == sp.base


@pytest.mark.parametrize("rng, expected", [
    ({"start": 0.5, "stop": 1.5, "num": 3}, [0.5, 1.0, 1.5]),
    ({"start": 2, "stop": 1, "num": 5}, [2.0, 1.75, 1.5, 1.25, 1.0]),
    ({"start": 0.7, "stop": 9.0, "num": 1}, [0.7]),
    ({"start": 0.1, "stop": 0.3, "step": 0.1}, [0.1, 0.2, 0.3]),        # inclusive stop, exactly
    ({"start": 0.0, "stop": 1.0, "step": 0.3}, [0.0, 0.3, 0.6, 0.9]),   # stop not on a step
    ({"start": 1.0, "stop": 0.0, "step": -0.5}, [1.0, 0.5, 0.0]),
    ({"start": 3.0, "stop": 3.0, "step": 1.0}, [3.0]),
])
def test_range_values(rng, expected):
    (axis,) = sweep([{"key": "gains.k_p", "range": rng}]).axes
    assert list(axis.values) == expected
    assert all(type(v) is float for v in axis.values)


def test_integer_step_range_stays_integer():
    (axis,) = sweep([{"key": "robot.n_links", "range": {"start": 4, "stop": 12, "step": 4}}]).axes
    assert list(axis.values) == [4, 8, 12] and all(type(v) is int for v in axis.values)
    (axis,) = sweep([{"key": "robot.n_links", "range": {"start": 12, "stop": 3, "step": -3}}]).axes
    assert list(axis.values) == [12, 9, 6, 3] and all(type(v) is int for v in axis.values)
    # one float among start, stop, step makes floats
    (axis,) = sweep([{"key": "gains.k_p", "range": {"start": 4, "stop": 8.0, "step": 2}}]).axes
    assert list(axis.values) == [4.0, 6.0, 8.0] and all(type(v) is float for v in axis.values)


def test_integer_fields_are_rounded_on_the_scenario_and_in_the_values():
    sp = sweep([{"key": "robot.n_links", "values": [4.4, 7.6, 9]},
                {"key": "simulation.substeps", "range": {"start": 1, "stop": 3, "num": 2}}])
    pts = S.points(sp)
    assert column(pts, "robot.n_links") == [4, 4, 8, 8, 9, 9]
    assert column(pts, "simulation.substeps") == [1, 3] * 3     # num ranges are floats, rounded
    for p in pts:
        assert type(p.values["robot.n_links"]) is int and type(p.scenario.robot.n_links) is int
        assert p.scenario.robot.n_links == p.values["robot.n_links"]
        assert p.scenario.simulation.substeps == p.values["simulation.substeps"]


def test_zipped_group_moves_together_and_crosses_the_rest():
    sp = sweep([{"key": "robot.c_t", "values": [1.0, 2.0, 3.0], "group": "friction"},
                {"key": "gait.amplitude", "values": [0.03, 0.05]},
                {"key": "robot.c_n", "values": [4.0, 6.0, 9.0], "group": "friction"}])
    pts = S.points(sp)
    assert S.count(sp) == len(pts) == 6
    pairs = [(p.values["robot.c_t"], p.values["robot.c_n"], p.values["gait.amplitude"]) for p in pts]
    assert pairs == [(1.0, 4.0, 0.03), (1.0, 4.0, 0.05), (2.0, 6.0, 0.03), (2.0, 6.0, 0.05),
                     (3.0, 9.0, 0.03), (3.0, 9.0, 0.05)]
    assert list(pts[0].values) == ["robot.c_t", "gait.amplitude", "robot.c_n"]


def test_zipped_group_of_unequal_lengths_is_an_error_naming_the_group():
    msg = error(sweep, [{"key": "robot.c_t", "values": [1.0, 2.0, 3.0], "group": "fric"},
                        {"key": "robot.c_n", "values": [4.0, 6.0], "group": "fric"}])
    assert "group 'fric'" in msg and "3 and 2 values" in msg and "must be equal" in msg


def test_scale_of_couples_to_the_points_value_and_the_table_holds_the_factor():
    sp = sweep([{"key": "robot.c_n", "values": [1.5, 3.0], "scale_of": "robot.c_t"},
                {"key": "robot.c_t", "values": [0.5, 2.0]}])     # coupled axis listed first
    pts = S.points(sp)
    got = [(p.values["robot.c_n"], p.values["robot.c_t"], p.scenario.robot.c_n) for p in pts]
    assert got == [(1.5, 0.5, 0.75), (1.5, 2.0, 3.0), (3.0, 0.5, 1.5), (3.0, 2.0, 6.0)]
    assert sp.axes[0].label == "robot.c_n / robot.c_t" and sp.axes[0].column == "axis.robot.c_n"
    assert sp.axes[1].label == "robot.c_t"


def test_scale_of_a_base_value_and_of_itself():
    sp = sweep([{"key": "robot.c_n", "values": [2.0, 4.0], "scale_of": "robot.c_t"}],
               set={"robot": {"c_t": 1.5, "c_n": 100.0}})
    assert [p.scenario.robot.c_n for p in S.points(sp)] == [3.0, 6.0]
    sp = sweep([{"key": "gains.k_p", "values": [0.5, 2.0], "scale_of": "gains.k_p"}])
    assert [p.scenario.gains.k_p for p in S.points(sp)] == [10.0, 40.0]   # base k_p = 20


def test_scale_of_an_integer_field_is_rounded():
    sp = sweep([{"key": "simulation.record_every", "values": [0.26, 1.0], "scale_of": "robot.n_links"}])
    pts = S.points(sp)
    assert [p.scenario.simulation.record_every for p in pts] == [3, 10]   # 0.26 * 10 = 2.6 -> 3
    assert column(pts, "simulation.record_every") == [0.26, 1.0]


def test_one_robots_key_changes_only_that_robot():
    sp = sweep([{"key": "formation.robots[2].theta0_deg", "values": [-30.0, 45.0]}])
    for p, v in zip(S.points(sp), (-30.0, 45.0)):
        robots = p.scenario.formation.robots
        assert [r.theta0_deg for r in robots] == [0.0, v, 0.0]
        assert robots[0] == sp.base.formation.robots[0] and robots[2] == sp.base.formation.robots[2]
        assert p.values == {"formation.robots[2].theta0_deg": v}


def test_every_robots_key_changes_all_robots():
    sp = sweep([{"key": "formation.robots[*].x0", "values": [-1.0, 2.5]}])
    for p, v in zip(S.points(sp), (-1.0, 2.5)):
        assert [r.x0 for r in p.scenario.formation.robots] == [v, v, v]
        assert [r.y_path for r in p.scenario.formation.robots] == [1.0, 0.0, -1.0]


def test_every_robots_scale_of_reads_each_robots_own_value():
    sp = sweep([{"key": "formation.robots[*].x0", "values": [2.0], "scale_of": "formation.robots[*].y_path"},
                {"key": "formation.robots[3].y0", "values": [0.5], "scale_of": "formation.robots[*].y_path"}])
    (p,) = S.points(sp)
    assert [r.x0 for r in p.scenario.formation.robots] == [2.0, 0.0, -2.0]
    assert [r.y0 for r in p.scenario.formation.robots] == [0.0, 0.0, -0.5]


@pytest.mark.parametrize("key", ["formation.robots[4].x0", "formation.robots[0].x0"])
def test_robot_id_out_of_range_is_an_error_at_load(key):
    msg = error(sweep, [{"key": key, "values": [1.0]}])
    assert msg.startswith(f"sweep.axis[0] ({key})") and "allowed range is [1, 3]" in msg
    msg = error(sweep, [{"key": "robot.c_n", "values": [2.0], "scale_of": key}])
    assert "allowed range is [1, 3]" in msg
    msg = error(sweep, [{"key": "robot.c_t", "values": [1.0]}], set={key: 1.0})
    assert key in msg and "allowed range is [1, 3]" in msg


SET_TOML = """
duration = 12.5
[set]
robot.n_links = 8                    # dotted key
"gains.k_p" = 25.0                   # quoted dotted key
"formation.robots[3].vt0" = 0.2      # one robot
[set.mujoco]                         # nested table
friction = "coulomb"
[set.formation]
"robots[*].y0" = 0.25
[[axis]]
key = "gait.amplitude"
values = [0.03, 0.05]
"""


def test_duration_and_set_apply_to_every_point(tmp_path):
    shutil.copy(FORMATION, tmp_path / "tri.toml")
    sp = S.load_sweep(write(tmp_path / "amp.toml", 'scenario = "tri.toml"\n' + SET_TOML))
    pts = S.points(sp)
    assert len(pts) == 2
    for sc in [sp.base] + [p.scenario for p in pts]:
        assert sc.simulation.duration == 12.5
        assert sc.robot.n_links == 8 and sc.gains.k_p == 25.0 and sc.mujoco.friction == "coulomb"
        assert [r.vt0 for r in sc.formation.robots] == [0.1, 0.1, 0.2]
        assert [r.y0 for r in sc.formation.robots] == [0.25, 0.25, 0.25]
        assert sc.name == "amp"                                  # the sweep's name (file stem)
    assert [p.scenario.gait.amplitude for p in pts] == [0.03, 0.05]
    assert sp.source == tmp_path / "amp.toml" and sp.name == "amp"


def test_duration_wins_over_set_and_name_key_names_the_sweep():
    sp = sweep([{"key": "gains.k_p", "values": [1.0]}], duration=5.0,
               set={"simulation": {"duration": 7.0}}, name="mine")
    assert sp.base.simulation.duration == 5.0
    assert sp.name == sp.base.name == S.points(sp)[0].scenario.name == "mine"


def test_base_scenario_path_is_relative_to_the_sweep_file(tmp_path, monkeypatch):
    write(tmp_path / "scen" / "one.toml", "[robot]\nn_links = 6\n")
    path = write(tmp_path / "sweeps" / "s.toml",
                 'scenario = "../scen/one.toml"\n[[axis]]\nkey = "robot.c_t"\nvalues = [1.0]\n')
    monkeypatch.chdir(tmp_path / "scen")          # not the working directory
    assert S.load_sweep(path).base.robot.n_links == 6
    absolute = write(tmp_path / "abs.toml", f'scenario = "{tmp_path / "scen" / "one.toml"}"\n'
                     '[[axis]]\nkey = "robot.c_t"\nvalues = [1.0]\n')
    assert S.load_sweep(absolute).base.robot.n_links == 6
    missing = write(tmp_path / "m.toml", 'scenario = "nope.toml"\n[[axis]]\nkey = "robot.c_t"\nvalues = [1.0]\n')
    msg = error(S.load_sweep, missing)
    assert "nope.toml" in msg and "not found" in msg


def test_a_base_scenario_that_is_not_a_scenario_names_its_file(tmp_path):
    axis = '[[axis]]\nkey = "robot.c_t"\nvalues = [1.0]\n'
    write(tmp_path / "inner.toml", f'scenario = "{FORMATION}"\n' + axis)
    msg = error(S.load_sweep, write(tmp_path / "outer.toml", 'scenario = "inner.toml"\n' + axis))
    assert "sweep.scenario = 'inner.toml'" in msg and str(tmp_path / "inner.toml") in msg
    assert "is a sweep file" in msg, msg
    write(tmp_path / "bad.toml", "[robot]\nn_links = 1\n")   # a scenario with a bad value
    msg = error(S.load_sweep, write(tmp_path / "o2.toml", 'scenario = "bad.toml"\n' + axis))
    assert str(tmp_path / "bad.toml") in msg and "robot.n_links = 1" in msg, msg


def test_base_scenario_inline_table_and_default(tmp_path):
    path = write(tmp_path / "inline.toml", """
[scenario.robot]
n_links = 7
[[scenario.formation.robots]]
id = 1
y_path = 2.0
[[scenario.formation.robots]]
id = 2
y_path = -2.0
[[axis]]
key = "formation.robots[2].x0"
values = [1.0]
""")
    sp = S.load_sweep(path)
    assert sp.base.robot.n_links == 7 and sp.base.n_robots == 2
    assert [r.x0 for r in S.points(sp)[0].scenario.formation.robots] == [0.0, 1.0]
    bad = write(tmp_path / "bad.toml", "[scenario.robot]\nn_links = 1\n[[axis]]\nkey = \"robot.c_t\"\nvalues = [1.0]\n")
    msg = error(S.load_sweep, bad)
    assert msg.startswith("sweep.scenario: robot.n_links = 1") and "[2, 1000]" in msg
    sp = S.from_dict({"axis": [{"key": "robot.c_t", "values": [1.0]}]})     # no scenario
    assert sp.base == cfg.Scenario(name="sweep") and sp.plants == ("simplified", "mujoco")


def test_plants():
    assert sweep([{"key": "robot.c_t", "values": [1.0]}], plants="mujoco").plants == ("mujoco",)
    assert sweep([{"key": "robot.c_t", "values": [1.0]}], plants=["mujoco", "simplified"]).plants == (
        "mujoco", "simplified")


# --------------------------------------------------------------------------------------------
# Random and Latin-hypercube designs
# --------------------------------------------------------------------------------------------

RANDOM_AXES = [{"key": "robot.c_t", "low": 0.5, "high": 1.5},
               {"key": "mujoco.timestep", "low": 1e-4, "high": 1e-2, "log": True},
               {"key": "mujoco.friction", "values": ["viscous", "coulomb"]}]


@pytest.mark.parametrize("kind", ["random", "lhs"])
def test_same_seed_same_points_other_seed_other_points(kind):
    def values(seed):
        return S.design_values(sweep(RANDOM_AXES, design={"kind": kind, "size": 20, "seed": seed}))
    a, b, c = values(7), values(7), values(8)
    assert len(a) == 20 and a == b
    assert [r["robot.c_t"] for r in a] != [r["robot.c_t"] for r in c]
    assert [r["mujoco.timestep"] for r in a] != [r["mujoco.timestep"] for r in c]


@pytest.mark.parametrize("n", [1, 7, 50])
def test_lhs_has_one_point_per_stratum_on_every_axis(n):
    sp = sweep([{"key": "robot.c_t", "low": 0.5, "high": 1.5},
                {"key": "gains.k_p", "low": 1.0, "high": 1000.0, "log": True},
                {"key": "gait.amplitude", "low": 0.0, "high": 0.06}],
               design={"kind": "lhs", "size": n, "seed": 3})
    rows = S.design_values(sp)
    q = {"robot.c_t": [(r["robot.c_t"] - 0.5) / 1.0 for r in rows],
         "gains.k_p": [math.log(r["gains.k_p"]) / math.log(1000.0) for r in rows],
         "gait.amplitude": [r["gait.amplitude"] / 0.06 for r in rows]}
    for key, quantiles in q.items():
        strata = sorted(int(math.floor(u * n)) for u in quantiles)
        assert strata == list(range(n)), key
    # and the axes are not in lock-step: the strata are permuted independently
    if n == 50:
        order = [np.argsort(v) for v in q.values()]
        assert not np.array_equal(order[0], order[1]) and not np.array_equal(order[0], order[2])


def test_lhs_categorical_axis_is_balanced_and_integer_axis_rounded():
    sp = sweep([{"key": "mujoco.friction", "values": ["viscous", "coulomb", "viscous"]},
                {"key": "guidance.reference_derivatives", "values": ["model", "filter"]},
                {"key": "robot.n_links", "low": 3.5, "high": 12.5}],
               design={"kind": "lhs", "size": 30, "seed": 1})
    pts = S.points(sp)
    fr = column(pts, "mujoco.friction")
    assert fr.count("coulomb") == 10 and fr.count("viscous") == 20     # 10 per listed value
    assert column(pts, "guidance.reference_derivatives").count("model") == 15
    n_links = column(pts, "robot.n_links")
    assert all(type(v) is int for v in n_links) and set(n_links) == set(range(4, 13))
    assert [p.scenario.robot.n_links for p in pts] == n_links


def test_log_axis_stays_in_bounds_and_is_log_uniform():
    sp = sweep([{"key": "mujoco.timestep", "low": 1e-4, "high": 1e-2, "log": True},
                {"key": "robot.link_mass", "low": 1e-4, "high": 1e-2}],
               design={"kind": "random", "size": 4000, "seed": 11})
    rows = S.design_values(sp)
    log_v = np.array([r["mujoco.timestep"] for r in rows])
    lin_v = np.array([r["robot.link_mass"] for r in rows])
    assert log_v.min() >= 1e-4 and log_v.max() <= 1e-2
    assert lin_v.min() >= 1e-4 and lin_v.max() <= 1e-2
    # each decade holds half the draws on the log axis; on the linear one, about 1/11 the lower
    assert np.mean(log_v < 1e-3) == pytest.approx(0.5, abs=0.03)
    assert np.mean(lin_v < 1e-3) == pytest.approx(0.9e-3 / 9.9e-3, abs=0.02)
    quartiles = np.quantile(np.log10(log_v), [0.25, 0.5, 0.75])
    assert quartiles == pytest.approx([-3.5, -3.0, -2.5], abs=0.06)


def test_random_categorical_axis_draws_every_value_evenly():
    axes = [{"key": "simulation.integrator", "values": ["rk4", "euler"]},
            {"key": "robot.n_links", "values": [4, 6, 8, 10]}]
    rows = S.design_values(sweep(axes, design={"kind": "random", "size": 800, "seed": 5}))
    ints = [r["simulation.integrator"] for r in rows]
    assert set(ints) == {"rk4", "euler"} and ints.count("rk4") == pytest.approx(400, abs=60)
    links = [r["robot.n_links"] for r in rows]
    assert all(links.count(k) == pytest.approx(200, abs=50) for k in (4, 6, 8, 10))
    pts = S.points(sweep(axes, design={"kind": "random", "size": 20, "seed": 5}))
    assert [p.values for p in pts] == rows[:20]
    assert all(p.scenario.simulation.integrator == p.values["simulation.integrator"] for p in pts)
    assert all(p.scenario.robot.n_links == p.values["robot.n_links"] for p in pts)


@pytest.mark.parametrize("kind", ["random", "lhs"])
def test_adding_an_axis_keeps_the_other_axes_draws(kind):
    design = {"kind": kind, "size": 25, "seed": 42}
    a, b = RANDOM_AXES[:2]
    new = {"key": "gains.k_d", "low": 1.0, "high": 9.0}

    def draws(axes):
        rows = S.design_values(sweep(axes, design=design))
        return {k: [r[k] for r in rows] for k in rows[0]}

    before = draws([a, b])
    for axes in ([a, b, new], [new, a, b], [a, new, b], [b, a]):   # appended, prepended, between, reordered
        after = draws(axes)
        assert after["robot.c_t"] == before["robot.c_t"]
        assert after["mujoco.timestep"] == before["mujoco.timestep"]
    assert draws([a])["robot.c_t"] == before["robot.c_t"]          # and removing one


def test_growing_a_random_design_keeps_its_first_points():
    small = S.design_values(sweep(RANDOM_AXES, design={"kind": "random", "size": 10, "seed": 2}))
    big = S.design_values(sweep(RANDOM_AXES, design={"kind": "random", "size": 30, "seed": 2}))
    assert big[:10] == small


def test_random_design_with_a_range_axis_draws_its_values():
    sp = sweep([{"key": "robot.n_links", "range": {"start": 4, "stop": 10, "step": 2}}],
               design={"kind": "random", "size": 200, "seed": 0})
    assert set(column(S.points(sp), "robot.n_links")) == {4, 6, 8, 10}


# --------------------------------------------------------------------------------------------
# Validation: one ConfigError naming the field and what is allowed
# --------------------------------------------------------------------------------------------

GOOD_AXIS = {"key": "robot.c_t", "values": [1.0]}
LHS = {"kind": "lhs", "size": 4}

BAD = [  # (top-level tables, what the message starts with, what else it must say)
    ({"axes": [GOOD_AXIS]}, "sweep.axes: unknown key", "allowed keys: axis, criteria, design"),
    ({"axis": [{"key": "robot.c_t", "value": [1.0]}]}, "sweep.axis[0].value: unknown key",
     "allowed keys: group, high, key, log, low, range, scale_of, values"),
    ({"axis": [{"key": "robot.nlinks", "values": [4]}]}, "sweep.axis[0] (robot.nlinks)",
     "'robot.nlinks' is not a scenario key"),
    ({"axis": [{"key": "robot", "values": [4]}]}, "sweep.axis[0] (robot)", "is not a scenario key"),
    ({"axis": [{"key": "formation.robots[].x0", "values": [1.0]}]}, "sweep.axis[0] (formation.robots[].x0)",
     "formation.robots[*].x0"),
    ({"axis": [{"key": "formation.robots[1].speed", "values": [1.0]}]}, "sweep.axis[0]", "not a scenario key"),
    ({"axis": [{"values": [1.0]}]}, "sweep.axis[0]: expected a table with a key", ""),
    ({"axis": [{"key": 3, "values": [1.0]}]}, "sweep.axis[0].key = 3", "dotted scenario key"),
    ({"axis": [GOOD_AXIS, {"key": "gains.k_p", "values": [1.0]}, GOOD_AXIS]}, "sweep.axis: robot.c_t is swept twice", ""),
    ({"axis": []}, "sweep.axis: at least one [[axis]] table is required", ""),
    ({"axis": GOOD_AXIS}, "sweep.axis: at least one [[axis]] table is required", ""),   # [axis], not [[axis]]
    ({"plants": ["bullet"]}, "sweep.plants = ['bullet']", "'simplified', 'mujoco'"),
    ({"plants": []}, "sweep.plants = []", "'simplified', 'mujoco'"),
    ({"plants": ["mujoco", "mujoco"]}, "sweep.plants", "distinct"),
    ({"design": {"kind": "lhs"}}, "sweep.design.size = 0", "allowed range is [1, 100000]"),
    ({"design": {"kind": "random", "size": 100_001}}, "sweep.design.size = 100001", "[0, 100000]"),
    ({"design": {"kind": "sobol", "size": 3}}, "sweep.design.kind = 'sobol'", "'grid', 'random', 'lhs'"),
    ({"design": {"kind": "lhs", "size": 3, "seed": -1}}, "sweep.design.seed = -1", "[0, 4294967295]"),
    ({"design": {"kind": "lhs", "sise": 3}}, "sweep.design.sise: unknown key", "allowed keys: kind, seed, size"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 0, "stop": 1, "num": 100}},
               {"key": "robot.c_n", "range": {"start": 2, "stop": 3, "num": 100}},
               {"key": "gains.k_p", "range": {"start": 2, "stop": 3, "num": 11}}]},
     "sweep.axis: the design has 110000 points", "allowed range is [1, 100000]"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "num": 3}}]}, "sweep.axis[0] (robot.c_t).range",
     "{start, stop, num} or {start, stop, step}"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "num": 3, "step": 1}}]},
     "sweep.axis[0] (robot.c_t).range", "{start, stop, num} or {start, stop, step}"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "num": 3, "end": 4}}]},
     "sweep.axis[0] (robot.c_t).range.end: unknown key", "num, start, step, stop"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "num": 0}}]},
     "sweep.axis[0] (robot.c_t).range.num = 0", "allowed range is [1, 100000]"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "num": 2.5}}]},
     "sweep.axis[0] (robot.c_t).range.num = 2.5", "allowed range is [1, 100000]"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "step": 0}}]},
     "sweep.axis[0] (robot.c_t).range.step = 0", "nonzero and go from start to stop"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 1, "stop": 2, "step": -0.5}}]},
     "sweep.axis[0] (robot.c_t).range.step = -0.5", "go from start to stop"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 0, "stop": 1, "step": 1e-6}}]},
     "sweep.axis[0] (robot.c_t).range: 1000001 values", "allowed range is [1, 100000]"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": "a", "stop": 2, "num": 3}}]},
     "sweep.axis[0] (robot.c_t).range.start = 'a'", "finite number"),
    ({"axis": [{"key": "robot.c_t", "range": {"start": 0, "stop": math.inf, "num": 3}}]},
     "sweep.axis[0] (robot.c_t).range.stop = inf", "finite number"),
    ({"axis": [{"key": "robot.c_t", "values": [1.0], "range": {"start": 0, "stop": 1, "num": 2}}]},
     "sweep.axis[0] (robot.c_t): give values or range, not both", ""),
    ({"axis": [{"key": "robot.c_t", "values": []}]}, "sweep.axis[0] (robot.c_t).values = []", "non-empty list"),
    ({"axis": [{"key": "robot.c_t", "values": 1.0}]}, "sweep.axis[0] (robot.c_t).values = 1.0", "non-empty list"),
    ({"axis": [{"key": "robot.c_t", "low": 1.0, "high": 2.0}]}, "sweep.axis[0] (robot.c_t)",
     "a grid axis needs values or range"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "values": [1.0], "low": 0.5, "high": 2.0}]},
     "sweep.axis[0] (robot.c_t): give values or low/high, not both", ""),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": 2.0, "high": 2.0}]},
     "sweep.axis[0] (robot.c_t).high = 2.0", "greater than low = 2.0"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": 3.0, "high": 2.0}]},
     "sweep.axis[0] (robot.c_t).high = 2.0", "greater than low = 3.0"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": 1.0}]}, "sweep.axis[0] (robot.c_t).high = None",
     "finite number"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": math.nan, "high": 2.0}]},
     "sweep.axis[0] (robot.c_t).low = nan", "finite number"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": 0.0, "high": 2.0, "log": True}]},
     "sweep.axis[0] (robot.c_t).low = 0.0", "a log axis needs low > 0"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": -1.0, "high": 2.0, "log": True}]},
     "sweep.axis[0] (robot.c_t).low = -1.0", "a log axis needs low > 0"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "low": 1.0, "high": 2.0, "log": "yes"}]},
     "sweep.axis[0] (robot.c_t).log = 'yes'", "true or false"),
    ({"design": LHS, "axis": [{"key": "mujoco.friction", "low": 0.0, "high": 1.0}]},
     "sweep.axis[0] (mujoco.friction)", "mujoco.friction is not a number; give values"),
    ({"design": LHS, "axis": [{"key": "robot.c_t", "values": [1.0, 2.0], "group": "g"}]},
     "sweep.axis[0] (robot.c_t).group", "a lhs design has none"),
    ({"design": {"kind": "random", "size": 2}, "axis": [{"key": "robot.c_t", "low": 1.0, "high": 2.0, "group": "g"}]},
     "sweep.axis[0] (robot.c_t).group", "a random design has none"),
    ({"axis": [{"key": "robot.c_t", "values": [1.0, 2.0], "group": 1}]}, "sweep.axis[0] (robot.c_t).group = 1",
     "expected a name"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0], "scale_of": "robot.ct"}]},
     "sweep.axis[0] (robot.c_n).scale_of", "'robot.ct' is not a scenario key"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0], "scale_of": "mujoco.friction"}]},
     "sweep.axis[0] (robot.c_n).scale_of", "mujoco.friction is not a number"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0], "scale_of": "formation.gamma"}]},
     "sweep.axis[0] (robot.c_n).scale_of", "formation.gamma is not a number"),
    ({"axis": [{"key": "mujoco.friction", "values": ["coulomb"], "scale_of": "robot.c_t"}]},
     "sweep.axis[0] (mujoco.friction).scale_of", "mujoco.friction is not a number"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0, "x"], "scale_of": "robot.c_t"}]},
     "sweep.axis[0] (robot.c_n).values = [2.0, 'x']", "must be numbers"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0], "scale_of": "robot.link_mass"},
               {"key": "robot.link_mass", "values": [2.0], "scale_of": "robot.c_t"}]},
     "sweep.axis[0] (robot.c_n).scale_of", "robot.link_mass is itself a scale_of axis"),
    ({"axis": [{"key": "robot.c_n", "values": [2.0], "scale_of": "formation.robots[*].x0"}]},
     "sweep.axis[0] (robot.c_n).scale_of", "names every robot"),
    ({"set": [1]}, "sweep.set = [1]", "a table of dotted keys"),
    ({"set": {"robot.nlinks": 3}}, "sweep.set: 'robot.nlinks' is not a scenario key", ""),
    ({"set": {"formation": {"robots": [{"id": 1}]}}}, "sweep.set: 'formation.robots' is not a scenario key", ""),
    ({"set": {"robot": {"n_links": 1}}}, "sweep base scenario: robot.n_links = 1", "allowed range is [2, 1000]"),
    ({"duration": -1.0}, "sweep base scenario: simulation.duration = -1.0", "allowed range is (0, 1e+06]"),
    ({"duration": 0.015}, "sweep base scenario: simulation.duration = 0.015", "whole number of control periods"),
    ({"scenario": 3}, "sweep.scenario = 3", "a scenario file's path or a table"),
    ({"criteria": {"sync_err_max": 0.0}}, "sweep.criteria.sync_err_max = 0.0", "allowed range is (0, inf)"),
    ({"criteria": {"vt_max": 0.1}}, "sweep.criteria.vt_max: unknown key", "vt_rel_max"),
]


@pytest.mark.parametrize("tables, start, rest", BAD, ids=[b[1][:60] for b in BAD])
def test_bad_sweep_files_are_one_config_error(tables, start, rest):
    data = {"scenario": str(FORMATION), "axis": [GOOD_AXIS], **tables}
    msg = error(S.from_dict, data)
    assert msg.startswith(start), msg
    assert rest in msg, msg


def test_bad_sweep_file_on_disk(tmp_path):
    msg = error(S.load_sweep, tmp_path / "none.toml")
    assert "none.toml" in msg and "sweep file not found" in msg
    msg = error(S.load_sweep, write(tmp_path / "broken.toml", "[[axis]\nkey = 1\n"))
    assert "broken.toml" in msg and "malformed TOML" in msg


def test_a_bad_point_names_its_index_values_and_field():
    sp = sweep([{"key": "gains.k_p", "values": [10.0, 20.0]},
                {"key": "robot.n_links", "values": [10, 1]}])
    msg = error(S.points, sp)
    assert msg == ("sweep point 1 (gains.k_p=10, robot.n_links=1): robot.n_links = 1: "
                   "allowed range is [2, 1000]")


def test_a_point_scaled_below_its_reference_names_the_rule():
    sp = sweep([{"key": "robot.c_t", "values": [1.0, 2.0]},
                {"key": "robot.c_n", "values": [3.0, 0.8], "scale_of": "robot.c_t"}])
    msg = error(S.points, sp)
    assert msg.startswith("sweep point 1 (robot.c_t=1, robot.c_n=0.8): robot.c_n = 0.8")
    assert "must be greater than robot.c_t = 1.0" in msg


@pytest.mark.parametrize("values, shown", [([float("nan")], "nan"), ([float("inf")], "inf"),
                                           ([True], "True"), (["ten"], "ten")])
def test_a_bad_integer_value_is_a_point_error(values, shown):
    msg = error(S.points, sweep([{"key": "robot.n_links", "values": values}]))
    assert msg.startswith(f"sweep point 0 (robot.n_links={shown}): robot.n_links = ")
    assert "expected an integer" in msg


def test_a_bad_point_found_among_random_draws_before_anything_runs():
    # timestep drawn in [1e-3, 3e-3]: almost no draw divides dt = 10 ms
    sp = sweep([{"key": "mujoco.timestep", "low": 1e-3, "high": 3e-3}],
               design={"kind": "random", "size": 5, "seed": 0})
    msg = error(S.points, sp)
    assert msg.startswith("sweep point 0 (mujoco.timestep=")
    assert "integer multiple of mujoco.timestep" in msg


# --------------------------------------------------------------------------------------------
# sweep.json
# --------------------------------------------------------------------------------------------


def test_to_dict_round_trip(tmp_path):
    path = write(tmp_path / "rt.toml", f"""
scenario = "{FORMATION}"
plants = ["mujoco"]
duration = 20.0
[design]
kind = "lhs"
size = 6
seed = 9
[criteria]
sync_err_max = 0.1
[[axis]]
key = "gait.amplitude"
low = 0.0
high = 0.06
[[axis]]
key = "robot.c_n"
low = 1.5
high = 6.0
log = true
scale_of = "robot.c_t"
[[axis]]
key = "mujoco.friction"
values = ["viscous", "coulomb"]
""")
    sp = S.load_sweep(path)
    d = json.loads(json.dumps(S.to_dict(sp)))                   # JSON-ready
    assert d["name"] == "rt" and d["plants"] == ["mujoco"] and d["source"] == str(path)
    assert d["design"] == {"kind": "lhs", "size": 6, "seed": 9}
    assert d["criteria"]["sync_err_max"] == 0.1 and d["criteria"]["completed"] is True
    assert d["axes"] == [{"key": "gait.amplitude", "low": 0.0, "high": 0.06},
                         {"key": "robot.c_n", "low": 1.5, "high": 6.0, "log": True, "scale_of": "robot.c_t"},
                         {"key": "mujoco.friction", "values": ["viscous", "coulomb"]}]
    base = cfg.from_dict(tomllib.loads(d["base_scenario"]))
    assert base == sp.base and base.simulation.duration == 20.0
    again = S.from_dict({"name": d["name"], "plants": d["plants"], "design": d["design"],
                         "criteria": d["criteria"], "axis": d["axes"],
                         "scenario": tomllib.loads(d["base_scenario"])})
    assert again.axes == sp.axes and again.design == sp.design and again.criteria == sp.criteria
    assert [(p.values, p.scenario) for p in S.points(again)] == [(p.values, p.scenario) for p in S.points(sp)]


def test_to_dict_of_a_grid_keeps_range_values_and_groups():
    sp = sweep([{"key": "robot.n_links", "range": {"start": 4, "stop": 8, "step": 2}, "group": "g"},
                {"key": "gains.k_p", "values": [1.0, 2.0, 3.0], "group": "g"}])
    axes = S.to_dict(sp)["axes"]
    assert axes == [{"key": "robot.n_links", "values": [4, 6, 8], "group": "g"},
                    {"key": "gains.k_p", "values": [1.0, 2.0, 3.0], "group": "g"}]
    assert S.to_dict(sp)["source"] is None
