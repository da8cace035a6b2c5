"""Scenario configuration: the paper's defaults, strict validation, TOML round trip."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

from snake_mj.core import config as cfg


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
    ("[robot]\nlink_length = nan\n", "robot.link_length", "nan", "(0, inf)"),
    ("[robot]\nlink_mass = inf\n", "robot.link_mass", "inf", "(0, inf)"),
    ("[gains]\nk_theta = nan\n", "gains.k_theta", "nan", "(0, inf)"),
    ("[simulation]\nduration = -5.0\n", "simulation.duration", "-5.0", "(0, 1e+06]"),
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
