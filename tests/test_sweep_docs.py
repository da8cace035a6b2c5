"""docs/sweeps.md holds to the code: its example sweep files load and give the points it
says, its key tables list exactly the keys the reader accepts, with the defaults the code
has, and the error messages it quotes are the ones the code raises."""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import pytest

from snake_mj.analysis.envelope import Criteria
from snake_mj.core.params import ConfigError
from snake_mj.studies.sweep import spec as S

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")


def blocks(lang: str) -> list[str]:
    """The text of the doc's fenced blocks opened with ```` ```lang ```` ('' for plain ones)."""
    out, current, keep = [], None, False
    for line in DOC.splitlines():
        if line.startswith("```"):
            if current is None:
                current, keep = [], line[3:].strip() == lang
            else:
                if keep:
                    out.append("\n".join(current) + "\n")
                current = None
        elif current is not None:
            current.append(line)
    return out


def examples() -> dict[str, str]:
    """The doc's sweep files: TOML blocks whose first line is ``# sweeps/NAME.toml...``."""
    out = {}
    for block in blocks("toml"):
        m = re.match(r"# sweeps/(\w+)\.toml", block)
        if m:
            out[m[1]] = block
    return out


@pytest.fixture()
def load(tmp_path):
    """Write a doc example as tmp/sweeps/NAME.toml beside a copy of experiments/ and load it."""
    for f in ("paper_formation.toml", "paper_single.toml"):
        shutil.copy(ROOT / "experiments" / f, tmp_path / f)

    def _load(name: str) -> S.SweepSpec:
        path = tmp_path / "sweeps" / f"{name}.toml"
        path.parent.mkdir(exist_ok=True)
        path.write_text(examples()[name], encoding="utf-8")
        return S.load_sweep(path)
    return _load


def test_the_doc_has_its_examples():
    assert set(examples()) == {"friction_grid", "start_offset", "servo_grid", "envelope_lhs", "start_pose",
                               "gain_variants"}


def test_gain_variants(load):
    from snake_mj.studies.sweep.engine import plan
    sp = load("gain_variants")
    assert [v.name for v in sp.variants] == ["paper", "k_theta_high", "look_far", "fine_step"]
    assert sp.baseline.name == "paper"
    tasks = plan(sp)
    assert len(tasks) == 24 and len({t.key for t in tasks}) == 21
    assert "3 points × 4 variants × 2 plants = 24 tasks and 21 runs" in DOC
    far = [p.scenario for p in S.points(sp, sp.variants[2])]
    assert all(sc.guidance.look_ahead == 4.0 for sc in far)


def test_friction_grid(load):
    sp = load("friction_grid")
    pts = S.points(sp)
    assert len(pts) == 9 and "3 × 3 = 9 points" in DOC and sp.plants == ("simplified", "mujoco")
    assert sorted({p.values["robot.c_n"] for p in pts}) == [1.5, 3.0, 4.5]
    assert all(p.scenario.robot.c_n == p.values["robot.c_n"] * p.scenario.robot.c_t for p in pts)
    assert all(p.scenario.simulation.duration == 30.0 for p in pts)


def test_start_offset(load):
    pts = S.points(load("start_offset"))
    assert len(pts) == 3 and "(3 points: at factor 0.5 the robots start at y = 0.5, 0, −0.5.)" in DOC
    assert [r.y0 for r in pts[1].scenario.formation.robots] == [0.5, 0.0, -0.5]


def test_servo_grid(load):
    sp = load("servo_grid")
    pts = S.points(sp)
    assert len(pts) == 9 and sp.plants == ("mujoco",) and "(3 × 3 = 9 points,\nMuJoCo only)" in DOC
    assert all(p.scenario.mujoco.actuation == "servo" for p in pts)
    pairs = {(p.scenario.mujoco.servo_kp, p.scenario.mujoco.servo_kd) for p in pts}
    assert pairs == {(1000.0, 10.0), (3000.0, 20.0), (9000.0, 40.0)}


def test_envelope_lhs(load):
    sp = load("envelope_lhs")
    pts = S.points(sp)
    assert len(pts) == 64 and sp.design == S.Design("lhs", 64, 1)
    assert [p.values for p in S.points(load("envelope_lhs"))] == [p.values for p in pts]
    n_links = [p.scenario.robot.n_links for p in pts]
    assert set(n_links) == set(range(6, 13)) and "rounded: 6..12 links" in DOC
    refs = [p.values["guidance.reference_derivatives"] for p in pts]
    assert refs.count("filter") == refs.count("model") == 32 and "32 points each" in DOC
    factors = [p.values["robot.c_n"] for p in pts]
    assert min(factors) >= 1.5 and max(factors) < 6.0


