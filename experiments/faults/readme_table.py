"""README's robustness table, from the fault sweeps' tables.

    for f in noise bias quantise delay drop jitter stop; do
        snake-mj sweep experiments/faults/sweep_$f.toml --out out/faults/$f --workers 2; done
    python experiments/faults/readme_table.py [out/faults]   # default: the committed docs/faults/

The tables README quotes are committed as docs/faults/<family>/sweep.parquet (copied from
out/faults/<family>/); tests/test_faults.py checks that README holds this script's output.

Prints markdown: one row per fault and severity with the triangle's tracking metrics on both
plants (``simplified / MuJoCo``): the largest over the three robots of the rms cross-track and
heading error over the last 10 s and of |sync_err| at the end, and whether the formation forms
(the transfer-envelope criteria of snake_mj.analysis.envelope: the run completes, |sync_err| <
0.05 m, |mean cross-track| < 0.15 m, mean v_t within 5 % of v_d); then per fault the smallest
swept severity at which it no longer forms. A failed run shows ``✗ t s`` (when it diverged).
"""

from __future__ import annotations

import sys
from pathlib import Path

from snake_mj.analysis.envelope import failed_criteria, transfers
from snake_mj.studies.sweep.table import read_table

TABLES = Path(__file__).resolve().parents[2] / "docs" / "faults"
FAMILIES = ("noise", "bias", "quantise", "delay", "drop", "jitter", "stop", "lock", "gain_loss",
            "ground", "push")
PLANTS = ("simplified", "mujoco")
SHORT = {"sync_err": "sync", "cross_track": "track", "vt": "v_t", "completed": "failed"}


def _max(row: dict, metric: str) -> float | None:
    vals = [abs(v) for k, v in row.items() if k.startswith("robot") and k.endswith(metric)
            and isinstance(v, (int, float)) and v == v]
    return max(vals) if vals else None


def _num(x: float | None, fmt: str = ".3f") -> str:
    return "–" if x is None else format(x, fmt)


def cells(row: dict | None) -> tuple[str, str, str, str]:
    """(cross-track, heading, sync, forms) of one row."""
    if row is None:
        return ("–",) * 4
    if row["status"] != "completed":
        t = row.get("failure_time_s")
        return ("–", "–", "–", f"✗ {t:.2f} s" if isinstance(t, float) else "✗")
    forms = "✓" if transfers(row) else "no (" + ", ".join(SHORT[c] for c in failed_criteria(row)) + ")"
    return (_num(_max(row, ".rms_last_10s.cross_track")), _num(_max(row, ".rms_last_10s.heading_err"), ".4f"),
            _num(_max(row, ".final.sync_err")), forms)


def family_rows(name: str, rows: list[dict]) -> tuple[list[str], dict[str, str]]:
    """Markdown rows of one family and, per plant, the smallest severity that does not form."""
    axis = next(k for k in rows[0] if k.startswith("axis.") and not k.endswith("c_n"))
    key = axis[len("axis."):]
    sev = sorted({r[axis] for r in rows})
    by = {(r[axis], r["plant"]): r for r in rows}
    lines, stops = [], {}
    for s in sev:
        per = [cells(by.get((s, p))) for p in PLANTS]
        lines.append(f"| {name} | {key} = {s:g} | " + " | ".join(
            " / ".join(c[i] for c in per) for i in range(4)) + " |")
        for p in PLANTS:
            r = by.get((s, p))
            if r is not None and p not in stops and not (r["status"] == "completed" and transfers(r)):
                stops[p] = f"{s:g}"
    return lines, stops


def readme_text(root: Path) -> str:
    head = ["| fault | severity | rms cross-track [m] | rms heading err [rad] | max abs sync err [m] "
            "| forms |", "|---|---|---|---|---|---|"]
    summary = ["| fault | stops forming at (simplified) | (MuJoCo) |", "|---|---|---|"]
    for name in FAMILIES:
        table = root / name / "sweep.parquet"
        if not table.exists():
            continue
        lines, stops = family_rows(name, read_table(table))
        head += lines
        summary.append(f"| {name} | {stops.get('simplified', 'none swept')} | "
                       f"{stops.get('mujoco', 'none swept')} |")
    return "\n".join(head) + "\n\n" + "\n".join(summary)


if __name__ == "__main__":
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else TABLES
    sys.stdout.write(readme_text(root) + "\n")
