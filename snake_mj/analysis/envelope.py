"""Does a sweep point transfer? The criteria, judged on one row of a sweep table.

A row is the flat dictionary a sweep writes per point and plant (docs/sweeps.md, *The
table*): axis values, ``completed``, the flattened metrics.json (``robot2.mean_last_10s.vt``,
``formation.max_abs_sync_err_final``) and ``v_d``. :class:`Criteria` holds the thresholds
(a sweep file's ``[criteria]`` table); :func:`judge` says, criterion by criterion, whether a
row meets them, and :func:`summary` reduces a row to the handful of numbers the envelope
report plots. On a whole table: :func:`gaps` (MuJoCo - simplified per point),
:func:`summary_step_error` (the physics-step error of those numbers, from ``step_error.*``),
:class:`Levels` (an axis's distinct values, or bins of them), :func:`along` and
:func:`boundaries` (where transfer flips along an axis, the other axes held), :func:`grid`
and :func:`flip_edges` (two axes as a map and its failure boundary). Reads rows only:
nothing here runs a simulation or draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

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


# --------------------------------------------------------------------------------------------
# The outcome of a run: transfers, the first criterion it misses, or how it failed
# --------------------------------------------------------------------------------------------

LAMBDA_DOT_BURST = 60.0
"""[rad/s] A λ̇ burst: |λ̇| of any robot above this. Measured on MuJoCo (triangle, viscous):
the start-up peak of a run that transfers is 13–42 rad/s; each run seen diverging through the
speed loop passed 60 rad/s and reached 86–299 rad/s at the torque guard
(docs/transfer_envelope.md, *Outcomes*)."""
HEADING_LOSS = math.pi / 2
"""[rad] Heading loss: |θ − θ_ref| of any robot above this (the snake points across or
against its path). No measured runaway passed it before its λ̇ burst; the runs that lost the
heading passed it 0.2–1.2 s before the failure and reached 2.3–22 rad."""
STARTUP_S = 2.0
"""[s] A λ̇ burst at or before this time is the start-up runaway, a later one a late
divergence. Measured bursts: 0.10–1.33 s (start-up), 4.38–17.8 s (late). In the committed
envelope 283 of the 305 MuJoCo failures that end with every |θ| < 1 rad fail by 1.5 s, 5 more
by 2 s, the other 17 between 2.0 and 17.8 s."""
EVIDENCE = ("lambda_dot_burst_s", "heading_loss_s")
"""The record's evidence :func:`outcome` reads (metrics.json keys and sweep-table columns):
the first time [s] |λ̇| > LAMBDA_DOT_BURST and |θ − θ_ref| > HEADING_LOSS (any robot), None
if never (snake_mj.analysis.metrics.outcome_evidence)."""
OUTCOMES = {
    "transfers": "completed and meets every criterion",
    "misses_sync": "completed; the first criterion it misses is sync_err",
    "misses_cross_track": "completed; the first criterion it misses is cross_track",
    "misses_speed": "completed; the first criterion it misses is vt (the speed)",
    "heading_loss": "failed; |θ − θ_ref| passed HEADING_LOSS before any λ̇ burst",
    "startup_runaway": "failed; λ̇ burst (|λ̇| > LAMBDA_DOT_BURST) by STARTUP_S, heading kept until then",
    "late_divergence": "failed; λ̇ burst after STARTUP_S, heading kept until then",
    "simplified_diverged": "failed on the simplified plant: its own state diverged",
    "calibration_failed": "not run: the point's calibration (a calibrated sweep variant) failed",
    "diverged": "failed (a divergence guard) with neither a λ̇ burst nor a heading loss",
    "exception": "failed: the controller or the plant raised",
    "interrupted": "stopped by the user",
    "error": "no result (the sweep's worker could not run it)",
}
"""Every outcome :func:`outcome` gives, with its meaning, in the order reports list them."""
_MISSES = {"sync_err": "misses_sync", "cross_track": "misses_cross_track", "vt": "misses_speed"}


def outcome(row: dict[str, Any], criteria: Criteria = Criteria()) -> str | None:
    """The outcome of the run of ``row`` (a sweep row, or metrics.json flattened with its
    ``completed``, ``plant``, ``failure_signal``, ``v_d`` and :data:`EVIDENCE`), one of
    :data:`OUTCOMES`:

    - ``error``: an error row (status ``error``);
    - completed: ``transfers``, else the first criterion of :data:`CRITERIA` it misses;
    - failed: ``interrupted``; ``exception`` (failure signal ``exception (...)`` or
      ``controller signals``); ``simplified_diverged`` (signal ``simplified state``);
      ``calibration_failed`` (signal ``calibration``: a calibrated variant's point not run); else
      from the evidence: ``heading_loss`` when |θ − θ_ref| passed HEADING_LOSS before (or
      without) a λ̇ burst, ``startup_runaway`` for a burst at t ≤ STARTUP_S,
      ``late_divergence`` for a later one, ``diverged`` for neither.

    None where the row cannot say: a failed run of a table written before the evidence
    columns existed (no ``lambda_dot_burst_s`` column)."""
    if text(row.get("status")) == "error":
        return "error"
    if completed(row):
        missed = failed_criteria(row, criteria)
        return _MISSES[missed[0]] if missed else "transfers"
    sig = text(row.get("failure_signal")) or ""
    if sig == "interrupted":
        return "interrupted"
    if sig.startswith("exception") or sig == "controller signals":
        return "exception"
    if sig == "simplified state":
        return "simplified_diverged"
    if sig == "calibration":
        return "calibration_failed"
    if not all(k in row for k in EVIDENCE):
        return None
    burst, heading = _num(row.get("lambda_dot_burst_s")), _num(row.get("heading_loss_s"))
    if heading is not None and (burst is None or heading < burst):
        return "heading_loss"
    if burst is None:
        return "diverged"
    return "startup_runaway" if burst <= STARTUP_S + 1e-9 else "late_divergence"


# --------------------------------------------------------------------------------------------
# A whole table: rows by point, transfer gaps, step errors
# --------------------------------------------------------------------------------------------

SUMMARY = ("sync_err", "cross_track", "vt_rel", "heading_rms")
"""The quantities of :func:`summary`, in the order reports list them."""
SUMMARY_UNITS = {"sync_err": "m", "cross_track": "m", "vt_rel": "-", "heading_rms": "rad"}
LIMITS = {"sync_err": "sync_err_max", "cross_track": "cross_track_max", "vt_rel": "vt_rel_max"}
"""The :class:`Criteria` field that bounds each summary quantity (heading_rms has none)."""


def text(x: Any) -> str | None:
    """A text cell as str, None for a missing one (None or NaN, as a table reader gives it)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return None
    return str(x)


def completed(row: dict[str, Any]) -> bool:
    """Whether the run completed (``completed`` may be a numpy bool or missing)."""
    v = row.get("completed")
    return bool(v) if v is not None and not (isinstance(v, float) and math.isnan(v)) else False


def verdict(row: dict[str, Any], criteria: Criteria = Criteria()) -> bool | None:
    """:func:`transfers`, or None for an ``error`` row (the worker gave no result: no evidence
    either way)."""
    if text(row.get("status")) == "error":
        return None
    return transfers(row, criteria)


def by_point(rows: list[dict[str, Any]]) -> dict[int, dict[str, dict[str, Any]]]:
    """``{point: {plant: row}}`` in point order (a later row of the same point and plant, e.g.
    one run again on resume, replaces an earlier one)."""
    out: dict[int, dict[str, dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(int(r["point"]), {})[str(r["plant"])] = r
    return dict(sorted(out.items()))


def gap(simplified: dict[str, Any], mujoco: dict[str, Any]) -> dict[str, float | None]:
    """Transfer gap of each :data:`SUMMARY` quantity: MuJoCo - simplified (None where either
    run has no value, and where either did not complete: a failed run's statistics describe
    its divergence, not the controller)."""
    if not (simplified.get("completed") and mujoco.get("completed")):
        return dict.fromkeys(SUMMARY)
    a, b = summary(simplified), summary(mujoco)
    return {k: (b[k] - a[k] if a[k] is not None and b[k] is not None else None) for k in SUMMARY}


def gaps(rows: list[dict[str, Any]]) -> dict[int, dict[str, float | None]]:
    """:func:`gap` of every point that has both plants' rows."""
    return {p: gap(by["simplified"], by["mujoco"]) for p, by in by_point(rows).items()
            if "simplified" in by and "mujoco" in by}


def has_step_errors(rows: list[dict[str, Any]]) -> bool:
    """Whether any row carries ``step_error.*`` columns (a sweep run with --convergence)."""
    return any(k.startswith("step_error.") for r in rows for k in r)


def summary_step_error(row: dict[str, Any]) -> dict[str, float | None] | None:
    """Physics-step error of each :data:`SUMMARY` quantity: ``summary(row) - summary(row*)``
    where ``row*`` holds the Richardson estimates ``m* = m - step_error.m`` of every metric.
    None when the row has no step_error columns; a quantity is None where a metric it reads
    has no estimate, and every quantity when the run failed at either step."""
    keys = [k[len("step_error."):] for k in row if k.startswith("step_error.")]
    if not keys:
        return None
    if not (row.get("completed") and row.get("half_step_completed")):
        return dict.fromkeys(SUMMARY)   # no estimate from a run that failed at either step
    star = dict(row)
    for k in keys:
        m, e = _num(row.get(k)), _num(row.get(f"step_error.{k}"))
        star[k] = m - e if m is not None and e is not None else None
    a, b = summary(row), summary(star)
    return {k: (a[k] - b[k] if a[k] is not None and b[k] is not None else None) for k in SUMMARY}


# --------------------------------------------------------------------------------------------
# Axis levels, and where transfer flips along an axis or across a map of two
# --------------------------------------------------------------------------------------------

MAX_LEVELS = 12
"""An axis with more distinct numeric values than this (a random or lhs design) is binned."""
BINS = 8
"""Number of equal-width bins (in log when the axis is log) of a binned axis."""


def _canon(v: Any) -> Any:
    """An axis value as a comparable key: numbers to 12 significant digits, text as str."""
    if isinstance(v, (bool, np.bool_, str)):
        return str(v)
    f = _num(v)
    return float(f"{f:.12g}") if f is not None else str(v)


def _is_number(v: Any) -> bool:
    return not isinstance(v, (bool, np.bool_, str)) and _num(v) is not None


@dataclass(frozen=True)
class Levels:
    """The distinct values of one axis in order (categorical: as declared, else as first
    seen; numeric: ascending), or ``edges`` of bins when there are more than MAX_LEVELS.

    ``positions``: where each level sits on a plot's axis (the value, the bin centre, or the
    index for a categorical axis); ``label``: the axis's label for figures and tables."""

    key: str
    labels: tuple[str, ...]
    positions: tuple[float, ...]
    categorical: bool
    edges: tuple[float, ...] | None = None
    log: bool = False
    label: str = ""
    keys: tuple[Any, ...] = ()

    @property
    def column(self) -> str:
        return f"axis.{self.key}"

    def __len__(self) -> int:
        return len(self.labels)

    def index(self, value: Any) -> int | None:
        """The level of an axis value (None for a value of no level, or a missing one)."""
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return None
        if self.edges is None:
            c = _canon(value)
            return self.keys.index(c) if c in self.keys else None
        f = _num(value)
        if f is None or not self.edges[0] - 1e-12 <= f <= self.edges[-1] + 1e-12:
            return None
        k = 0
        while k < len(self.edges) - 2 and f >= self.edges[k + 1]:
            k += 1
        return k

    def x(self, value: Any) -> float | None:
        """Where ``value`` sits on a plot's axis: itself (numeric) or its level's index."""
        if not self.categorical:
            return _num(value)
        k = self.index(value)
        return None if k is None else float(k)


def _label(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def levels(key: str, values: list[Any], *, declared: list[Any] | None = None, log: bool = False,
           bounds: tuple[float, float] | None = None, label: str = "",
           max_levels: int = MAX_LEVELS, bins: int = BINS) -> Levels:
    """The :class:`Levels` of axis ``key`` from its ``values`` in the table (and the values the
    sweep declared, which fix a categorical order and keep unseen values; ``bounds``: the
    declared low and high of a random axis, where its bins start and end)."""
    seen = [v for v in [*(declared or []), *values]
            if v is not None and not (isinstance(v, float) and math.isnan(v))]
    label = label or key
    if not seen:
        return Levels(key, (), (), True, label=label)
    if not all(_is_number(v) for v in seen):
        keys, labels = [], []
        for v in seen:
            c = _canon(v)
            if c not in keys:
                keys.append(c)
                labels.append(str(v))
        return Levels(key, tuple(labels), tuple(float(i) for i in range(len(keys))), True,
                      label=label, keys=tuple(keys))
    nums = sorted({_canon(v) for v in seen})
    if len(nums) <= max_levels:
        return Levels(key, tuple(_label(v) for v in nums), tuple(nums), False, log=log,
                      label=label, keys=tuple(nums))
    lo, hi = nums[0], nums[-1]
    if bounds is not None:
        lo, hi = min(lo, float(bounds[0])), max(hi, float(bounds[1]))
    if log and lo > 0:
        edges = [math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * k / bins) for k in range(bins + 1)]
        centres = [math.sqrt(a * b) for a, b in zip(edges, edges[1:])]
    else:
        edges = [lo + (hi - lo) * k / bins for k in range(bins + 1)]
        centres = [(a + b) / 2 for a, b in zip(edges, edges[1:])]
    labels = tuple(f"{a:.3g}–{b:.3g}" for a, b in zip(edges, edges[1:]))
    return Levels(key, labels, tuple(centres), False, tuple(edges), log and lo > 0, label)


def _tally(rows: list[dict[str, Any]], plant: str, criteria: Criteria, where) -> dict:
    """Counts per cell: cell -> [points judged, transferring, not completed]; ``where(row)``
    gives a row's cell (None to leave it out)."""
    cells: dict[Any, list[int]] = {}
    for by in by_point(rows).values():
        row = by.get(plant)
        if row is None:
            continue
        cell = where(row)
        v = verdict(row, criteria)
        if cell is None or v is None:
            continue
        c = cells.setdefault(cell, [0, 0, 0])
        c[0] += 1
        c[1] += bool(v)
        c[2] += not completed(row)
    return cells


def along(rows: list[dict[str, Any]], axis: Levels, *, plant: str,
          criteria: Criteria = Criteria()) -> list[tuple[int, int, int]]:
    """Per level of ``axis``: (points judged, transferring, not completed) on ``plant``, over
    every value of the other axes."""
    cells = _tally(rows, plant, criteria, lambda r: axis.index(r.get(axis.column)))
    return [tuple(cells.get(k, (0, 0, 0))) for k in range(len(axis))]


def majority(n: int, n_transfer: int) -> bool | None:
    """Whether a cell of ``n`` points counts as transferring (at least half do); None if empty."""
    return None if n == 0 else 2 * n_transfer >= n


@dataclass(frozen=True)
class Flip:
    """Transfer flips along ``axis`` between the neighbouring levels ``low`` and ``high``
    (labels), with the other axes at ``fixed`` ((key, label) pairs); ``transfers_low``: it
    transfers on the low side (and not on the high side)."""

    axis: str
    fixed: tuple[tuple[str, str], ...]
    low: str
    high: str
    transfers_low: bool

    def describe(self) -> str:
        held = ", ".join(f"{k}={v}" for k, v in self.fixed)
        a, b = ("transfers", "does not") if self.transfers_low else ("does not", "transfers")
        return (f"{self.axis}: {a} at {self.low}, {b} at {self.high}"
                + (f" ({held})" if held else ""))


def flips_1d(counts: list[tuple[int, ...]]) -> list[tuple[int, int]]:
    """(k, m): neighbouring non-empty levels k < m (empty ones between them skipped) whose
    :func:`majority` differs."""
    known = [(k, majority(c[0], c[1])) for k, c in enumerate(counts) if c[0] > 0]
    return [(a, b) for (a, va), (b, vb) in zip(known, known[1:]) if va != vb]


def boundaries(rows: list[dict[str, Any]], axes: list[Levels], k: int, *, plant: str,
               criteria: Criteria = Criteria()) -> list[Flip]:
    """The failure boundary along axis ``axes[k]`` on ``plant``: every :class:`Flip` between
    neighbouring levels, in each line of points where the other axes' levels are the same
    (on a grid, the other axes fixed; a random design's lines rarely hold two points)."""
    axis, others = axes[k], [a for i, a in enumerate(axes) if i != k]

    def where(r):
        idx = [a.index(r.get(a.column)) for a in (axis, *others)]
        return None if None in idx else tuple(idx)

    cells = _tally(rows, plant, criteria, where)
    lines: dict[tuple, dict[int, list[int]]] = {}
    for (i, *rest), c in cells.items():
        lines.setdefault(tuple(rest), {})[i] = c
    out = []
    for rest in sorted(lines):
        counts = [tuple(lines[rest].get(i, (0, 0, 0))) for i in range(len(axis))]
        fixed = tuple((a.key, a.labels[j]) for a, j in zip(others, rest))
        for lo, hi in flips_1d(counts):
            out.append(Flip(axis.key, fixed, axis.labels[lo], axis.labels[hi],
                            bool(majority(*counts[lo][:2]))))
    return out


@dataclass(frozen=True)
class Grid:
    """Two axes as a map of cells, ``[iy, ix]`` (rows: levels of ``y``): points judged
    ``n``, transferring ``n_transfer``, runs that did not complete ``n_failed``, and the
    median of a :data:`SUMMARY` quantity over the cell's completed runs (``value``, NaN
    where none)."""

    x: Levels
    y: Levels
    n: Any
    n_transfer: Any
    n_failed: Any
    value: Any

    @property
    def fraction(self):
        """(ny, nx) fraction of the cell's points that transfer (NaN for an empty cell)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > 0, self.n_transfer / np.maximum(self.n, 1), np.nan)


def grid(rows: list[dict[str, Any]], x: Levels, y: Levels, *, plant: str,
         criteria: Criteria = Criteria(), quantity: str = "cross_track") -> Grid:
    """The :class:`Grid` of axes ``x`` and ``y`` on ``plant`` (the other axes pooled)."""
    def where(r):
        i, j = y.index(r.get(y.column)), x.index(r.get(x.column))
        return None if i is None or j is None else (i, j)

    shape = (len(y), len(x))
    n, nt, nf = (np.zeros(shape, dtype=int) for _ in range(3))
    for (i, j), c in _tally(rows, plant, criteria, where).items():
        n[i, j], nt[i, j], nf[i, j] = c
    vals: dict[tuple[int, int], list[float]] = {}
    for by in by_point(rows).values():
        row = by.get(plant)
        if row is None or not completed(row) or where(row) is None:
            continue
        v = summary(row)[quantity]
        if v is not None:
            vals.setdefault(where(row), []).append(v)
    value = np.full(shape, np.nan)
    for (i, j), vs in vals.items():
        value[i, j] = float(np.median(vs))
    return Grid(x, y, n, nt, nf, value)


def flip_edges(fraction) -> list[tuple[str, int, int]]:
    """The failure boundary on a map: the edges between neighbouring non-empty cells whose
    majority (fraction >= 0.5) differs. ``("x", i, j)``: between cells ``[i, j]`` and
    ``[i, j+1]``; ``("y", i, j)``: between ``[i, j]`` and ``[i+1, j]``."""
    f = np.asarray(fraction, dtype=float)
    ok, major = np.isfinite(f), f >= 0.5
    out = []
    ny, nx = f.shape
    for i in range(ny):
        for j in range(nx):
            if j + 1 < nx and ok[i, j] and ok[i, j + 1] and major[i, j] != major[i, j + 1]:
                out.append(("x", i, j))
            if i + 1 < ny and ok[i, j] and ok[i + 1, j] and major[i, j] != major[i + 1, j]:
                out.append(("y", i, j))
    return out
