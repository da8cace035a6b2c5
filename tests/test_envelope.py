"""The committed transfer envelope (docs/envelope/, from experiments/sweeps/transfer_envelope.toml)
holds for this tree: its --quick points, run again here, give the committed rows; README quotes
its tables as experiments/envelope_readme.py prints them; its report's figures exist."""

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
    return (row["plant"], tuple(sorted((k, v) for k, v in row.items() if k.startswith("axis."))))


def test_committed_table_is_the_whole_sweep():
    rows = committed()
    n = sweep_spec.count(sweep_spec.load_sweep(SWEEP))
    assert len(rows) == 2 * n and {r["status"] for r in rows} <= {"completed", "failed"}
    assert all(any(k.startswith("step_error.") for k in r) for r in rows if r["plant"] == "mujoco")


@pytest.mark.slow
def test_quick_points_give_the_committed_rows(tmp_path):
    """Re-running 8 of the committed points (both plants, with --convergence) on this tree
    gives the committed rows: status and failure exactly, a failure time within one control
    period, a completed run's metrics within the spread measured between machines
    (helpers.committed_row_differences)."""
    quick = run_sweep(sweep_spec.load_sweep(SWEEP, quick=True), out=tmp_path / "q", workers=2,
                      convergence=True)
    ref = {where(r): r for r in committed()}
    assert len(quick.rows) == 16
    period = sweep_spec.load_sweep(SWEEP).base.simulation.dt
    for row in quick.rows:
        diff = committed_row_differences(row, ref[where(row)], skip=PROVENANCE, period_s=period)
        assert not diff, (where(row), diff[:5])


def test_readme_quotes_the_committed_tables():
    spec = importlib.util.spec_from_file_location("envelope_readme", ROOT / "experiments" / "envelope_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for block in mod.readme_text(committed()).split("\n\n"):
        assert block in readme, block.splitlines()[0]


def test_the_report_and_its_figures_exist():
    text = (ENVELOPE / "envelope.md").read_text(encoding="utf-8")
    figures = re.findall(r"\((figures/envelope_[^)]+)\)", text)
    assert figures and all((ENVELOPE / f).stat().st_size > 10_000 for f in figures)
    assert "envelope_step_error" in " ".join(figures)
