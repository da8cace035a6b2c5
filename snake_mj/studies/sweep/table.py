"""The sweep table on disk: rows streamed as points finish, consolidated into Parquet and CSV.

Each finished (point, plant) is written at once as its own one-row Parquet file,
``rows/<key>.parquet`` (under a temporary name, then renamed: a killed sweep leaves whole
rows only), so the ``rows/`` directory is at every moment a Parquet dataset of every
finished point, and ``--resume`` knows what is done by the file names (and uses a row only
once it has checked it against its task, studies.sweep.engine). :func:`write_tables`
gathers the rows of a plan, in plan order, into ``sweep.parquet`` and ``sweep.csv``
(spreadsheets); :func:`read_table` reads either back as a list of row dictionaries. Column
order: point, variant (a sweep with variants), plant, axis columns, status and failure, timings, metrics, step errors.
``sweep.parquet`` carries each column's unit and meaning (Parquet field metadata) and the
schema version (file metadata), from the one declaration in studies.sweep.columns;
:func:`rewrite_table` writes a table again from its own rows under the current schema.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from snake_mj.core import config as cfg
from snake_mj.core.output_dir import write_text
from snake_mj.studies.sweep import columns

log = logging.getLogger(__name__)

ROWS = "rows"
MARK = ".snake_mj-sweep"
"""File in ``rows/`` that marks the directory as a sweep's (never a user's)."""
_FIRST = ("point", "variant", "plant")
_LEAD = ("point", "plant", "status", "completed", "outcome", "failure_time_s", "failure_signal",
         "failure", "lambda_dot_burst_s", "heading_loss_s",
         "v_d", "duration_s", "wall_s", "cpu_s", "realtime_factor", "half_step_completed",
         "half_step_wall_s", "key", "code_version", "worker", "error")


class RowStore:
    """The ``rows/`` directory of a sweep: one Parquet file per finished row."""

    def __init__(self, directory: str | Path, *, create: bool = True, name: str = ""):
        self.path = Path(directory)
        if self.path.exists() and not (self.path / MARK).is_file():
            raise cfg.ConfigError(f"--out: {self.path} exists and is not a snake_mj sweep's rows "
                                  "directory; choose another --out")
        if create:
            self.path.mkdir(parents=True, exist_ok=True)
            if not (self.path / MARK).exists():
                write_text(self.path / MARK, f"rows of snake_mj sweep {name}\n")

    def write(self, row: dict[str, Any]) -> None:
        """Write one row (named by its ``key``) atomically."""
        final = self.path / f"{row['key']}.parquet"
        tmp = self.path / f".{row['key']}.{os.getpid()}.tmp"
        pq.write_table(to_arrow([row]), tmp)
        os.replace(tmp, final)

    def keys(self) -> set[str]:
        """Keys of the rows on disk."""
        return {p.stem for p in self.path.glob("*.parquet")} if self.path.is_dir() else set()

    def read(self, keys: Iterable[str] | None = None) -> dict[str, dict[str, Any]]:
        """The rows on disk (only ``keys`` when given), by key; an unreadable file is skipped
        with a warning (its point counts as missing)."""
        want = self.keys() if keys is None else set(keys) & self.keys()
        rows = {}
        for key in sorted(want):
            try:
                rows[key] = pq.read_table(self.path / f"{key}.parquet").to_pylist()[0]
            except Exception as exc:  # noqa: BLE001 - a damaged row is run again
                log.warning("sweep row %s is unreadable (%s); it will be run again", key, exc)
        return rows


def ordered_columns(rows: list[dict[str, Any]]) -> list[str]:
    """Every column of ``rows`` in the table's order."""
    seen: dict[str, None] = {}
    for r in rows:
        seen.update(dict.fromkeys(r))
    cols = list(seen)

    def rank(c: str) -> tuple:
        if c in _FIRST:
            return (0, _FIRST.index(c), "")
        if c.startswith("axis."):
            return (1, 0, "")  # in the order the axes were declared (stable sort keeps it)
        if c in _LEAD:
            return (2, _LEAD.index(c), "")
        if c.startswith("step_error."):
            return (4, 0, c)
        return (3, 0, c)
    return sorted(cols, key=rank)


