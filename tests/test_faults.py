"""The ``[[faults]]`` configuration: parsing, the resolved TOML, every bad-entry case as a
ConfigError naming the dotted field (exit 2 from the CLI), faults that have no meaning on a
plant, and sweep axes over ``faults[i].<field>``."""

from __future__ import annotations

import tomllib

import pytest

from snake_mj.cli import main
from snake_mj.core import config as cfg
from snake_mj.core.fault_config import check_plant
from snake_mj.studies.sweep.spec import from_dict as sweep_from_dict, points


def _with(faults, **changes):
    data = cfg.to_dict(cfg.Scenario())
    data["formation"]["robots"] = [{"id": i + 1, "y_path": 1.0 - i} for i in range(3)]
    data["faults"] = faults
    for key, value in changes.items():
        section, name = key.split(".")
        data[section][name] = value
    return cfg.from_dict(data)


def test_a_fault_parses_and_round_trips_through_the_resolved_toml():
    sc = _with([{"kind": "noise", "field": "theta", "sigma": 0.05, "start_s": 5.0, "robot": 2}])
    f = sc.faults[0]
    assert (f.kind, f.field, f.sigma, f.start_s, f.end_s, f.robot) == ("noise", "theta", 0.05, 5.0, 0.0, 2)
    text = cfg.dumps_toml(sc)
    table = tomllib.loads(text)["faults"][0]
    assert set(table) == {"kind", "start_s", "end_s", "robot", "joint", "field", "sigma"}
    assert cfg.from_dict(tomllib.loads(text)) == sc


def test_a_fault_free_scenario_writes_no_faults_key():
    assert "faults" not in cfg.dumps_toml(cfg.Scenario())


BAD = [
    ("unknown kind", {"kind": "gremlin"}, "faults[0].kind"),
    ("field of another kind", {"kind": "noise", "sigma": 0.1, "periods": 3}, "faults[0].periods"),
    ("negative sigma", {"kind": "noise", "sigma": -0.1}, "faults[0].sigma"),
    ("joint out of range", {"kind": "lock", "joint": 10}, "faults[0].joint = 10: allowed range is [0, 9]"),
    ("robot out of range", {"kind": "stop", "robot": 4}, "faults[0].robot = 4: allowed range is [0, 3]"),
    ("window ends before it starts", {"kind": "bias", "value": 0.1, "start_s": 5.0, "end_s": 4.0},
     "faults[0].end_s = 4.0: must be greater than faults[0].start_s"),
    ("joint of a robot-level field", {"kind": "noise", "field": "theta", "joint": 2, "sigma": 0.1},
     "faults[0].joint"),
    ("quantise step 0", {"kind": "quantise", "field": "px"}, "faults[0].step"),
    ("jitter not below dt", {"kind": "jitter", "max_s": 0.01}, "faults[0].max_s"),
    ("jitter of one robot", {"kind": "jitter", "max_s": 0.005, "robot": 1}, "faults[0].robot"),
    ("drop probability above 1", {"kind": "drop", "probability": 1.5}, "faults[0].probability"),
    ("empty ground patch", {"kind": "ground", "x_min": 1.0, "x_max": 1.0, "y_max": 1.0, "c_t": 2.0},
     "faults[0].x_max"),
    ("ground c_n not above c_t", {"kind": "ground", "x_max": 1.0, "y_max": 1.0, "c_t": 4.0},
     "faults[0].c_n"),
    ("force and impulse", {"kind": "push", "force_x_n": 1.0, "impulse_y_ns": 1.0}, "faults[0].impulse_x_ns"),
    ("stop of every robot", {"kind": "stop"}, "faults[0].robot = 0"),
    ("unknown key", {"kind": "noise", "sigmaa": 0.1}, "faults[0].sigmaa"),
]


