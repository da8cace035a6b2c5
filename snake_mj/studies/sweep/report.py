"""The envelope report of a sweep (placeholder until the full report lands): envelope.md."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from snake_mj.analysis.envelope import Criteria, failed_criteria
from snake_mj.core.output_dir import write_text


def planned_report_files(sweep: dict[str, Any], fmt: str = "png") -> list[str]:
    """The files :func:`write_report` writes."""
    return ["envelope.md"]


def write_report(rows: list[dict[str, Any]], sweep: dict[str, Any], out: Path, *,
                 fmt: str = "png") -> list[str]:
    """Write envelope.md into ``out``; return the relative paths."""
    crit = Criteria(**sweep.get("criteria", {}))
    lines = [f"# Sweep {sweep['name']}", "", "| point | plant | status | failed criteria |",
             "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['point']} | {r['plant']} | {r['status']} | "
                     f"{', '.join(failed_criteria(r, crit)) or '-'} |")
    write_text(out / "envelope.md", "\n".join(lines) + "\n")
    return ["envelope.md"]
