"""README's transfer-envelope tables, from the committed envelope sweep's table.

    python experiments/envelope_readme.py [docs/envelope/sweep.parquet]

Prints the markdown that README's "The transfer envelope" section quotes: for each ground
(viscous, Coulomb) at the 1 ms physics step and c_n / c_t = 3, the grid of N against v_d
with what happened on each plant; then one line per other slice. A cell is ``✓`` (the point
transfers), ``✗ 0.67 s`` (the run failed then; the signal is in the table) or the criteria a
completed run misses. tests/test_envelope.py checks that README holds exactly this text.
"""

from __future__ import annotations

import sys
from pathlib import Path

from snake_mj.analysis.envelope import failed_criteria, transfers
from snake_mj.studies.sweep.table import read_table

TABLE = Path(__file__).resolve().parents[1] / "docs" / "envelope" / "sweep.parquet"
SHORT = {"sync_err": "sync", "cross_track": "track", "vt": "v_t", "completed": "failed"}


def cell(row: dict) -> str:
    """What one row says, in a few characters."""
    if row["status"] == "failed":
        return f"✗ {row['failure_time_s']:.2f} s"
    if row["status"] == "error":
        return "error"
    if transfers(row):
        return "✓"
    return "misses " + ", ".join(SHORT[c] for c in failed_criteria(row))


def grid(rows: list[dict], *, friction: str, timestep: float, ratio: float) -> str:
    """Markdown: N (rows) against v_d (columns), 'simplified / MuJoCo' per cell."""
    sel = [r for r in rows if r["axis.mujoco.friction"] == friction
           and r["axis.mujoco.timestep"] == timestep and r["axis.robot.c_n"] == ratio]
    ns = sorted({r["axis.robot.n_links"] for r in sel})
    vs = sorted({r["axis.formation.v_d"] for r in sel})
    by = {(r["axis.robot.n_links"], r["axis.formation.v_d"], r["plant"]): r for r in sel}
    lines = ["| N \\ v_d [m/s] | " + " | ".join(f"{v:g}" for v in vs) + " |",
             "|---|" + "---|" * len(vs)]
    for n in ns:
        cells = [f"{cell(by[n, v, 'simplified'])} / {cell(by[n, v, 'mujoco'])}" for v in vs]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def counts(rows: list[dict]) -> str:
    """Markdown: points transferring per plant, by ground and step (all N, c_n/c_t, v_d)."""
    lines = ["| ground, step | simplified | MuJoCo | both |", "|---|---:|---:|---:|"]
    keys = sorted({(r["axis.mujoco.friction"], r["axis.mujoco.timestep"]) for r in rows},
                  key=lambda k: (k[0] != "viscous", k[1]))
    for fr, ts in keys:
        sel = [r for r in rows if (r["axis.mujoco.friction"], r["axis.mujoco.timestep"]) == (fr, ts)]
        ok = {p: {r["point"] for r in sel if r["plant"] == p and transfers(r)}
              for p in ("simplified", "mujoco")}
        n = len({r["point"] for r in sel})
        lines.append(f"| {fr}, {ts * 1e3:g} ms | {len(ok['simplified'])} / {n} | "
                     f"{len(ok['mujoco'])} / {n} | {len(ok['simplified'] & ok['mujoco'])} / {n} |")
    return "\n".join(lines)


def readme_text(rows: list[dict]) -> str:
    """Everything README quotes, in order."""
    return "\n\n".join([
        "<!--envelope:counts-->\n" + counts(rows) + "\n<!--/envelope-->",
        "<!--envelope:viscous-->\n" + grid(rows, friction="viscous", timestep=0.001, ratio=3.0)
        + "\n<!--/envelope-->",
        "<!--envelope:coulomb-->\n" + grid(rows, friction="coulomb", timestep=0.001, ratio=3.0)
        + "\n<!--/envelope-->",
    ])


if __name__ == "__main__":
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else TABLE
    sys.stdout.write(readme_text(read_table(path)) + "\n")
