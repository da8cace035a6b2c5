"""Does a sweep point transfer? The criteria, judged on one row of a sweep table.

A row is the flat dictionary a sweep writes per point and plant (docs/sweeps.md, *The
table*): axis values, ``completed``, the flattened metrics.json (``robot2.mean_last_10s.vt``,
``formation.max_abs_sync_err_final``) and ``v_d``. :class:`Criteria` holds the thresholds
(a sweep file's ``[criteria]`` table); :func:`judge` says, criterion by criterion, whether a
row meets them, and :func:`summary` reduces a row to the handful of numbers the envelope
report plots. Reads rows only: nothing here runs a simulation or draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from snake_mj.core.params import param

CRITERIA = ("completed", "sync_err", "cross_track", "vt")
"""The criteria, in the order reports list them."""


@dataclass(frozen=True)
class Criteria:
    """When a point counts as transferring (each must hold; a criterion without data, e.g.
    the sync error of a single robot, is not judged)."""

    completed: bool = True
    """The run must complete (no divergence, no guard tripped)."""
    sync_err_max: float = param(0.05, unit="m", gt=0)
    """Formation synchronisation error, max over robots of |sync_err| at the end, below this."""
    cross_track_max: float = param(0.15, unit="m", gt=0)
    """Cross-track error, max over robots of |mean over the last 10 s|, below this."""
    vt_rel_max: float = param(0.05, unit="-", gt=0)
    """Tangential speed, max over robots of |mean v_t over the last 10 s - v_d| / v_d, below this."""


def _num(x: Any) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _robots(row: dict[str, Any]) -> list[int]:
    ids = set()
    for k in row:
        if k.startswith("robot") and "." in k:
            head = k.split(".", 1)[0][5:]
            if head.isdigit():
                ids.add(int(head))
    return sorted(ids)


def _max_abs(values: list[float | None]) -> float | None:
    """max |x| over the values; None when any is missing (a failed run has no statistics)."""
    if not values or any(v is None for v in values):
        return None
    return max(abs(v) for v in values)


def summary(row: dict[str, Any]) -> dict[str, float | None]:
    """The numbers the criteria judge, from one row:

    - ``sync_err`` [m]: formation.max_abs_sync_err_final (None for one robot);
    - ``cross_track`` [m]: max over robots of |mean_last_10s.cross_track|;
    - ``vt_rel`` [-]: max over robots of |mean_last_10s.vt - v_d| / v_d;
    - ``heading_rms`` [rad]: max over robots of rms_last_10s.heading_err.
    None where the row has no value (a run that failed before the statistics' window).
    """
    ids = _robots(row)
    v_d = _num(row.get("v_d"))
    ct = _max_abs([_num(row.get(f"robot{i}.mean_last_10s.cross_track")) for i in ids])
    vts = [_num(row.get(f"robot{i}.mean_last_10s.vt")) for i in ids]
    vt_rel = (_max_abs([None if v is None else (v - v_d) / v_d for v in vts])
              if v_d else None)
    heading = _max_abs([_num(row.get(f"robot{i}.rms_last_10s.heading_err")) for i in ids])
    sync = _num(row.get("formation.max_abs_sync_err_final")) if len(ids) > 1 else None
    return {"sync_err": sync, "cross_track": ct, "vt_rel": vt_rel, "heading_rms": heading}


def judge(row: dict[str, Any], criteria: Criteria = Criteria()) -> dict[str, bool | None]:
    """Each criterion of :data:`CRITERIA` on ``row``: True (met), False (missed), None (not
    judged: no data for it). A run that did not complete misses every criterion it has no
    statistics for."""
    s = summary(row)
    done = bool(row.get("completed"))

    def below(value: float | None, limit: float) -> bool | None:
        if value is None:
            return False if not done else None
        return value < limit

    single = len(_robots(row)) <= 1
    return {
        "completed": done if criteria.completed else None,
        "sync_err": None if single else below(s["sync_err"], criteria.sync_err_max),
        "cross_track": below(s["cross_track"], criteria.cross_track_max),
        "vt": below(s["vt_rel"], criteria.vt_rel_max),
    }


def transfers(row: dict[str, Any], criteria: Criteria = Criteria()) -> bool:
    """True when no judged criterion fails."""
    return all(v is not False for v in judge(row, criteria).values())


def failed_criteria(row: dict[str, Any], criteria: Criteria = Criteria()) -> list[str]:
    """The names of the criteria ``row`` misses, in :data:`CRITERIA` order."""
    return [k for k, v in judge(row, criteria).items() if v is False]
