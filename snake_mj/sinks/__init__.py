"""Sinks: writers that turn a :class:`~snake_mj.record.RunRecord` into files for people to look at.

Every sink only reads the record; none re-simulates. ``write_rrd`` (rerun recording) is the
first; the module is imported lazily so that ``import snake_mj.sinks`` does not import rerun.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..record import RunRecord

__all__ = ["write_rrd"]


def write_rrd(record: "RunRecord", path: str | Path, *, provenance: dict[str, Any] | None = None,
              **kwargs: Any) -> Path:
    """Write ``record`` as a rerun recording; see :func:`snake_mj.sinks.rerun_sink.write_rrd`."""
    from .rerun_sink import write_rrd as _write_rrd

    return _write_rrd(record, path, provenance=provenance, **kwargs)
