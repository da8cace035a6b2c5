"""Property-based: whatever scenario file and arguments it is given, ``snake-mj`` ends with
exit 0, 1 or 2, never a traceback, and says why on 1 and 2.

Scenario dictionaries are generated from the configuration's own fields (valid values, values
at and beyond their ranges, NaN, inf, huge numbers, wrong types, unknown keys); argument lists
mix the real options with junk. Runs are kept short (the duration is generated too, at most a
few seconds of simulated time) and the example count is small so the suite stays bounded.
"""

from __future__ import annotations

import dataclasses
import math
import typing

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from snake_mj import cli
from snake_mj.core import config as cfg

SECTIONS = {f.name: typing.get_type_hints(cfg.Scenario)[f.name] for f in dataclasses.fields(cfg.Scenario)
            if dataclasses.is_dataclass(typing.get_type_hints(cfg.Scenario)[f.name])}

odd_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1e5, -1.0, 1.0, 0.5, 2.0]),
)
values = st.one_of(odd_floats, st.integers(-10**6, 10**6), st.booleans(),
                   st.text(max_size=8), st.sampled_from(["model", "filter", "euler", "coulomb",
                                                         "servo", "reference", "linear"]),
                   st.lists(st.floats(-3, 3), max_size=3))


def plausible(default):
    """Values near a field's default (scaled, negated) that often make a run, plus odd ones."""
    if isinstance(default, bool) or default is None:
        return values
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        scale = st.sampled_from([0.3, 0.9, 1.0, 1.1, 2.0, 5.0, 100.0, -1.0, 0.0, 1e6])
        near = scale.map(lambda k: type(default)(default * k) if default else type(default)(k))
        return st.one_of(near, near, near, near, near, values)
    if isinstance(default, str):
        return st.one_of(st.sampled_from(["model", "filter", "euler", "rk4", "coulomb", "viscous",
                                          "servo", "computed_torque", "reference", "joint_law"]),
                         values)
    return values


def _defaults(cls) -> dict:
    return {f.name: (f.default if f.default is not dataclasses.MISSING else None)
            for f in dataclasses.fields(cls)}


@st.composite
def scenario_dicts(draw):
    data: dict = {}
    for _ in range(draw(st.integers(0, 3))):
        section = draw(st.sampled_from(sorted(SECTIONS)))
        if section == "formation" and draw(st.booleans()):
            n = draw(st.integers(0, 3))
            robots = []
            for i in range(n):
                rb = {"id": i + 1 if draw(st.booleans()) else draw(st.integers(-2, 5))}
                for f in dataclasses.fields(cfg.RobotInit)[1:]:
                    if draw(st.booleans()):
                        rb[f.name] = draw(plausible(f.default))
                robots.append(rb)
            data.setdefault("formation", {})["robots"] = robots
            continue
        defaults = _defaults(SECTIONS[section])
        defaults.pop("robots", None)
        key = draw(st.sampled_from(sorted(defaults) + ["no_such_key"]))
        data.setdefault(section, {})[key] = draw(plausible(defaults.get(key)))
    if draw(st.booleans()):
        data["controller"] = draw(st.sampled_from(["snake_mj.control.paper:PaperController",
                                                   "nope:Nope", "snake_mj:Missing", "x"]))
    return data


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf
                                            else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(data: dict) -> str:
    lines = []
    for k, v in data.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {_toml_value(v)}")
    for section, body in data.items():
        if not isinstance(body, dict):
            continue
        lines.append(f"[{section}]")
        for k, v in body.items():
            if k != "robots":
                lines.append(f"{k} = {_toml_value(v)}")
        for rb in body.get("robots", []):
            lines.append(f"[[{section}.robots]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in rb.items()]
    return "\n".join(lines) + "\n"


arguments = st.one_of(
    st.sampled_from([[]] * 4 + [["--plant", "mujoco"]] * 4 + [["--force"], ["--rrd"],
                                                              ["--figures"], ["--debug"]]),
    st.sampled_from([[]] * 4 + [["--plant", "mujoco"]] * 4),
    st.lists(st.one_of(
        st.sampled_from(["--plant", "simplified", "mujoco", "--fps", "--size", "--camera", "top",
                         "track", "--no-video", "--video", "--force", "--quiet", "-x",
                         "160x120", "0", "-1", "nan", "1e9", "10x10", "--rrd"]),
        st.text(max_size=6)), max_size=4))


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=scenario_dicts(), extra=arguments,
       duration=st.sampled_from(["0.2"] * 6 + ["1"] * 3 + ["0", "-1", "nan", "0.005", "abc"]))
def test_any_scenario_and_arguments_end_in_0_1_or_2_with_a_message(tmp_path_factory, capsys,
                                                                    data, extra, duration):
    d = tmp_path_factory.mktemp("prop")
    path = d / "s.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    argv = ["run", str(path), "--duration", duration, "--out", str(d / "out"), "--no-video",
            "--no-rrd", "--no-figures", "--quiet", *extra]
    if "--video" in extra or "--rrd" in extra:   # keep the sinks cheap when they come back
        argv += ["--size", "32x32", "--fps", "2"]
    try:                           # any other exception escaping is the traceback this forbids
        code = cli.main(argv)
    except SystemExit as exc:      # argparse's --help or --version among the junk
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 1, 2), code
    if code:
        assert err.strip(), f"exit {code} without a message"
        assert "Traceback" not in err


@pytest.mark.parametrize("argv", [["--version"], ["run", "--help"]])
def test_help_and_version_exit_0(argv, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 0
