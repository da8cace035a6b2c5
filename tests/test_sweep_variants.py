"""Controller variants in a sweep (``[[variant]]``, docs/sweeps.md *Variants*): each
(point, variant, plant) is a task keyed by the resolved scenario, so variants that resolve to
the same run share it; rows carry a ``variant`` column; the report puts the variants side by
side; a sweep without variants writes the table and report it wrote before; resume and
replot work per variant; bad variants are exit 2 before anything runs."""

from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import pytest

from snake_mj.cli import main
from snake_mj.core.params import ConfigError
from snake_mj.studies.sweep import report as R
from snake_mj.studies.sweep import spec as S
from snake_mj.studies.sweep.engine import plan, run_sweep
from snake_mj.studies.sweep.table import read_table
from snake_mj.studies.sweep.task import NONDETERMINISTIC

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "experiments" / "paper_formation.toml"

PLAIN = """
    duration = 1.0
    plants = ["simplified"]
    [[axis]]
    key = "robot.n_links"
    values = [6, 10]
"""
VARIANTS = """
    [[variant]]
    name = "k_theta8"                       # another gain: runs of its own
    set = { "gains.k_theta" = 8.0 }
    [[variant]]
    name = "fine_step"                      # MuJoCo settings only: the baseline's simplified run
    set = { "mujoco.timestep" = 0.0005 }
    [[variant]]
    name = "as_written"                     # resolves to the baseline's scenario
    set = { "guidance.look_ahead" = 2.8 }
"""


