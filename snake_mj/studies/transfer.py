"""The transfer study: one scenario run on the simplified plant and on MuJoCo with the same
controller, compared metric by metric (``transfer.json``, ``transfer.md``) and overlaid
(``figures/transfer_*``), written safely into one directory (``snake-mj transfer``)."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from snake_mj.analysis import compare
from snake_mj.analysis.metrics import compute_metrics
from snake_mj.core import config as cfg
from snake_mj.core.output_dir import ERROR_LOG, OutputDir, write_json, write_text
from snake_mj.presentation.figures import overlay_files, plot_overlays
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, make_controller, simulate
from snake_mj.studies.run import failure_note

log = logging.getLogger(__name__)

PLANTS = ("simplified", "mujoco")


def transfer_files(fmt: str = "png") -> list[str]:
    """What :func:`run_transfer` writes (besides ``error.log`` after an exception)."""
    return ["timeseries_simplified.npz", "timeseries_mujoco.npz", "transfer.json", "transfer.md",
            "scenario.toml", *(f"figures/{n}" for n in overlay_files(fmt))]


@dataclass
class TransferResult:
    """Both runs (``records[plant]``), their ``metrics[plant]``, the comparison
    (``transfer.json``'s content), the output directory and the files written."""

    records: dict[str, RunRecord]
    metrics: dict[str, dict[str, Any]]
    comparison: dict[str, Any]
    out: Path
    files: list[Path] = field(default_factory=list)

    @property
    def completed(self) -> bool:
        return all(m["completed"] for m in self.metrics.values())


def run_transfer(scenario: cfg.Scenario, *, out: str | Path, search: Iterable[str | Path] = (),
                 force: bool = False, figure_format: str = "png") -> TransferResult:
    """Run ``scenario`` on both plants (a fresh controller each) and write the comparison.

    A run that fails is written too (its metrics ``completed: false``); its traceback goes to
    ``error.log``. Raises ConfigError for bad input before anything is written.
    """
    files = transfer_files(figure_format)
    controllers = {plant: make_controller(scenario, [str(s) for s in search]) for plant in PLANTS}
    out_dir = OutputDir(Path(out), planned=files, force=force)
    records: dict[str, RunRecord] = {}
    traces = []
    with out_dir as stage:
        for plant in PLANTS:
            try:
                records[plant] = simulate(scenario, plant=plant, controller=controllers[plant])
            except RunFailed as exc:
                records[plant] = exc.record
                log.warning(failure_note(exc.record, out_dir.path, what=f"{plant} run"))
                if exc.record.meta.get("traceback"):
                    traces.append(f"{plant}: {exc.record.meta['failure']}\n\n"
                                  f"{exc.record.meta['traceback']}")
            records[plant].save(stage / f"timeseries_{plant}.npz")
        metrics = {plant: compute_metrics(rec) for plant, rec in records.items()}
        result = compare.compare(metrics["simplified"], metrics["mujoco"])
        settings = compare.mujoco_settings(records["mujoco"])
        result["mujoco_settings"] = settings
        write_json(result, stage / "transfer.json")
        write_text(stage / "transfer.md", compare.markdown(result, settings))
        write_text(stage / "scenario.toml", cfg.dumps_toml(scenario))
        plot_overlays(records["simplified"], records["mujoco"], stage / "figures", fmt=figure_format)
        if traces:
            write_text(stage / ERROR_LOG, "\n\n".join(traces))
        done = all(m["completed"] for m in metrics.values())
        paths = out_dir.commit(files + ([ERROR_LOG] if traces else []), completed=done)
    return TransferResult(records, metrics, result, out_dir.path, paths)
