"""Scenario configuration: the paper's defaults, strict validation, TOML round trip."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from pathlib import Path

import pytest

from snake_mj.core import config as cfg
from snake_mj.core import params


# --------------------------------------------------------------------------------------------
# Defaults are the paper's section-8 values
# --------------------------------------------------------------------------------------------


def test_defaults_are_the_papers_values():
    sc = cfg.Scenario()
    r, g, k = sc.robot, sc.gait, sc.gains
    assert (r.n_links, r.link_length, r.link_mass, r.c_t, r.c_n) == (10, 0.14, 1.0, 1.0, 3.0)
    assert (r.lambda1, r.lambda2) == (0.5, 20.0)
    assert g.amplitude == 0.045
    assert g.phase_shift_deg == 40.0 and g.phase_shift == pytest.approx(40 * math.pi / 180)
    assert (k.k_p, k.k_d, k.k_theta) == (20.0, 5.0, 0.1)
    assert (k.k_z0, k.k_z1, k.k_z2) == (5.0, 0.5, 0.1)
    assert sc.formation.v_d == 0.2
    assert sc.guidance.look_ahead == 2.8
    assert all(rb.vt0 == 0.1 for rb in sc.formation.robots)          # v_t(0) = 0.1 m/s
    assert all((rb.x0, rb.y0, rb.theta0_deg) == (0, 0, 0) for rb in sc.formation.robots)
    cfg.validate(sc)                                                   # defaults are valid


def test_paper_scenarios_load_with_paper_values(paper_single, paper_formation):
    for sc in (paper_single, paper_formation):
        assert sc.robot == cfg.RobotConfig()
        assert sc.gait == cfg.GaitConfig()
        assert sc.gains == cfg.GainsConfig()
        assert sc.guidance.look_ahead == 2.8 and sc.formation.v_d == 0.2
        assert sc.simulation.duration == 60.0
    assert paper_single.name == "paper_single" and paper_single.n_robots == 1
    assert paper_single.formation.robots[0].y_path == 1.0
    assert paper_formation.n_robots == 3


# --------------------------------------------------------------------------------------------
# Validation: one message naming the field, the value and what is allowed
# --------------------------------------------------------------------------------------------


def _load_text(tmp_path, text: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return cfg.load(p)


def _error(tmp_path, text: str) -> str:
    with pytest.raises(cfg.ConfigError) as info:
        _load_text(tmp_path, text)
    return str(info.value)


# (TOML, field, value as printed, the allowed range/rule as printed)
BAD_VALUES = [
    ("[robot]\nn_links = 1\n", "robot.n_links", "1", "[2, 1000]"),
    ("[robot]\nn_links = 0\n", "robot.n_links", "0", "[2, 1000]"),
    ("[robot]\nlink_mass = 0.0\n", "robot.link_mass", "0.0", "(0, inf)"),
    ("[robot]\nlink_mass = -1.0\n", "robot.link_mass", "-1.0", "(0, inf)"),
    ("[robot]\nlink_length = 0\n", "robot.link_length", "0.0", "(0, inf)"),
    ("[robot]\nc_t = 0.0\n", "robot.c_t", "0.0", "(0, inf)"),
    ("[robot]\nc_n = -3.0\n", "robot.c_n", "-3.0", "(0, inf)"),
    ("[guidance]\nlook_ahead = 0.0\n", "guidance.look_ahead", "0.0", "(0, inf)"),
    ("[guidance]\nlook_ahead = -2.8\n", "guidance.look_ahead", "-2.8", "(0, inf)"),
    ("[gains]\nk_p = 0.0\n", "gains.k_p", "0.0", "(0, inf)"),
    ("[formation]\nv_d = -0.2\n", "formation.v_d", "-0.2", "(0, inf)"),
    ("[startup]\nramp_time = -10.0\n", "startup.ramp_time", "-10.0", "[0, 1e+06]"),
    ("[robot]\nlink_length = nan\n", "robot.link_length", "nan", "(0, inf)"),
    ("[robot]\nlink_mass = inf\n", "robot.link_mass", "inf", "(0, inf)"),
    ("[gains]\nk_theta = nan\n", "gains.k_theta", "nan", "(0, inf)"),
    ("[simulation]\nduration = -5.0\n", "simulation.duration", "-5.0", "(0, 1e+06]"),
    # huge but finite values once passed and overflowed in the plants (numpy RuntimeWarnings)
    ("[[formation.robots]]\nid = 1\n[[formation.robots]]\nid = 2\noffset_x = -1e308\n",
     "formation.robots[1].offset_x", "-1e+308", "[-10000, 10000]"),
    ("[[formation.robots]]\nid = 1\ny0 = 1e300\n", "formation.robots[0].y0", "1e+300",
     "[-10000, 10000]"),
    ("[[formation.robots]]\nid = 1\nvt0 = 1e9\n", "formation.robots[0].vt0", "1000000000.0",
     "[-10, 10]"),
    ("[[faults]]\nkind = \"push\"\nforce_y_n = 1e308\n", "faults[0].force_y_n", "1e+308",
     "[-10000, 10000]"),
    ("[[faults]]\nkind = \"push\"\nimpulse_x_ns = -1e5\n", "faults[0].impulse_x_ns",
     "-100000.0", "[-1000, 1000]"),
    ("[[faults]]\nkind = \"ground\"\nx_max = 1e308\n", "faults[0].x_max", "1e+308",
     "[-10000, 10000]"),
]


@pytest.mark.parametrize("text, field, value, allowed", BAD_VALUES,
                         ids=[f"{b[1]}={b[2]}" for b in BAD_VALUES])
def test_out_of_range_values_are_rejected_with_field_value_and_range(tmp_path, text, field, value,
                                                                      allowed):
    msg = _error(tmp_path, text)
    assert msg.startswith(f"{field} = {value}")
    assert allowed in msg
    assert "\n" not in msg


def test_c_n_must_exceed_c_t(tmp_path):
    for text in ("[robot]\nc_n = 1.0\n", "[robot]\nc_n = 0.5\n", "[robot]\nc_t = 4.0\n"):
        msg = _error(tmp_path, text)
        assert msg.startswith("robot.c_n = ")
        assert "greater than robot.c_t" in msg
    # the boundary: c_n just above c_t is accepted
    assert _load_text(tmp_path, "[robot]\nc_t = 1.0\nc_n = 1.0001\n").robot.c_n == 1.0001


@pytest.mark.parametrize("text, field", [
    ("[[formation.robots]]\nid = 1\nx0 = nan\n", "formation.robots[0].x0"),
    ("[[formation.robots]]\nid = 1\ny_path = nan\n", "formation.robots[0].y_path"),
    ("[[formation.robots]]\nid = 1\nvt0 = nan\n", "formation.robots[0].vt0"),
    ("[[formation.robots]]\nid = 1\nvt0 = inf\n", "formation.robots[0].vt0"),
    ("[[formation.robots]]\nid = 1\ny0 = -inf\n", "formation.robots[0].y0"),
])
def test_non_finite_robot_values_are_rejected(tmp_path, text, field):
    msg = _error(tmp_path, text)
    assert msg.startswith(f"{field} = ")
    assert re.search(r"= -?(nan|inf)", msg)
    assert "(-inf, inf)" not in msg


@pytest.mark.parametrize("text, key", [
    ("foo = 1\n", "foo"),
    ("[robots]\nn_links = 10\n", "robots"),
    ("[robot]\nbar = 1\n", "robot.bar"),
    ("[gains]\nkp = 20.0\n", "gains.kp"),
    ("[[formation.robots]]\nid = 1\nz0 = 1.0\n", "formation.robots[0].z0"),
])
def test_unknown_keys_are_rejected(tmp_path, text, key):
    msg = _error(tmp_path, text)
    assert msg.startswith(f"{key}: unknown key")
    assert "allowed keys" in msg


@pytest.mark.parametrize("text, field, expected", [
    ("[robot]\nn_links = 10.5\n", "robot.n_links", "integer"),
    ("[robot]\nn_links = \"10\"\n", "robot.n_links", "integer"),
    ("[robot]\nn_links = true\n", "robot.n_links", "integer"),
    ("[robot]\nlink_mass = \"heavy\"\n", "robot.link_mass", "number"),
    ("[robot]\nlink_mass = true\n", "robot.link_mass", "number"),
    ("[robot]\nlink_mass = [1.0]\n", "robot.link_mass", "number"),
    ("[simulation]\nintegrator = 4\n", "simulation.integrator", "string"),
    ("robot = 3\n", "robot", "table"),
])
def test_wrong_types_are_rejected(tmp_path, text, field, expected):
    msg = _error(tmp_path, text)
    assert msg.startswith(field)
    assert expected in msg


def test_bad_choice_lists_the_allowed_values(tmp_path):
    msg = _error(tmp_path, "[simulation]\nintegrator = \"leapfrog\"\n")
    assert msg.startswith("simulation.integrator = 'leapfrog'")
    assert "'rk4'" in msg and "'euler'" in msg


def test_malformed_toml_is_a_config_error(tmp_path):
    msg = _error(tmp_path, "[robot\nn_links = 3\n")
    assert "malformed TOML" in msg and "s.toml" in msg


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(cfg.ConfigError, match="not found"):
        cfg.load(tmp_path / "nope.toml")


def test_formation_rules(tmp_path):
    robots = "".join(f"[[formation.robots]]\nid = {i}\n" for i in (1, 2, 3))
    assert "ids must be" in _error(tmp_path, "[[formation.robots]]\nid = 2\n")
    assert "formation.gamma" in _error(tmp_path, "[formation]\ngamma = -1.0\n" + robots)
    assert "connected" in _error(
        tmp_path, "[formation]\ngamma = [[0, 1, 0], [1, 0, 0], [0, 0, 0]]\n" + robots)
    assert "symmetric" in _error(
        tmp_path, "[formation]\ngamma = [[0, 1, 1], [2, 0, 1], [1, 1, 0]]\n" + robots)
    assert "diagonal" in _error(
        tmp_path, "[formation]\ngamma = [[1, 1, 1], [1, 0, 1], [1, 1, 0]]\n" + robots)


def test_replace_is_validated():
    sc = cfg.Scenario()
    assert sc.replace(**{"simulation.duration": 5.0}).simulation.duration == 5.0
    with pytest.raises(cfg.ConfigError, match=r"robot\.n_links = 1"):
        sc.replace(**{"robot.n_links": 1})
    with pytest.raises(cfg.ConfigError, match=r"robot\.link_mass = nan"):
        sc.replace(**{"robot.link_mass": float("nan")})


def test_validate_checks_python_built_scenarios():
    bad = dataclasses.replace(cfg.Scenario(), robot=cfg.RobotConfig(c_n=0.5))
    with pytest.raises(cfg.ConfigError, match="robot.c_n"):
        cfg.validate(bad)
    bad = dataclasses.replace(cfg.Scenario(), robot=cfg.RobotConfig(link_mass=float("nan")))
    with pytest.raises(cfg.ConfigError, match="robot.link_mass = nan"):
        cfg.validate(bad)


def test_per_robot_errors_name_the_robot_index(tmp_path):
    robots = "".join(f"[[formation.robots]]\nid = {i}\n" for i in (1, 2)) + \
        "[[formation.robots]]\nid = 3\ny_path = nan\n"
    msg = _error(tmp_path, robots)
    assert msg.startswith("formation.robots[2].y_path = nan: allowed range is [-10000, 10000]")
    msg = _error(tmp_path, "[[formation.robots]]\nid = 1\n[[formation.robots]]\nid = 2.0\n")
    assert msg.startswith("formation.robots[1].id = 2.0: expected an integer")
    assert _error(tmp_path, "[[formation.robots]]\nx0 = 1.0\n") == \
        "formation.robots[0].id: required key is missing"


@pytest.mark.parametrize("bad, message", [
    (cfg.Scenario(robot=cfg.RobotConfig(n_links=10.5)), "robot.n_links = 10.5: expected an integer"),
    (cfg.Scenario(gains=cfg.GainsConfig(k_p="20")), "gains.k_p = '20': expected a number"),
    (cfg.Scenario(mujoco=cfg.MujocoConfig(friction="ice")),
     "mujoco.friction = 'ice': allowed values are 'viscous', 'coulomb'"),
    (cfg.Scenario(simulation=cfg.SimulationConfig(seed=2**32)),
     "simulation.seed = 4294967296: allowed range is [0, 4294967295]"),
    (cfg.Scenario(formation=cfg.FormationConfig(gamma=((0.0, -1.0), (-1.0, 0.0)),
                                                robots=(cfg.RobotInit(id=1), cfg.RobotInit(id=2)))),
     "formation.gamma[0][1] = -1.0: allowed range is [0, inf)"),
    (cfg.Scenario(robot=None), "robot = None: expected a table (RobotConfig)"),
])
def test_validate_holds_python_values_to_the_declarations(bad, message):
    with pytest.raises(cfg.ConfigError) as info:
        cfg.validate(bad)
    assert str(info.value) == message


# --------------------------------------------------------------------------------------------
# The declarations: each field once, with its unit, range or choices
# --------------------------------------------------------------------------------------------


SPECS = cfg.field_specs()


def test_every_numeric_field_declares_a_unit_and_a_range_and_every_string_its_choices():
    assert len(SPECS) >= 50
    for spec in SPECS:
        if spec.type in (int, float) or typing.get_origin(spec.type) in (typing.Union, type(int | str)):
            assert spec.unit and isinstance(spec.range, cfg.Range), spec.path
        elif spec.path not in ("name", "controller"):
            assert spec.choices, f"{spec.path}: a string setting needs a Literal[...] type"
            assert spec.default is dataclasses.MISSING or spec.default in spec.choices, spec.path


def _set(path: str, value) -> cfg.Scenario:
    """The default scenario with one field (robot 1's for ``formation.robots[].``) set, unchecked."""
    data = cfg.to_dict(cfg.Scenario())
    section, _, key = path.rpartition(".")
    node = data
    for part in section.split("."):
        node = node[part.removesuffix("[]")]
        if part == "faults[]" and not node:   # one entry of a kind ([[faults]] is empty by default)
            node.append({"kind": "noise"})
        node = node[0] if part.endswith("[]") else node
    node[key] = value
    return params.build(cfg.Scenario, data)


BOUNDED = [s for s in SPECS if s.range is not None and s.range.bounded]


@pytest.mark.parametrize("spec", BOUNDED, ids=[s.path for s in BOUNDED])
def test_each_range_is_enforced_at_its_ends_as_declared(spec):
    rng, path = spec.range, spec.path
    step = 1 if spec.type is int else 1e-9 * max(1.0, abs(rng.low), abs(rng.high) if math.isfinite(rng.high) else 1)
    for end, inclusive, outside in ((rng.low, rng.low_inclusive, rng.low - step),
                                    (rng.high, rng.high_inclusive, rng.high + step)):
        if not math.isfinite(end):
            continue
        for value, ok in ((end, inclusive), (outside, False)):
            value = spec.type(value) if spec.type is int else float(value)
            if ok:
                params.check(_set(path, value))          # the field's own rule passes
                continue
            with pytest.raises(cfg.ConfigError) as info:
                cfg.validate(_set(path, value))
            where = path.replace("[]", "[0]")   # a list's field is named by its first entry
            assert str(info.value) == f"{where} = {value!r}: allowed range is {rng}"


def test_the_scenario_block_of_scenarios_md_names_real_keys_with_their_declared_units():
    """docs/scenarios.md's ``[section]  # key [unit], ...`` lines agree with the declarations."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text(encoding="utf-8")
    block = doc.split("# Scenarios", 1)[1].split("```toml", 1)[1].split("```", 1)[0]
    by_path = {s.path: s for s in SPECS}
    sections = {p.split(".")[0] for p in by_path if "." in p}
    checked = 0
    for line in block.splitlines():
        m = re.match(r"\[(\w+)\]\s*#(.*)", line)
        if not m:
            continue
        section, comment = m.groups()
        assert section in sections, f"scenarios.md names section [{section}]"
        for key, unit in re.findall(r"\b(\w+) \[([^\]]+)\]", comment):
            assert by_path[f"{section}.{key}"].unit == unit, f"scenarios.md: {section}.{key} [{unit}]"
            checked += 1
        for key in re.findall(r"\b([a-z]\w*_\w+)\b", comment):
            assert f"{section}.{key}" in by_path, f"scenarios.md names {section}.{key}"
    assert checked >= 8


def test_dumps_toml_writes_strings_toml_can_read():
    name = 'a "q" \\ back\nnew\ttab \x7f del \x01 é 🐍'
    text = cfg.dumps_toml(cfg.Scenario(name=name))
    assert tomllib.loads(text)["name"] == name
    assert text.startswith("name = ") and "\n[robot]\nn_links = 10\n" in text
    assert text.count("[[formation.robots]]") == 1


# --------------------------------------------------------------------------------------------
# Round trip
# --------------------------------------------------------------------------------------------


def _nondefault() -> cfg.Scenario:
    return cfg.Scenario().replace(**{
        "name": "round \"trip\"",
        "robot.n_links": 7, "robot.c_n": 4.5, "gait.phase_shift_deg": -30.0,
        "guidance.reference_derivatives": "filter", "simulation.integrator": "euler",
        "formation.gamma": [[0.0, 2.0, 0.5], [2.0, 0.0, 1.0], [0.5, 1.0, 0.0]],
        "formation.robots": [{"id": 1, "y_path": 1.5, "x0": -0.25, "vt0": 0.3},
                             {"id": 2, "offset_x": 2.0, "theta0_deg": 12.5},
                             {"id": 3, "y_path": -1e-7}],
    })


@pytest.mark.parametrize("make", [cfg.Scenario, _nondefault], ids=["defaults", "non-default"])
def test_dumps_toml_round_trip(tmp_path, make):
    sc = make()
    path = tmp_path / "rt.toml"
    path.write_text(cfg.dumps_toml(sc), encoding="utf-8")
    back = cfg.load(path)
    assert back == sc
    # and twice gives the same text
    assert cfg.dumps_toml(back) == cfg.dumps_toml(sc)


def test_round_trip_of_the_experiments(tmp_path, paper_single, paper_formation):
    for sc in (paper_single, paper_formation):
        path = tmp_path / f"{sc.name}.toml"
        path.write_text(cfg.dumps_toml(sc), encoding="utf-8")
        assert cfg.load(path) == sc


def test_model_section_defaults_to_the_robot_and_overrides_only_the_controller():
    sc = cfg.Scenario()
    assert sc.model == cfg.ModelConfig() and sc.controller_model() is sc.robot
    cal = sc.replace(**{"model.c_n": 3.6, "model.lambda2": 28.0})
    believed = cal.controller_model()
    assert (believed.c_t, believed.c_n, believed.lambda1, believed.lambda2) == (1.0, 3.6, 0.5, 28.0)
    assert cal.robot == sc.robot          # the plant's parameters stay
    assert believed.n_links == sc.robot.n_links and believed.link_mass == sc.robot.link_mass


def test_model_c_n_must_exceed_the_controllers_c_t():
    with pytest.raises(cfg.ConfigError, match=r"^model\.c_n = 0\.0 \(0: robot\.c_n\): the "
                       r"controller's c_n = 3\.0 must be greater than its c_t = 3\.5"):
        cfg.Scenario().replace(**{"model.c_t": 3.5})
    with pytest.raises(cfg.ConfigError, match=r"^model\.c_n = 0\.8"):
        cfg.Scenario().replace(**{"model.c_n": 0.8})
    with pytest.raises(cfg.ConfigError, match=r"model\.lambda1 = -1\.0: allowed range is \[0, inf\)"):
        cfg.Scenario().replace(**{"model.lambda1": -1.0})
    cfg.Scenario().replace(**{"model.c_t": 3.5, "model.c_n": 4.0})   # both given: fine