def _clean(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


_TEXT = {"plant", "variant", "key", "status", "outcome", "failure", "failure_signal", "code_version", "worker",
         "error"}
_FLAGS = {"completed", "half_step_completed"}


def column_type(name: str, values: list[Any]) -> pa.DataType:
    """The Arrow type of column ``name``: fixed by the name for every column but the axes
    (so that every row file of a sweep has the same schema, failed runs' nulls included)."""
    if name == "point":
        return pa.int64()
    if name in _TEXT:
        return pa.string()
    if name in _FLAGS:
        return pa.bool_()
    if name.startswith("axis."):
        kinds = {type(v) for v in values if v is not None}
        if kinds <= {int}:
            return pa.int64()
        if kinds <= {int, float}:
            return pa.float64()
        if kinds <= {bool}:
            return pa.bool_()
        return pa.string()
    return pa.float64()   # the metrics, timings and step errors


def to_arrow(rows: list[dict[str, Any]]) -> pa.Table:
    """``rows`` as an Arrow table (missing cells null; NaN stored as null)."""
    cols = ordered_columns(rows)
    arrays = []
    for c in cols:
        values = [_clean(r.get(c)) for r in rows]
        tp = column_type(c, values)
        if tp == pa.float64():
            values = [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
                      for v in values]
        elif tp == pa.string():
            values = [None if v is None else str(v) for v in values]
        arrays.append(pa.array(values, type=tp))
    return pa.table(arrays, names=cols) if cols else pa.table({})


def with_metadata(table: pa.Table, *, axes=None, not_measured=(), note: str | None = None) -> pa.Table:
    """``table`` with each column's unit and meaning as field metadata (``axes``:
    :func:`~.columns.axis_columns` of the sweep, for the axis columns) and the schema version
    (and the columns not measured, with ``note``) as file metadata."""
    fields = [f.with_metadata(columns.field_metadata(f.name, axes)) for f in table.schema]
    schema = pa.schema(fields, metadata=columns.file_metadata(not_measured, note))
    return pa.Table.from_arrays(table.columns, schema=schema)


def write_tables(rows: list[dict[str, Any]], parquet: Path, csv_path: Path | None, *, axes=None,
                 not_measured=(), note: str | None = None) -> None:
    """``rows`` (in order) to ``parquet`` and ``csv_path`` (each written whole, then renamed;
    no CSV when None). ``axes``, ``not_measured``, ``note``: :func:`with_metadata`."""
    table = with_metadata(to_arrow(rows), axes=axes, not_measured=not_measured, note=note)
    tmp = parquet.with_name(f".{parquet.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, parquet)
    if csv_path is None:
        return
    cols = table.column_names
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in table.to_pylist():
        writer.writerow(["" if r[c] is None else _csv(r[c]) for c in cols])
    write_text(csv_path, buf.getvalue())


def rewrite_table(path: str | Path, *, axes=None) -> list[str]:
    """Write the table at ``path`` again from its own rows under the current schema (column
    types, order and metadata; ``axes`` as for :func:`with_metadata`): nothing is run again,
    so the columns every run now has but these rows lack are listed as not measured (and
    named by the code versions that wrote the rows). Returns those columns."""
    path = Path(path)
    rows = read_table(path)
    names = ordered_columns(rows)
    missing = [c for c in columns.required(names) if c not in names]
    versions = sorted({str(r.get("code_version")) for r in rows})
    note = (f"rewritten from its own rows under schema {columns.SCHEMA_VERSION}; the rows were "
            f"written by snake_mj {', '.join(versions)}, before the columns "
            f"{', '.join(missing)} existed: not measured") if missing else None
    write_tables(rows, path, None, axes=axes, not_measured=missing, note=note)
    return missing


def read_schema(path: str | Path) -> tuple[int, dict[str, tuple[str, str]], list[str]]:
    """A table's schema version (1: no metadata), each column's (unit, meaning) and the
    columns it lists as not measured."""
    import json
    schema = pq.read_schema(Path(path))
    meta = schema.metadata or {}
    version = int(meta.get(columns.META_VERSION, b"1"))
    units = {f.name: ((f.metadata or {}).get(b"unit", b"").decode(),
                      (f.metadata or {}).get(b"meaning", b"").decode()) for f in schema}
    return version, units, json.loads(meta.get(columns.META_NOT_MEASURED, b"[]"))


def _csv(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """A sweep table (``sweep.parquet``) as a list of rows."""
    path = Path(path)
    try:
        return pq.read_table(path).to_pylist()
    except FileNotFoundError:
        raise cfg.ConfigError(f"{path}: no sweep table there") from None
    except Exception as exc:  # noqa: BLE001 - not a Parquet file
        raise cfg.ConfigError(f"{path}: cannot read the sweep table ({exc})") from None
