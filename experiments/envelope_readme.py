"""The transfer-envelope tables README and docs/transfer.md quote, printed from the committed
envelope sweep's table.

    python experiments/envelope_readme.py [docs/envelope/sweep.parquet]

The committed envelope (experiments/sweeps/transfer_envelope.toml) runs every point with
several controller variants: the paper's controller as written, soft starts of v_t,ref over
10 s and 20 s, and the controller believing the model calibrated on MuJoCo for the point's
robot and ground, without and with the 20 s soft start. This prints the markdown that README's
"Does the control transfer?" and docs/transfer.md's "The transfer envelope" quote (``HOMES``
says which file holds which table):

- ``variants``: MuJoCo points that transfer per variant, by ground and physics step (and the
  simplified plant's under the paper's controller, the reference), with the points that
  transfer under at least one variant;
- ``viscous`` / ``coulomb``: at c_n/c_t = 3 and 1 ms, the grid of N against v_d, each cell
  naming the variants under which MuJoCo transfers (or how the paper's run ends, when none
  does);
- ``outcomes``: how MuJoCo's runs end, per variant, over the whole grid.

tests/test_envelope.py checks that each table's home holds exactly this text, and no other
document a copy of it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from snake_mj.analysis.envelope import OUTCOMES, transfers
from snake_mj.studies.sweep.table import read_table

TABLE = Path(__file__).resolve().parents[1] / "docs" / "envelope" / "sweep.parquet"
SHORT = {"paper": "P", "soft10": "S10", "soft20": "S20", "calibrated": "C",
         "calibrated_soft20": "CS20"}
"""Each variant's short name in the grids (docs/transfer.md's legend)."""
STEP = "axis.mujoco.timestep"
GROUND = "axis.mujoco.friction"


def _variants(rows: list[dict]) -> list[str]:
    seen: dict[str, None] = {}
    for r in rows:
        seen.setdefault(r["variant"], None)
    return list(seen)


def _where(r: dict) -> tuple:
    return (r["axis.robot.n_links"], r["axis.robot.c_n"], r["axis.formation.v_d"], r[GROUND], r[STEP])


def variant_counts(rows: list[dict]) -> str:
    """Markdown: per ground and step, MuJoCo points transferring under each variant."""
    names = _variants(rows)
    head = ["ground, step", "simplified (paper)", *(f"MuJoCo {n}" for n in names), "MuJoCo, any variant"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    keys = sorted({(r[GROUND], r[STEP]) for r in rows}, key=lambda k: (k[0] != "viscous", k[1]))
    for fr, ts in keys:
        sel = [r for r in rows if (r[GROUND], r[STEP]) == (fr, ts)]
        n = len({_where(r) for r in sel})
        sim = sum(1 for r in sel if r["variant"] == "paper" and r["plant"] == "simplified" and transfers(r))
        per = [sum(1 for r in sel if r["variant"] == v and r["plant"] == "mujoco" and transfers(r))
               for v in names]
        anyv = len({_where(r) for r in sel if r["plant"] == "mujoco" and transfers(r)})
        lines.append(f"| {fr}, {ts * 1e3:g} ms | {sim} / {n} | "
                     + " | ".join(f"{c} / {n}" for c in per) + f" | {anyv} / {n} |")
    return "\n".join(lines)


def grid(rows: list[dict], *, friction: str, timestep: float, ratio: float) -> str:
    """Markdown: N (rows) against v_d (columns); a cell lists the variants under which the
    MuJoCo run transfers, or, when none does, the outcome of the paper's run."""
    names = _variants(rows)
    sel = [r for r in rows if r[GROUND] == friction and r[STEP] == timestep
           and r["axis.robot.c_n"] == ratio and r["plant"] == "mujoco"]
    ns = sorted({r["axis.robot.n_links"] for r in sel})
    vs = sorted({r["axis.formation.v_d"] for r in sel})
    by = {(r["axis.robot.n_links"], r["axis.formation.v_d"], r["variant"]): r for r in sel}
    lines = ["| N \\ v_d [m/s] | " + " | ".join(f"{v:g}" for v in vs) + " |",
             "|---|" + "---|" * len(vs)]
    for n in ns:
        cells = []
        for v in vs:
            ok = [SHORT.get(x, x) for x in names if (n, v, x) in by and transfers(by[n, v, x])]
            cells.append(" ".join(ok) if ok else f"— ({by[n, v, 'paper']['outcome']})")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def outcomes(rows: list[dict]) -> str:
    """Markdown: MuJoCo runs per outcome and variant, over the whole grid."""
    names = _variants(rows)
    mj = [r for r in rows if r["plant"] == "mujoco"]
    found = [m for m in OUTCOMES if any(r["outcome"] == m for r in mj)]
    lines = ["| outcome | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for m in found:
        lines.append(f"| `{m}` | " + " | ".join(
            str(sum(1 for r in mj if r["variant"] == v and r["outcome"] == m)) for v in names) + " |")
    return "\n".join(lines)


HOMES = {"variants": "README.md", "viscous": "docs/transfer.md", "coulomb": "docs/transfer.md",
         "outcomes": "docs/transfer.md"}
"""Each table's one home (a path from the repository root)."""


def blocks(rows: list[dict]) -> dict[str, str]:
    """Each quoted table by name (the keys of ``HOMES``), marked as its home marks it."""
    tables = {
        "variants": variant_counts(rows),
        "viscous": grid(rows, friction="viscous", timestep=0.001, ratio=3.0),
        "coulomb": grid(rows, friction="coulomb", timestep=0.001, ratio=3.0),
        "outcomes": outcomes(rows),
    }
    return {name: f"<!--envelope:{name}-->\n{table}\n<!--/envelope-->" for name, table in tables.items()}


def readme_text(rows: list[dict]) -> str:
    """Every quoted table, in order (README's first, then docs/transfer.md's)."""
    return "\n\n".join(blocks(rows).values())


if __name__ == "__main__":
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else TABLE
    sys.stdout.write(readme_text(read_table(path)) + "\n")