@pytest.mark.parametrize("entry, needle", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_entries_are_config_errors_naming_the_field(entry, needle):
    with pytest.raises(cfg.ConfigError) as info:
        _with([entry])
    assert needle in str(info.value)


def test_the_cli_exits_2_naming_the_field_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[[faults]]\nkind = "noise"\nfield = "theta"\nsigma = -0.5\n')
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--duration", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "faults[0].sigma = -0.5: allowed range is [0, inf)" in err
    assert not out.exists()


@pytest.mark.parametrize("entry", [{"kind": "limp", "joint": 3}, {"kind": "torque_limit", "limit_nm": 2.0}])
def test_actuator_torque_faults_have_no_meaning_on_the_simplified_plant(tmp_path, capsys, entry):
    sc = _with([entry])
    with pytest.raises(cfg.ConfigError, match=r"faults\[0\] \((limp|torque_limit)\): has no meaning "
                                              r"on the simplified plant"):
        check_plant(sc, "simplified")
    check_plant(sc, "mujoco")
    path = tmp_path / "limp.toml"
    path.write_text(cfg.dumps_toml(sc))
    out = tmp_path / "out"
    assert main(["run", str(path), "--plant", "simplified", "--out", str(out), "--duration", "1"]) == 2
    assert "simplified plant" in capsys.readouterr().err and not out.exists()


class _PlantWithoutFaultAPI:
    """A plant of the Plant protocol only (reset, state, step, close): no plant-side faults."""

    def __init__(self, scenario):
        from snake_mj.plants.simplified import SimplifiedPlant
        self._p = SimplifiedPlant(scenario)
        self.name = "simplified"

    time = property(lambda self: self._p.time)

    def reset(self, initial=None):
        return self._p.reset(initial)

    def state(self):
        return self._p.state()

    def step(self, command, dt):
        self._p.step(command, dt)

    def close(self):
        self._p.close()


def test_both_plants_implement_the_fault_api_and_a_plant_without_it_is_refused_naming_the_fault():
    from snake_mj.plants.base import FaultablePlant
    from snake_mj.plants.mujoco.plant import MujocoPlant
    from snake_mj.plants.simplified import SimplifiedPlant
    from snake_mj.simulation.runner import simulate
    assert issubclass(SimplifiedPlant, FaultablePlant) and issubclass(MujocoPlant, FaultablePlant)
    noise = {"kind": "noise", "field": "theta", "sigma": 0.1}
    sc = _with([noise, {"kind": "push", "robot": 2, "force_x_n": 1.0, "start_s": 0.5}])
    plant = _PlantWithoutFaultAPI(sc)
    assert not isinstance(plant, FaultablePlant)
    with pytest.raises(cfg.ConfigError, match=r"^faults\[1\] \(push\): the simplified plant "
                                              r"\(_PlantWithoutFaultAPI\) does not implement the "
                                              r"plant-side fault API \(snake_mj.plants.base.FaultablePlant"):
        simulate(sc, plant=plant, duration=0.05)
    # faults the runtime carries out itself need no fault API from the plant
    rec = simulate(_with([noise]), plant=_PlantWithoutFaultAPI(sc), duration=0.05)
    assert rec["fault_active"].all()


def test_a_ground_patch_needs_coefficients_of_the_plants_ground():
    sc = _with([{"kind": "ground", "x_max": 2.0, "y_max": 2.0, "mu_t": 0.2, "mu_n": 0.5}])
    with pytest.raises(cfg.ConfigError, match=r"faults\[0\] \(ground\).*simplified plant"):
        check_plant(sc, "simplified")
    with pytest.raises(cfg.ConfigError, match=r"mujoco.friction = 'viscous'"):
        check_plant(sc, "mujoco")
    check_plant(sc.replace(**{"mujoco.friction": "coulomb"}), "mujoco")


def _sweep(axis_key, values, faults):
    base = cfg.to_dict(_with(faults))
    return sweep_from_dict({"scenario": base, "plants": ["simplified"], "duration": 2.0,
                            "axis": [{"key": axis_key, "values": values}]})


def test_a_fault_field_is_a_sweep_axis():
    spec = _sweep("faults[1].sigma", [0.0, 0.02, 0.1],
                  [{"kind": "bias", "value": 0.1}, {"kind": "noise", "field": "theta"}])
    got = [p.scenario.faults[1].sigma for p in points(spec)]
    assert got == [0.0, 0.02, 0.1]
    assert all(p.scenario.faults[0].value == 0.1 for p in points(spec))
    assert [p.values for p in points(spec)][1] == {"faults[1].sigma": 0.02}


def test_a_sweep_axis_out_of_the_fault_list_or_range_is_named():
    with pytest.raises(cfg.ConfigError, match=r"fault 3; allowed range is \[0, 0\]"):
        _sweep("faults[3].sigma", [0.1], [{"kind": "noise"}])
    with pytest.raises(cfg.ConfigError, match=r"sweep point 1 .*faults\[0\].sigma = -1.0"):
        points(_sweep("faults[0].sigma", [0.1, -1.0], [{"kind": "noise"}]))
    with pytest.raises(cfg.ConfigError, match=r"not a scenario key"):
        _sweep("faults[0].sigmaa", [0.1], [{"kind": "noise"}])


def test_a_sweep_refuses_a_fault_without_meaning_on_one_of_its_plants():
    base = cfg.to_dict(_with([{"kind": "torque_limit", "limit_nm": 5.0}]))
    spec = sweep_from_dict({"scenario": base, "plants": ["simplified", "mujoco"], "duration": 2.0,
                            "axis": [{"key": "faults[0].limit_nm", "values": [5.0]}]})
    with pytest.raises(cfg.ConfigError, match=r"sweep point 0 .*simplified plant"):
        points(spec)


def test_every_fault_experiment_loads_and_its_sweep_resolves(experiments_dir):
    from snake_mj.studies.sweep.spec import load_sweep
    folder = experiments_dir / "faults"
    scenarios = sorted(folder.glob("[!s]*.toml")) + [folder / "stop.toml"]
    assert len(scenarios) >= 11
    for path in scenarios:
        assert len(cfg.load(path).faults) == 1, path
    for path in sorted(folder.glob("sweep_*.toml")):
        spec = load_sweep(path)
        mujoco_only = path.stem in ("sweep_limp", "sweep_torque_limit")   # no meaning on simplified
        assert spec.plants == (("mujoco",) if mujoco_only else ("simplified", "mujoco")), path
        assert len(points(spec)) >= 3, path


def test_faults_md_holds_the_robustness_table_of_the_committed_sweeps(experiments_dir):
    import importlib.util
    spec = importlib.util.spec_from_file_location("readme_table", experiments_dir / "faults" / "readme_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    doc = (experiments_dir.parent / "docs" / "faults.md").read_text(encoding="utf-8")
    assert mod.readme_text(mod.TABLES) in doc.split("\n## Robustness", 1)[1]


@pytest.mark.slow
def test_one_point_of_every_committed_fault_sweep_is_what_this_tree_gives(experiments_dir, tmp_path):
    """The robustness table is measured on this tree: the middle severity of every family's
    sweep, run again here on its plants, gives the committed rows (status and failure exactly,
    a failure time within one control period, a completed run's metrics within the spread
    measured between machines: helpers.committed_row_differences). Each row is the one a sweep
    worker computes (the sweep's planned tasks run in this process: ``execute``, what every
    worker runs; the engine and its table are tested in test_sweep_engine.py)."""
    import re

    from helpers import committed_row_differences
    from snake_mj.studies.sweep.engine import plan
    from snake_mj.studies.sweep.spec import load_sweep
    from snake_mj.studies.sweep.task import execute
    from snake_mj.studies.sweep.table import read_table
    from snake_mj.studies.sweep.task import NONDETERMINISTIC
    skip = {"point", "key", "code_version", *NONDETERMINISTIC}
    folder = experiments_dir / "faults"
    for path in sorted(folder.glob("sweep_*.toml")):
        family = path.stem.removeprefix("sweep_")
        committed = read_table(experiments_dir.parent / "docs" / "faults" / family / "sweep.parquet")
        text = path.read_text(encoding="utf-8")
        values = re.search(r"^values = \[(.*)\]$", text, re.M)
        middle = values.group(1).split(",")[len(values.group(1).split(",")) // 2].strip()
        text = text.replace(values.group(0), f"values = [{middle}]")
        text = re.sub(r'^scenario = "(.*)"$', lambda m: f'scenario = "{(folder / m.group(1)).as_posix()}"',
                      text, flags=re.M)
        one = tmp_path / f"{family}.toml"
        one.write_text(text, encoding="utf-8")
        sweep = load_sweep(one)
        rows = [execute(task) for task in plan(sweep)]
        axis = next(k for k in rows[0] if k.startswith("axis."))
        for row in rows:
            old = [r for r in committed if r["plant"] == row["plant"] and r[axis] == row[axis]]
            assert len(old) == 1, (family, row["plant"], row[axis])
            diff = committed_row_differences(row, old[0], skip=skip, period_s=sweep.base.simulation.dt)
            assert not diff, (family, row["plant"], row[axis], diff[:5])
