"""How far this machine's numbers are from the committed sweep rows (made on another machine).

Re-runs the transfer envelope's ``--quick`` points (with ``--convergence``) and every severity
of every fault family (``experiments/faults/sweep_*.toml``), and prints, against the committed
tables: the rows whose status, failure signal or failure time differ, and over the completed
rows the largest relative difference of a metric (values above 1e-12 in size) and the largest
absolute one of values below that. The tests' cross-machine tolerances
(``tests/helpers.py``: CROSS_MACHINE_RTOL, CROSS_MACHINE_ATOL) are set from these figures;
docs/cross_machine.md holds the measured ones.

    python experiments/platform_spread.py [--out DIR] [--only envelope|faults] [--families a,b]

About 15 minutes on 2 cores (the faults part is most of it).
"""

from __future__ import annotations

import argparse
import math
import re
import tempfile
from pathlib import Path

from snake_mj.studies.sweep import spec as sweep_spec
from snake_mj.studies.sweep.engine import run_sweep
from snake_mj.studies.sweep.table import read_table
from snake_mj.studies.sweep.task import NONDETERMINISTIC

ROOT = Path(__file__).resolve().parents[1]
SKIP = {"point", "key", "code_version", "failure", *NONDETERMINISTIC}
FLOOR = 1e-12


def _axes(row):
    return tuple(sorted((k, v) for k, v in row.items() if k.startswith("axis.")))


def compare(rows, committed, name, summary):
    ref = {(r["plant"], _axes(r)): r for r in committed}
    for row in rows:
        old = ref[(row["plant"], _axes(row))]
        s = summary.setdefault(name, {"rows": 0, "status": 0, "time_shift_s": 0.0, "rel": (0.0, ""),
                                      "abs_small": 0.0})
        s["rows"] += 1
        if any(row.get(k) != old.get(k) for k in ("status", "failure_signal")):
            s["status"] += 1
            continue
        if row.get("failure_time_s") is not None:
            s["time_shift_s"] = max(s["time_shift_s"], abs(row["failure_time_s"] - old["failure_time_s"]))
        if row["status"] != "completed":
            continue
        for k, v in row.items():
            o = old.get(k)
            if k in SKIP or not (isinstance(v, float) and isinstance(o, float)) or math.isnan(v):
                continue
            d = abs(v - o)
            if max(abs(v), abs(o)) < FLOOR:
                s["abs_small"] = max(s["abs_small"], d)
            elif d / max(abs(v), abs(o)) > s["rel"][0]:
                s["rel"] = (d / max(abs(v), abs(o)), k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="where the sweeps write (default: a temporary folder)")
    ap.add_argument("--only", choices=("envelope", "faults"), default=None)
    ap.add_argument("--families", default=None, help="fault families to run (default: all), e.g. lock,push")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="platform_spread-"))
    summary: dict = {}
    if args.only in (None, "envelope"):
        sweep = ROOT / "experiments" / "sweeps" / "transfer_envelope.toml"
        rows = run_sweep(sweep_spec.load_sweep(sweep, quick=True), out=out / "envelope", workers=2,
                         convergence=True).rows
        compare(rows, read_table(ROOT / "docs" / "envelope" / "sweep.parquet"), "envelope --quick", summary)
    if args.only in (None, "faults"):
        folder = ROOT / "experiments" / "faults"
        for path in sorted(folder.glob("sweep_*.toml")):
            family = path.stem.removeprefix("sweep_")
            if args.families and family not in args.families.split(","):
                continue
            text = re.sub(r'^scenario = "(.*)"$', lambda m: f'scenario = "{(folder / m.group(1)).as_posix()}"',
                          path.read_text(encoding="utf-8"), flags=re.M)
            (out / "faults").mkdir(parents=True, exist_ok=True)
            one = out / "faults" / f"{family}.toml"
            one.write_text(text, encoding="utf-8")
            rows = run_sweep(sweep_spec.load_sweep(one), out=out / "faults" / family, workers=2).rows
            compare(rows, read_table(ROOT / "docs" / "faults" / family / "sweep.parquet"),
                    f"faults/{family}", summary)
    print(f"{'sweep':<24} {'rows':>4} {'status≠':>7} {'Δt_fail [s]':>11} {'max rel (completed)':>20}  "
          f"{'max abs (|x| < 1e-12)':>21}  metric")
    for name, s in summary.items():
        print(f"{name:<24} {s['rows']:>4} {s['status']:>7} {s['time_shift_s']:>11.3g} {s['rel'][0]:>20.2g}  "
              f"{s['abs_small']:>21.2g}  {s['rel'][1]}")


if __name__ == "__main__":
    main()
