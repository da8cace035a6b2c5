"""A sweep's contact sheet: ``contact_sheet.png``, a grid of rendered frames of chosen points,
each captioned with its axis values and status (``snake-mj sweep ... --contact-sheet``).

The table holds metrics, not link poses, so each chosen point is simulated again (runs are
deterministic: the same run as the sweep's, up to :data:`MAX_SHEET_S`) and its last frame
drawn (:func:`~snake_mj.presentation.video.sheet.still`, the ``"top"`` camera: the whole run
and its trails). By default the points are those on either side of the failure boundary
(:func:`boundary_points`), at most :data:`MAX_SHEET_POINTS` of them.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.core.output_dir import OutputDir
from snake_mj.simulation.runner import RunFailed, simulate
from snake_mj.studies.sweep import spec as sweep_spec

log = logging.getLogger(__name__)

SHEET = "contact_sheet.png"
MAX_SHEET_POINTS = 12
"""Points drawn at most (each is simulated again)."""
MAX_SHEET_S = 60.0
"""Simulated time of a re-run at most [s] (a longer point is drawn at this time)."""
CELL = (320, 240)
"""A cell's frame size [px]."""


def _ok(row: dict[str, Any]) -> bool:
    return row.get("status") == "completed"


def boundary_points(rows: list[dict[str, Any]], axes: Sequence[str], *, plant: str,
                    limit: int = MAX_SHEET_POINTS) -> list[int]:
    """Points on either side of the failure boundary on ``plant``: for each axis, the pairs of
    points whose other axis values are equal, neighbours in this axis's values, one completed
    and one not (in point order, at most ``limit``). No boundary: the first failed and the
    first completed point (whichever exist)."""
    mine = [r for r in rows if r.get("plant") == plant]
    picked: list[int] = []
    for key in axes:
        col, others = f"axis.{key}", [f"axis.{k}" for k in axes if k != key]
        lines: dict[tuple, list[dict[str, Any]]] = {}
        for r in mine:
            lines.setdefault(tuple(repr(r.get(o)) for o in others), []).append(r)
        for line in lines.values():
            line = sorted(line, key=lambda r: (str(type(r.get(col))), r.get(col)))
            for a, b in zip(line, line[1:]):
                if _ok(a) != _ok(b):
                    picked += [p for p in (a["point"], b["point"]) if p not in picked]
    if not picked:
        picked = [r["point"] for r in (next((r for r in mine if not _ok(r)), None),
                                       next((r for r in mine if _ok(r)), None)) if r]
    return sorted(picked)[:limit]


def _lines(row: dict[str, Any] | None, point: sweep_spec.Point, plant: str,
           t_shown: float) -> tuple[list[str], bool]:
    values = ", ".join(f"{k.rsplit('.', 1)[-1]}={v:g}" if isinstance(v, float) else
                       f"{k.rsplit('.', 1)[-1]}={v}" for k, v in point.values.items())
    if row is None:
        return [f"#{point.index} {plant}: {values}", "not in the table", f"t = {t_shown:.1f} s"], True
    ok = _ok(row)
    status = "completed" if ok else f"{row.get('status')} at t = {row.get('failure_time_s') or 0:.2f} s"
    why = "" if ok else str(row.get("failure") or "")
    return [f"#{point.index} {plant}: {values}", f"{status}; frame at t = {t_shown:.1f} s", why], ok


def write_contact_sheet(spec: sweep_spec.SweepSpec, rows: list[dict[str, Any]], out: str | Path,
                        *, points: Sequence[int] | None = None, plant: str | None = None,
                        force: bool = False) -> Path:
    """Draw ``contact_sheet.png`` into the sweep directory ``out`` (beside its table, which is
    kept as it is); return its path.

    ``points``: indices to draw (default :func:`boundary_points`); ``plant``: whose runs
    (default MuJoCo when the sweep has it). Raises ConfigError for an unknown point or plant
    or more than :data:`MAX_SHEET_POINTS` points. A sweep with variants: the baseline
    variant's runs."""
    from snake_mj.presentation.video.sheet import contact_sheet, still, write_png

    plant = plant or ("mujoco" if "mujoco" in spec.plants else spec.plants[0])
    if plant not in spec.plants:
        raise cfg.ConfigError(f"plant = {plant!r}: the sweep runs {', '.join(spec.plants)}")
    base = spec.baseline   # a sweep with variants: the baseline variant's points and rows
    if base is not None:
        rows = [r for r in rows if r.get("variant") == base.name]
    by_index = {p.index: p for p in sweep_spec.points(spec, base)}
    axes = [a.key for a in spec.axes]
    chosen = list(points) if points is not None else boundary_points(rows, axes, plant=plant)
    if not chosen:
        raise cfg.ConfigError("--contact-sheet: no points to draw (the table has no rows)")
    bad = [p for p in chosen if p not in by_index]
    if bad:
        raise cfg.ConfigError(f"--contact-sheet {','.join(map(str, bad))}: no such point; the "
                              f"sweep's points are 0 .. {len(by_index) - 1}")
    if len(chosen) > MAX_SHEET_POINTS:
        raise cfg.ConfigError(f"--contact-sheet: {len(chosen)} points, at most {MAX_SHEET_POINTS}")
    row_of = {r["point"]: r for r in rows if r.get("plant") == plant}
    cells = []
    for i in chosen:
        point = by_index[i]
        duration = min(point.scenario.simulation.duration, MAX_SHEET_S)
        try:
            record = simulate(point.scenario, plant=plant, duration=duration)
        except RunFailed as exc:
            record = exc.record
        if len(record.t) == 0:
            raise cfg.ConfigError(f"point {i}: the re-run has no samples to draw")
        frame = still(record, width=CELL[0], height=CELL[1])
        cells.append((frame, *_lines(row_of.get(i), point, plant, float(record.t[-1]))))
    out_dir = OutputDir(Path(out), planned=[SHEET], force=force)
    with out_dir as stage:
        n = len(cells)
        image = contact_sheet(cells, title=f"{spec.name}: {n} point{'s' * (n != 1)} on {plant}")
        write_png(image, stage / SHEET)
        keep = [f for f in (out_dir.previous or []) if f != SHEET]
        return out_dir.commit([SHEET], keep=keep)[0]


def parse_points(text: str) -> list[int] | None:
    """``--contact-sheet``'s value: ``"boundary"`` (None: :func:`boundary_points`) or point
    indices ``"3,4,9"``; ConfigError otherwise."""
    if text == "boundary":
        return None
    try:
        return [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise cfg.ConfigError(f"--contact-sheet = {text!r}: point indices like 3,4,9") from None


def sheet_for(sweep: str | Path, out: str | Path, points: str = "boundary", *,
              quick: bool = False, force: bool = False) -> Path:
    """:func:`write_contact_sheet` of the sweep file ``sweep`` whose table is in ``out``."""
    from snake_mj.studies.sweep.table import read_table

    chosen = parse_points(points)
    spec = sweep_spec.load_sweep(sweep, quick=quick)
    table = Path(out) / "sweep.parquet"
    if not table.is_file():
        raise cfg.ConfigError(f"--out {out}: no sweep table (sweep.parquet) to choose points from")
    return write_contact_sheet(spec, read_table(table), out, points=chosen, force=force)