def write(tmp_path: Path, body: str, name: str = "v") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'scenario = "{FORMATION}"\n' + textwrap.dedent(body), encoding="utf-8")
    return path


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC} for r in rows]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The plain sweep and the same sweep with variants, one local worker each."""
    tmp = tmp_path_factory.mktemp("variants")
    plain = run_sweep(S.load_sweep(write(tmp, PLAIN, "plain")), out=tmp / "plain", workers=1)
    spec = S.load_sweep(write(tmp, PLAIN + VARIANTS, "v"))
    return plain, spec, run_sweep(spec, out=tmp / "v", workers=1)


def test_the_implicit_baseline_is_the_paper_first():
    spec = S.from_dict({"scenario": str(FORMATION), "axis": [{"key": "robot.n_links", "values": [6]}],
                        "variant": [{"name": "k8", "set": {"gains": {"k_theta": 8.0}}}]})
    assert [v.name for v in spec.variants] == ["paper", "k8"] and spec.baseline.name == "paper"
    assert spec.variants[1].settings == (("gains.k_theta", 8.0),)   # nested tables flatten
    marked = S.from_dict({"scenario": str(FORMATION), "axis": [{"key": "robot.n_links", "values": [6]}],
                          "variant": [{"name": "a", "set": {"gains.k_theta": 8.0}},
                                      {"name": "b", "baseline": True}]})
    assert [v.name for v in marked.variants] == ["a", "b"] and marked.baseline.name == "b"
    plain = S.from_dict({"scenario": str(FORMATION), "axis": [{"key": "robot.n_links", "values": [6]}]})
    assert plain.variants == () and plain.baseline is None and "variants" not in S.to_dict(plain)
    assert all(t.variant is None for t in plan(plain))


def test_variants_share_runs_of_the_same_resolved_scenario(runs):
    _, spec, res = runs
    assert [(r["point"], r["variant"]) for r in res.rows] == [
        (p, v) for p in (0, 1) for v in ("paper", "k_theta8", "fine_step", "as_written")]
    assert res.ran == 4 and res.skipped == 0   # per point: paper (shared by two) and k_theta8
    by = {(r["point"], r["variant"]): r for r in res.rows}
    for p in (0, 1):
        assert by[p, "fine_step"]["key"] == by[p, "as_written"]["key"] == by[p, "paper"]["key"]
        assert by[p, "k_theta8"]["key"] != by[p, "paper"]["key"]
        assert by[p, "k_theta8"]["robot1.final.px"] != by[p, "paper"]["robot1.final.px"]
    table = read_table(res.out / "sweep.parquet")
    assert [r["variant"] for r in table] == [r["variant"] for r in res.rows]
    assert list(table[0])[:3] == ["point", "variant", "plant"]
    info = json.loads((res.out / "sweep.json").read_text())
    assert [v["name"] for v in info["variants"]] == ["paper", "k_theta8", "fine_step", "as_written"]
    assert {t["variant"] for t in info["plan"]} == {"paper", "k_theta8", "fine_step", "as_written"}


def test_a_sweep_without_variants_is_unchanged(runs):
    plain, _, res = runs
    assert all("variant" not in r for r in plain.rows)
    paper = [{k: v for k, v in r.items() if k != "variant"} for r in res.rows if r["variant"] == "paper"]
    assert comparable(paper) == comparable(plain.rows)   # same keys, same rows
    info = json.loads((plain.out / "sweep.json").read_text())
    assert "variants" not in info and all("variant" not in t for t in info["plan"])
    text = (plain.out / "envelope.md").read_text()
    assert "variant" not in text.lower()
    # the baseline's own sections are the plain sweep's (the name, the variants' lines aside)
    assert text.split("\n## Counts\n", 1)[1].split("## Figures")[0] == \
        (res.out / "envelope.md").read_text().split("\n## Counts\n", 1)[1].split("## Figures")[0]


def test_a_report_without_variants_has_no_variants_section(runs):
    plain, _, _ = runs
    info = json.loads((plain.out / "sweep.json").read_text())
    rows = read_table(plain.out / "sweep.parquet")
    assert "variants" not in info and all("variant" not in r for r in rows)
    md = R.markdown(rows, info)
    assert "## Variants" not in md and "| point | `" in md


def test_the_report_puts_the_variants_side_by_side(runs):
    _, _, res = runs
    md = (res.out / "envelope.md").read_text()
    assert "## Variants" in md and "### Counts per variant and ground" in md
    assert "| `fine_step` | `mujoco.timestep` = 0.0005 | 2 | 2 |" in md
    assert "| k_theta8 | viscous | simplified | 2 |" in md
    assert "### Failure boundary per variant" in md and "- k_theta8, simplified:" in md
    assert "### Changes against the baseline `paper`" in md
    assert "| point | variant | `robot.n_links` |" in md


def row(point, variant, ok, plant="mujoco", friction="viscous"):
    r = {"point": point, "variant": variant, "plant": plant, "axis.robot.n_links": 6 + point,
         "axis.mujoco.friction": friction, "key": f"{point}{variant}{plant}{friction}",
         "status": "completed" if ok else "failed", "completed": ok, "v_d": 0.2,
         "failure_signal": None if ok else "joint torque", "lambda_dot_burst_s": None if ok else 0.5,
         "heading_loss_s": None}
    return r


def test_changes_name_what_a_variant_fixes_and_breaks():
    sweep = {"name": "t", "plants": ["mujoco"],
             "axes": [{"key": "robot.n_links", "values": [6, 7, 8]},
                      {"key": "mujoco.friction", "values": ["viscous"]}],
             "variants": [{"name": "paper", "set": {}, "baseline": True},
                          {"name": "soft", "set": {"gains.k_theta": 8.0}, "baseline": False}]}
    rows = [row(0, "paper", False), row(1, "paper", False), row(2, "paper", True),
            row(0, "soft", True), row(1, "soft", False), row(2, "soft", False)]
    rows[4]["lambda_dot_burst_s"] = 9.0   # late, not start-up
    md = R.markdown(rows, sweep)
    assert "| soft | mujoco | fixes | 1 | 0 |" in md
    assert "| soft | mujoco | breaks | 1 | 2 |" in md
    assert "| soft | mujoco | `startup_runaway` → `late_divergence` | 1 | 1 |" in md
    assert "| paper | viscous | mujoco | 3 | 1 | 2 | 0 | 1 | 2 |" in md
    assert "- paper, mujoco: robot.n_links: does not at 7, transfers at 8" in md
    assert "- soft, mujoco: robot.n_links: transfers at 6, does not at 7" in md
    # the baseline's sections count the baseline's rows only
    assert "| mujoco | 3 | 1 | 2 | 0 | 1 | 2 |" in md.split("## Counts\n", 1)[1]


def test_resume_runs_only_the_new_variants_runs_and_replot_redraws(runs, tmp_path, monkeypatch):
    _, _, res = runs
    out = tmp_path / "v"
    shutil.copytree(res.out, out)
    more = PLAIN + VARIANTS + """
    [[variant]]
    name = "look3"
    set = { "guidance.look_ahead" = 3.0 }
