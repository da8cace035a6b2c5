"""The robustness table of docs/faults.md (*Robustness*), from the fault sweeps' tables.

    for f in noise bias quantise delay drop jitter stop lock gain_loss ground push limp torque_limit; do
        snake-mj sweep experiments/faults/sweep_$f.toml --out out/faults/$f --workers 2; done
    python experiments/faults/readme_table.py [out/faults]   # default: the committed docs/faults/

The tables it quotes are committed as docs/faults/<family>/sweep.parquet (copied from
out/faults/<family>/); tests/test_faults.py checks that docs/faults.md holds this script's output.

Prints markdown: one row per fault and severity with the triangle's tracking metrics on both
plants (``simplified / MuJoCo``): the largest over the three robots of the rms cross-track and
heading error over the last 10 s and of |sync_err| at the end, and whether the formation forms
(the transfer-envelope criteria of snake_mj.analysis.envelope: the run completes, |sync_err| <
0.05 m, |mean cross-track| < 0.15 m, mean v_t within 5 % of v_d); then per fault the mildest
swept severity at which it no longer forms (rows run from mild to severe: a gain or a torque
limit is more severe the smaller it is), or, where the swept field is a joint, every joint at
which it does not form. A failed run shows ``✗ t s`` (when it diverged). A family swept on MuJoCo
only (limp, torque_limit: no meaning on the simplified model) says so in the simplified column.
"""

from __future__ import annotations

import sys
from pathlib import Path

from snake_mj.analysis.envelope import failed_criteria, transfers
from snake_mj.studies.sweep.table import read_table

TABLES = Path(__file__).resolve().parents[2] / "docs" / "faults"
FAMILIES = ("noise", "bias", "quantise", "delay", "drop", "jitter", "stop", "lock", "gain_loss",
            "ground", "push", "limp", "torque_limit")
MUJOCO_ONLY = ("limp", "torque_limit")     # no joint torques in the simplified model
SMALLER_IS_SEVERE = ("gain", "limit_nm")   # fields whose severity grows as they shrink
NO_MEANING = "—, no meaning"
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
    """Markdown rows of one family (mild to severe) and, per plant, the mildest severity that
    does not form (a joint axis: every joint that does not form; "none swept" if all form)."""
    axis = next(k for k in rows[0] if k.startswith("axis.") and not k.endswith("c_n"))
    key = axis[len("axis."):]
    field = key.rsplit(".", 1)[-1]
    sev = sorted({r[axis] for r in rows}, reverse=field in SMALLER_IS_SEVERE)
    by = {(r[axis], r["plant"]): r for r in rows}
    lines, fails = [], {p: [] for p in PLANTS}
    for s in sev:
        per = [cells(by.get((s, p))) for p in PLANTS]
        lines.append(f"| {name} | {key} = {s:g} | " + " | ".join(
            " / ".join(c[i] for c in per) for i in range(4)) + " |")
        for p in PLANTS:
            r = by.get((s, p))
            if r is not None and not (r["status"] == "completed" and transfers(r)):
                fails[p].append(f"{s:g}")
    stops = {p: ("joints " + ", ".join(f) if field == "joint" else f[0])
             for p, f in fails.items() if f}
    if name in MUJOCO_ONLY:
        stops["simplified"] = NO_MEANING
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
