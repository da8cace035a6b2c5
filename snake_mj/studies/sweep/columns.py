"""The sweep table's columns, declared once: each column's unit and meaning.

:data:`COLUMNS` lists every column of ``sweep.parquet`` (a family such as
``robot<i>.final.<metric>`` as one entry) in the table's order, with its unit and what it
means; :func:`describe` gives the unit and meaning of one concrete column (an axis's from the
scenario field it sets, a metric's from :data:`snake_mj.simulation.record.SIGNALS`), which
studies.sweep.table writes as the Parquet field metadata (``unit``, ``meaning``) with
:data:`SCHEMA_VERSION` in the file metadata; :func:`markdown` is docs/sweeps.md's column
table. :func:`required` names the columns every run's row has (a table whose rows lack some
lists them as not measured).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from snake_mj.analysis.envelope import HEADING_LOSS, LAMBDA_DOT_BURST
from snake_mj.analysis.metrics import (FINAL_KEYS, JOINT_SETTLE_S, MEAN_KEYS, RMS_KEYS,
                                       WINDOW_S)
from snake_mj.core import config as cfg
from snake_mj.simulation.record import SIGNALS

SCHEMA_VERSION = 2
"""The table's layout version (file metadata ``snake_mj.schema_version``): 1 (no metadata) is
a table written before its columns carried units; 2 carries each column's ``unit`` and
``meaning`` and, where rows written by older code lack columns every run now has, the list of
them (``snake_mj.not_measured``)."""

META_VERSION = b"snake_mj.schema_version"
META_NOT_MEASURED = b"snake_mj.not_measured"
META_NOTE = b"snake_mj.note"


@dataclass(frozen=True)
class Column:
    """A column of the table (or a family of them: ``<...>`` stands for a part of the name).

    ``unit``: its unit (``-``: text, a flag, an index or a dimensionless number; a family's
    may say where each member's comes from); ``meaning``: what it holds (Markdown);
    ``every_run``: every run's row has it (rows of points that did not run, ``error`` rows and
    calibrations that failed, may not)."""

    name: str
    unit: str
    meaning: str
    every_run: bool = False


GROUPS: dict[str, tuple[str, tuple[str, ...]]] = {
    "final": ("the last sample of", FINAL_KEYS),
    "rms_last_10s": (f"the rms over the last {WINDOW_S:g} s of", RMS_KEYS),
    "mean_last_10s": (f"the mean over the last {WINDOW_S:g} s of", MEAN_KEYS),
    "max_abs": ("the max of |·| over the run of", ("phi_o", "joint_err_after_5s")),
}
"""The per-robot metric groups of metrics.json (snake_mj.analysis.metrics): what each takes of a
signal, and its metrics (``max_abs``'s are written out in analysis.metrics;
tests/test_sweep_schema.py holds them to a real run's row)."""

_AFTER = f"_after_{JOINT_SETTLE_S:g}s"

COLUMNS: tuple[Column, ...] = (
    Column("point", "-", "the point's 0-based index in the design", True),
    Column("variant", "-", "a sweep with `[[variant]]` only: the variant's name (*Variants*); a "
           "sweep without variants has no such column"),
    Column("plant", "-", "`simplified` or `mujoco`", True),
    Column("axis.<key>", "the key's", "the axis value at the point (for a `scale_of` axis, the "
           "factor, unit -)"),
    Column("status", "-", "`completed` (ran its whole duration), `failed` (the run stopped: "
           "divergence, a guard; a result), `error` (no result: the worker died, an exception "
           "outside the run, or a KeyboardInterrupt raised inside the worker)", True),
    Column("completed", "-", "the run ran its whole duration (as in metrics.json)", True),
    Column("outcome", "-", "how the run ended: `transfers`, `misses_sync` / "
           "`misses_cross_track` / `misses_speed` (the first criterion missed), `heading_loss`, "
           "`startup_runaway`, `late_divergence`, `simplified_diverged`, `calibration_failed`, "
           "`diverged`, `exception`, `error`; judged on the sweep's `[criteria]` "
           "(`snake_mj.analysis.envelope.outcome`, docs/transfer_envelope.md *Outcomes*)", True),
    Column("failure_time_s", "s", "when a failed run stopped (as in metrics.json); empty for a "
           "completed run", True),
    Column("failure_signal", "-", "what ran away in a failed run (`joint torque`, `mujoco "
           "state`, ...; as in metrics.json)", True),
    Column("failure", "-", "why a failed run stopped, in words (as in metrics.json)", True),
    Column("lambda_dot_burst_s", "s", f"the outcome's evidence: the first time |λ̇| > "
           f"{LAMBDA_DOT_BURST:g} rad/s (any robot); empty: never", True),
    Column("heading_loss_s", "s", f"the outcome's evidence: the first time |θ − θ_ref| > "
           f"{HEADING_LOSS:.4g} rad (any robot); empty: never", True),
    Column("v_d", "m/s", "the point's formation speed (the v_t criterion's reference)", True),
    Column("duration_s", "s", "simulated time of the run", True),
    Column("wall_s", "s", "wall time of the run", True),
    Column("cpu_s", "s", "the worker's CPU time for the whole task (with `--convergence`, both "
           "runs; a worker's first task includes compiling or loading the kernels)", True),
    Column("realtime_factor", "-", "duration_s / wall_s", True),
    Column("half_step_completed", "-", "with `--convergence`, MuJoCo rows: the half-step run "
           "completed"),
    Column("half_step_wall_s", "s", "with `--convergence`, MuJoCo rows: wall time of the "
           "half-step run"),
    Column("key", "-", "the row's key: a hash of the code version, plant, resolved scenario and "
           "`--convergence` (*What it writes*)", True),
    Column("code_version", "-", "the snake_mj version and a hash of its sources that made the "
           "row", True),
    Column("worker", "-", "`host:pid` of the worker process that ran it", True),
    Column("error", "-", "an `error` row's traceback; empty otherwise", True),
    Column("calibrated.<name>", "the model field's", "a calibrated variant's rows: the "
           "controller's model at the point (`c_t`, `c_n` [kg/s], `lambda1` [1/s], `lambda2` "
           "[1/(m s)]; *Calibrated variants*)"),
    Column("formation.max_abs_sync_err_final", "m", "max over robots of the final |sync "
           "error| (metrics.json)", True),
    *(Column(f"robot<i>.{group}.<metric>", "the signal's",
             f"robot i's {text.removeprefix('the ')} a signal, `<metric>` one of "
             + ", ".join(f"`{k}`" for k in keys)
             + (f" (`joint_err{_AFTER}`: after t = {JOINT_SETTLE_S:g} s)" if group == "max_abs" else "")
             + " (the signals' units: `snake_mj.simulation.record.SIGNALS`)", True)
      for group, (text, keys) in GROUPS.items()),
    Column("step_error.<metric>", "the metric's", "with `--convergence`, MuJoCo rows: the "
           "metric's estimated physics-step error at the sweep's step h, 2 (m(h) − m(h/2)) "
           "(Richardson, first order: `snake_mj.studies.sweep.task.step_errors`)"),
)
"""Every column of the table, in its order (families as one entry each)."""

_BY_NAME = {c.name: c for c in COLUMNS}
_ROBOT = re.compile(r"robot(\d+)\.(\w+)\.(\w+)$")
NOT_DECLARED = "(not declared in snake_mj.studies.sweep.columns)"


def _signal_unit(metric: str) -> tuple[str, str]:
    """(unit, description) of the signal a per-robot metric is taken of."""
    name = metric.removesuffix(_AFTER)
    unit, desc = SIGNALS.get(name, ("", name))
    return unit, desc


def describe(name: str, axes: Mapping[str, tuple[str, str]] | None = None) -> tuple[str, str]:
    """(unit, meaning) of column ``name``. ``axes``: ``axis.<key>`` column -> (unit, meaning)
    (:func:`axis_columns`; an axis without one gets its key's unit unknown). An undeclared name
    gets ``("", NOT_DECLARED)`` (tests/test_sweep_schema.py holds every column a run writes to
    the declaration)."""
    if name in _BY_NAME:
        c = _BY_NAME[name]
        return c.unit, c.meaning
    if name.startswith("axis."):
        return (axes or {}).get(name, ("", f"the value of axis {name[5:]} at the point"))
    if name.startswith("step_error."):
        unit, meaning = describe(name.removeprefix("step_error."))
        return unit, f"estimated physics-step error of {name.removeprefix('step_error.')} ({meaning})"
    if name.startswith("calibrated."):
        field = f"model.{name.removeprefix('calibrated.')}"
        unit = next((s.unit for s in cfg.field_specs() if s.path == field), None)
        if unit is not None:
            return unit, f"the controller's calibrated {field} at the point"
    m = _ROBOT.match(name)
    if m and m[2] in GROUPS and m[3] in GROUPS[m[2]][1]:
        unit, desc = _signal_unit(m[3])
        text = GROUPS[m[2]][0]
        if m[3].endswith(_AFTER):
            text = text.replace("over the run", f"after t = {JOINT_SETTLE_S:g} s")
        return unit, f"robot {m[1]}: {text} {desc}"
    return "", NOT_DECLARED


def axis_columns(axes: Iterable, base=None) -> dict[str, tuple[str, str]]:
    """``axis.<key>`` -> (unit, meaning) of a sweep's axes (:class:`~.spec.Axis`-likes with
    ``key`` and ``scale_of``; ``base``: the base scenario, for a fault field's unit)."""
    from snake_mj.studies.sweep.keys import FAULT_KEY, check_key
    out = {}
    for a in axes:
        key, scale_of = a.key, getattr(a, "scale_of", None)
        if scale_of:
            out[f"axis.{key}"] = ("-", f"the factor on {scale_of} that sets {key} at the point")
            continue
        unit = check_key(key, "axis").unit or "-"
        f = FAULT_KEY.match(key)
        if unit == "unit of field" and f and base is not None and int(f[1]) < len(base.faults):
            field = getattr(base.faults[int(f[1])], "field", None)
            unit = SIGNALS.get(field, ("unit of field",))[0] if field else unit
        out[f"axis.{key}"] = (unit, f"the value of {key} at the point")
    return out


def required(names: Iterable[str]) -> list[str]:
    """The columns every run's row of a table with columns ``names`` has (the per-robot metrics
    for each robot id among them), in declaration order."""
    ids = sorted({int(m[1]) for n in names if (m := _ROBOT.match(n))})
    out = [c.name for c in COLUMNS if c.every_run and "<" not in c.name]
    out += [f"robot{i}.{g}.{k}" for i in ids for g, (_, keys) in GROUPS.items() for k in keys]
    return out


def field_metadata(name: str, axes: Mapping[str, tuple[str, str]] | None = None) -> dict[bytes, bytes]:
    """The Parquet field metadata of column ``name``: ``unit`` and ``meaning``."""
    unit, meaning = describe(name, axes)
    return {b"unit": unit.encode(), b"meaning": meaning.encode()}


def file_metadata(not_measured: Iterable[str] = (), note: str | None = None) -> dict[bytes, bytes]:
    """The Parquet file metadata: the schema version, and the columns these rows lack although
    every run now writes them (with ``note``: why)."""
    out = {META_VERSION: str(SCHEMA_VERSION).encode()}
    missing = list(not_measured)
    if missing:
        out[META_NOT_MEASURED] = json.dumps(missing).encode()
    if note:
        out[META_NOTE] = note.encode()
    return out


def markdown() -> str:
    """docs/sweeps.md's column table (*The table*), from :data:`COLUMNS`."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for c in COLUMNS:
        lines.append(f"| `{c.name}` | {c.unit} | {c.meaning.replace('|', chr(92) + '|')} |")
    return "\n".join(lines) + "\n"

