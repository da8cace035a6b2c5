"""The committed transfer envelope (docs/envelope/, from experiments/sweeps/transfer_envelope.toml,
every point under each controller variant) holds for this tree: its --quick points, run again
here, give the committed rows; README and docs/transfer.md quote its tables as
experiments/envelope_readme.py prints them; its report puts the variants side by side and its figures exist."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from helpers import committed_row_differences
from snake_mj.studies.sweep import spec as sweep_spec
from snake_mj.studies.sweep.engine import run_sweep
from snake_mj.studies.sweep.table import read_table
from snake_mj.studies.sweep.task import NONDETERMINISTIC

ROOT = Path(__file__).resolve().parents[1]
ENVELOPE = ROOT / "docs" / "envelope"
SWEEP = ROOT / "experiments" / "sweeps" / "transfer_envelope.toml"
PROVENANCE = {"point", "key", "code_version", *NONDETERMINISTIC}


def committed():
    return read_table(ENVELOPE / "sweep.parquet")


def where(row):
    return (row["variant"], row["plant"],
            tuple(sorted((k, v) for k, v in row.items() if k.startswith("axis."))))


def rows_per_point(spec) -> int:
    return sum(len(v.plants or spec.plants) for v in spec.variants)


def test_committed_table_is_the_whole_sweep():
    rows = committed()
    spec = sweep_spec.load_sweep(SWEEP)
    n = sweep_spec.count(spec)
    assert [v.name for v in spec.variants] == ["paper", "soft10", "soft20", "calibrated",
                                               "calibrated_soft20"]
    assert len(rows) == rows_per_point(spec) * n
    assert {r["status"] for r in rows} <= {"completed", "failed"}
    assert len({where(r) for r in rows}) == len(rows)
    # the baseline's MuJoCo rows carry the step errors (--convergence); the others skip them
    for r in rows:
        if r["plant"] == "mujoco" and r["variant"] == "paper":
            assert r["half_step_completed"] is not None, where(r)
        elif r["plant"] == "mujoco":
            assert r["half_step_completed"] is None, where(r)
            assert all(r[k] is None for k in r if k.startswith("step_error.")), where(r)
    cal = [r for r in rows if r["variant"].startswith("calibrated")]
    assert all(r["plant"] == "mujoco" for r in cal)
    assert all(r["calibrated.c_n"] is not None for r in cal if r["outcome"] != "calibration_failed")


@pytest.mark.slow
def test_quick_points_give_the_committed_rows(tmp_path):
    """Re-running 8 of the committed points (every variant, both plants, with --convergence)
    on this tree gives the committed rows: status and failure exactly, a failure time within
    one control period, a completed run's metrics (and a calibrated variant's fitted model)
    within the spread measured between machines (helpers.committed_row_differences)."""
    spec = sweep_spec.load_sweep(SWEEP, quick=True)
    quick = run_sweep(spec, out=tmp_path / "q", workers=2, convergence=True)
    ref = {where(r): r for r in committed()}
    assert len(quick.rows) == rows_per_point(spec) * 8
    period = sweep_spec.load_sweep(SWEEP).base.simulation.dt
    for row in quick.rows:
        diff = committed_row_differences(row, ref[where(row)], skip=PROVENANCE, period_s=period)
        assert not diff, (where(row), diff[:5])


def test_readme_and_transfer_md_quote_the_committed_tables_each_in_its_one_home():
    spec = importlib.util.spec_from_file_location("envelope_readme", ROOT / "experiments" / "envelope_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    docs = {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8")
            for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}
    blocks = mod.blocks(committed())
    assert set(blocks) == set(mod.HOMES) and "README.md" in mod.HOMES.values()
    for name, block in blocks.items():
        home = mod.HOMES[name]
        assert block in docs[home], (home, block.splitlines()[0])
        table = block.split("\n", 1)[1].rsplit("\n", 1)[0]
        elsewhere = [d for d, text in docs.items() if d != home and table in text]
        assert not elsewhere, f"{name}: one home, {home}, but also in {elsewhere}"


def test_the_report_and_its_figures_exist():
    text = (ENVELOPE / "envelope.md").read_text(encoding="utf-8")
    figures = re.findall(r"\((figures/envelope_[^)]+)\)", text)
    assert figures and all((ENVELOPE / f).stat().st_size > 10_000 for f in figures)
    assert "envelope_step_error" in " ".join(figures)
    assert "## Variants" in text and "### Changes against the baseline `paper`" in text