def test_start_pose(load):
    pts = S.points(load("start_pose"))
    assert len(pts) == 15 and "(5 × 3 = 15 points)" in DOC
    assert sorted({p.values["formation.robots[2].theta0_deg"] for p in pts}) == [-30, -15, 0, 15, 30]


def _table(heading: str) -> dict[str, list[str]]:
    """The first table under ``heading``: each `key` of a row's first cell -> the row's cells."""
    lines = DOC.split(f"\n{heading}\n", 1)[1].splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = {}
    for line in lines[first:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        for key in re.findall(r"`\[*(\w+)\]*`", cells[0]):
            rows[key] = cells
    return rows


def test_key_tables_list_exactly_the_keys_the_reader_takes():
    assert set(_table("## The file")) == S._TOP_KEYS
    assert set(_table("### `[[axis]]`")) == S._AXIS_KEYS
    from snake_mj.studies.sweep.variants import _VARIANT_KEYS
    assert set(_table("### `[[variant]]`")) == _VARIANT_KEYS
    assert set(_table("### `[design]`")) == {f.name for f in dataclasses.fields(S.Design)}
    criteria = _table("### `[criteria]`")
    assert set(criteria) == {f.name for f in dataclasses.fields(Criteria)}
    for f in dataclasses.fields(Criteria):
        assert criteria[f.name][2] == str(f.default).lower(), f.name
    assert str(S.MAX_POINTS) in _table("### `[design]`")["size"][1].replace(" ", "")
    assert "100 000 points" in DOC and S.MAX_POINTS == 100_000


def test_the_quoted_errors_are_the_codes():
    quoted = [line for block in blocks("") for line in block.splitlines()]
    from snake_mj.studies.sweep.engine import plan
    formation = str(ROOT / "experiments" / "paper_formation.toml")
    n_links = [{"key": "robot.n_links", "values": [6]}]
    cases = [
        [{"key": "robot.nlinks", "values": [4]}],
        {"design": {"kind": "lhs", "size": 8}, "axis": [{"key": "gains.k_p", "low": 0.0, "high": 50.0, "log": True}]},
        [{"key": "formation.robots[4].x0", "values": [1.0]}],
        [{"key": "robot.c_t", "values": [1.0, 2.0], "group": "f"}, {"key": "robot.c_n", "values": [3.0], "group": "f"}],
        [{"key": "robot.c_t", "range": {"start": 0, "stop": 1, "num": 1000}},
         {"key": "gains.k_p", "range": {"start": 0, "stop": 1, "num": 1000}}],
        [{"key": "robot.n_links", "values": [10, 1]}],
        [{"key": "robot.c_t", "values": [1.0, 2.0]}, {"key": "robot.c_n", "values": [3.0, 0.8], "scale_of": "robot.c_t"}],
        [{"key": "mujoco.timestep", "values": [0.001, 0.003]}],
        {"axis": n_links, "variant": [{"name": "soft", "set": {"gains.kk": 1.0}}]},
        {"axis": n_links, "variant": [{"name": "soft", "set": {"gains.k_theta": -1.0}}]},
        {"axis": n_links, "variant": [{"name": "soft", "set": {"gains.k_theta": 0.5}},
                                      {"name": "soft", "set": {"model.c_n": 4.0}}]},
        {"axis": [{"key": "robot.c_t", "values": [1.0, 2.0]}],
         "variant": [{"name": "cn15", "set": {"robot.c_n": 1.5}}]},
    ]
    got = []
    for case in cases:
        data = {"scenario": formation, **(case if isinstance(case, dict) else {"axis": case})}
        with pytest.raises(ConfigError) as info:
            plan(S.from_dict(data))
        got.append(str(info.value))
    assert quoted == got


def test_halves_round_to_even_as_the_doc_says():
    sp = S.from_dict({"axis": [{"key": "robot.n_links", "values": [4.4, 4.5, 7.6, 5.5]}]})
    assert [p.scenario.robot.n_links for p in S.points(sp)] == [4, 4, 8, 6]
    assert "(4.4 → 4, 4.5 → 4, 7.6 → 8)" in DOC
