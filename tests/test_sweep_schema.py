"""The sweep table's schema: every column a run writes is declared once with its unit and
meaning (studies.sweep.columns), sweep.parquet carries them and the schema version as Parquet
metadata, docs/sweeps.md's column table is generated from the declaration, and every committed
sweep table has the code's schema (experiments/rewrite_tables.py writes them again)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from snake_mj.core import config as cfg
from snake_mj.studies.sweep import columns
from snake_mj.studies.sweep.table import (column_type, ordered_columns, read_schema, read_table,
                                          write_tables)
from snake_mj.studies.sweep.task import Task, run_task

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
CONDITIONAL = ("variant", "axis.", "half_step_", "step_error.", "calibrated.")
"""Columns a row has only in some sweeps (variants, axes, --convergence, calibrated variants)."""


def _rewrite_tables():
    spec = importlib.util.spec_from_file_location("rewrite_tables",
                                                  ROOT / "experiments" / "rewrite_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def run_rows():
    """Real rows of this tree: the paper's three robots for 0.1 s on each plant, MuJoCo's with
    the half-step run (--convergence), as a worker makes them."""
    sc = cfg.load(ROOT / "experiments" / "paper_formation.toml").replace(
        **{"simulation.duration": 0.1})
    return [run_task(Task.make(0, plant, sc, {"formation.v_d": sc.formation.v_d},
                               convergence=plant == "mujoco"))
            for plant in ("simplified", "mujoco")]


def test_the_doc_table_is_generated_from_the_declaration():
    assert columns.markdown() in DOC, ("docs/sweeps.md's column table is not the declaration's: "
                                       "paste snake_mj.studies.sweep.columns.markdown() there")


def test_every_column_a_run_writes_is_declared_and_every_run_has_the_required_ones(run_rows):
    for row in run_rows:
        assert row["status"] == "completed", row["failure"]
        undeclared = [c for c in row if columns.describe(c)[1] == columns.NOT_DECLARED
                      and not c.startswith("axis.")]
        assert not undeclared
        always = [c for c in row if not c.startswith(CONDITIONAL)]
        assert sorted(always) == sorted(columns.required(row))   # the declaration's every_run
    assert any(c.startswith("step_error.") for c in run_rows[1])   # the conditional ones, too
    assert "half_step_completed" in run_rows[1]


def test_sweep_parquet_carries_units_meanings_and_the_schema_version(run_rows, tmp_path):
    axes = {"axis.formation.v_d": ("m/s", "the value of formation.v_d at the point")}
    write_tables(run_rows, tmp_path / "sweep.parquet", tmp_path / "sweep.csv", axes=axes)
    version, units, not_measured = read_schema(tmp_path / "sweep.parquet")
    assert version == columns.SCHEMA_VERSION and not_measured == []
    assert units["axis.formation.v_d"] == axes["axis.formation.v_d"]
    assert units["wall_s"] == ("s", "wall time of the run")
    assert units["robot2.final.vt"] == ("m/s", "robot 2: the last sample of tangential velocity v_t")
    assert units["robot1.rms_last_10s.heading_err"][0] == "rad"
    assert units["step_error.robot3.final.px"][0] == "m"
    assert all(u and m for c, (u, m) in units.items()), [c for c, (u, m) in units.items() if not u]
    field = pq.read_schema(tmp_path / "sweep.parquet").field("cpu_s")   # as any reader sees it
    assert field.metadata[b"unit"] == b"s"


@pytest.mark.parametrize("table", list(_rewrite_tables().COMMITTED))
def test_a_committed_table_has_the_codes_schema(table):
    """Types, order, every column's unit and meaning and the schema version are what this code
    writes; each column every run has is there or listed as not measured (rows older than it).
    Regenerate with `python experiments/rewrite_tables.py` (no sweep runs again)."""
    path = ROOT / table
    hint = f"{table}: run `python experiments/rewrite_tables.py`"
    version, units, not_measured = read_schema(path)
    assert version == columns.SCHEMA_VERSION, hint
    schema = pq.read_schema(path)
    names = schema.names
    assert names == ordered_columns([dict.fromkeys(names)]), hint
    for f in schema:
        if not f.name.startswith("axis."):
            assert f.type == column_type(f.name, []), (hint, f.name)
    axes = _rewrite_tables().axes_of(table)
    assert {c for c in names if c.startswith("axis.")} == set(axes)
    assert units == {c: columns.describe(c, axes) for c in names}, hint
    assert not set(not_measured) & set(names)
    assert set(columns.required(names)) <= set(names) | set(not_measured), hint


def test_every_committed_sweep_table_is_listed():
    found = {p.relative_to(ROOT).as_posix() for d in ("docs", "experiments")
             for p in (ROOT / d).rglob("sweep.parquet")}
    assert found == set(_rewrite_tables().COMMITTED)


def test_rewriting_keeps_the_rows(tmp_path):
    """A table rewritten under the current schema holds the same rows; columns it never had
    stay absent, listed as not measured."""
    import shutil

    from snake_mj.studies.sweep.table import rewrite_table
    old = tmp_path / "sweep.parquet"
    shutil.copy(ROOT / "docs" / "faults" / "limp" / "sweep.parquet", old)
    rows = read_table(old)
    table = pq.read_table(old).drop_columns(["cpu_s"]).replace_schema_metadata(None)
    pq.write_table(table, old)   # as an older code wrote it: no cpu_s, no metadata
    assert read_schema(old)[0] == 1
    missing = rewrite_table(old, axes=_rewrite_tables().axes_of("docs/faults/limp/sweep.parquet"))
    assert "cpu_s" in missing
    assert read_table(old) == [{k: v for k, v in r.items() if k != "cpu_s"} for r in rows]
    version, _, not_measured = read_schema(old)
    assert version == columns.SCHEMA_VERSION and not_measured == missing
    assert b"not measured" in pq.read_schema(old).metadata[columns.META_NOTE]
