"""Write the committed sweep tables again under the current table schema, from their own rows.

    python experiments/rewrite_tables.py

When the table's schema changes (its column types or order, a column's unit or meaning, the
schema version: snake_mj.studies.sweep.columns), the committed tables follow without running
their sweeps again (the envelope alone is 27 minutes on 2 cores): each is read and written back
with the same rows, the current column metadata (the axes' units from its sweep file) and the
schema version; columns that every run now writes but its rows never had are listed in its file
metadata as not measured (``snake_mj.not_measured``), never filled in. tests/test_sweep_schema.py
fails, naming this script, when a committed table's schema is not the code's.
"""

from __future__ import annotations

from pathlib import Path

from snake_mj.studies.sweep.columns import axis_columns
from snake_mj.studies.sweep.spec import load_sweep
from snake_mj.studies.sweep.table import rewrite_table

ROOT = Path(__file__).resolve().parents[1]
FAULTS = ("bias", "delay", "drop", "gain_loss", "ground", "jitter", "limp", "lock", "noise", "push",
          "quantise", "stop", "torque_limit")
COMMITTED: dict[str, str] = {
    "docs/envelope/sweep.parquet": "experiments/sweeps/transfer_envelope.toml",
    **{f"docs/faults/{f}/sweep.parquet": f"experiments/faults/sweep_{f}.toml" for f in FAULTS},
}
"""Every committed sweep table (relative to the repository) -> the sweep file that made it."""


def axes_of(table: str) -> dict[str, tuple[str, str]]:
    """The axis columns' (unit, meaning) of a committed table, from its sweep file."""
    spec = load_sweep(ROOT / COMMITTED[table])
    return axis_columns(spec.axes, spec.base)


def main() -> None:
    for table in COMMITTED:
        missing = rewrite_table(ROOT / table, axes=axes_of(table))
        print(f"{table}: rewritten" + (f"; not measured: {', '.join(missing)}" if missing else ""))


if __name__ == "__main__":
    main()