"""
    spec = S.load_sweep(write(tmp_path, more, "v"))
    again = run_sweep(spec, out=out, workers=1, resume=True)
    assert again.ran == 2 and again.skipped == 4
    assert [r["variant"] for r in again.rows if r["point"] == 0] == [
        "paper", "k_theta8", "fine_step", "as_written", "look3"]
    before = (out / "envelope.md").read_text()
    assert "look3" in before
    import snake_mj.studies.sweep.task as task
    monkeypatch.setattr(task, "run_task", None)   # any simulation would fail
    (out / "envelope.md").unlink()
    assert main(["sweep", "unused.toml", "--out", str(out), "--replot", "--quiet"]) == 0
    assert (out / "envelope.md").read_text() == before


@pytest.mark.parametrize("variants, message", [
    ([{"name": "a", "set": {"gains.kk": 1.0}}], "sweep.variant[0] (a).set: 'gains.kk' is not a scenario key"),
    ([{"name": "a", "set": {"gains.k_theta": -1.0}}], "sweep.variant[0] (a): gains.k_theta = -1.0: allowed range is (0, inf)"),
    ([{"name": "a"}, {"name": "a", "set": {"model.c_n": 4.0}}], "sweep.variant[1] (a): the name is taken by sweep.variant[0]"),
    ([{"name": "paper", "set": {"model.c_n": 4.0}}], "sweep.variant[0] (paper): the name is the implicit baseline's"),
    ([{"name": "a", "set": {"robot.n_links": 4}}], "sweep.variant[0] (a).set: robot.n_links is an axis of the sweep"),
    ([{"name": "a", "sett": {}}], "sweep.variant[0] (a).sett: unknown key"),
    ([{"name": "a", "set": {"mujoco.timestep": 0.003}}], "sweep.variant[0] (a): simulation.dt = 0.01"),
])
def test_bad_variants_are_errors_naming_the_variant_and_key(variants, message):
    with pytest.raises(ConfigError) as info:
        S.from_dict({"scenario": str(FORMATION), "axis": [{"key": "robot.n_links", "values": [6]}],
                     "variant": variants})
    assert str(info.value).startswith(message), str(info.value)


def test_a_bad_variant_point_is_exit_2_before_anything_runs(tmp_path, capsys):
    body = """
        [[axis]]
        key = "robot.c_t"
        values = [1.0, 2.0]
        [[variant]]
        name = "c_n3"
        set = { "robot.c_n" = 3.0 }
        [[variant]]
        name = "c_n15"
        set = { "robot.c_n" = 1.5 }
    """
    out = tmp_path / "out"
    assert main(["sweep", str(write(tmp_path, body)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sweep variant c_n15 point 1 (robot.c_t=2): robot.c_n = 1.5: must be greater than" in err
    assert not out.exists()
    bad = body.replace('"robot.c_n" = 1.5', '"robot.cn" = 1.5')
    assert main(["sweep", str(write(tmp_path, bad)), "--out", str(out)]) == 2
    assert "sweep.variant[1] (c_n15).set: 'robot.cn' is not a scenario key" in capsys.readouterr().err
    assert not out.exists()


def test_the_contact_sheet_of_a_variant_sweep_reads_the_baseline(tmp_path):
    from snake_mj.studies.sweep.sheet import write_contact_sheet
    spec = S.load_sweep(write(tmp_path, PLAIN + VARIANTS))
    with pytest.raises(ConfigError, match=r"^--contact-sheet 99: no such point; the sweep's points are 0 .. 1$"):
        write_contact_sheet(spec, [row(0, "k_theta8", True, "simplified")], tmp_path / "out", points=[99])
    with pytest.raises(ConfigError, match="no points to draw"):   # no baseline rows
        write_contact_sheet(spec, [row(0, "k_theta8", True, "simplified")], tmp_path / "out")
