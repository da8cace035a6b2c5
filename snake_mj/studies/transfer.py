"""The transfer study: one scenario run on the simplified plant and on MuJoCo with the same
controller, compared metric by metric (``transfer.json``, ``transfer.md``) and overlaid
(``figures/transfer_*``), and with ``video`` shown in one ``video.mp4`` (the simplified run's
snakes as ghosts over MuJoCo's), written safely into one directory (``snake-mj transfer``).

With a calibrated scenario (``--calibrated``: the same plant, another ``[model]``) a third
closed loop runs, MuJoCo with the calibrated controller model, and a fourth, cheap one: the
simplified plant *being* the calibrated model, whose λ̇ is that model's prediction. The
comparison then has three columns and a per-robot closed-loop summary."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from snake_mj.core.fault_config import check_plant
from snake_mj.analysis import compare
from snake_mj.analysis.metrics import compute_metrics
from snake_mj.core import config as cfg
from snake_mj.core.output_dir import ERROR_LOG, OutputDir, write_json, write_text
from snake_mj.presentation.figures import overlay_files, plot_overlays
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, make_controller, simulate
from snake_mj.studies.run import OutputOptions, failure_note

log = logging.getLogger(__name__)

PLANTS = ("simplified", "mujoco")
PREDICTION = "simplified_calibrated"
"""The simplified plant run on the calibrated model (robot = the calibrated controller model)."""


def transfer_files(fmt: str = "png", *, calibrated: bool = False,
                   video: bool = False) -> list[str]:
    """What :func:`run_transfer` writes (besides ``error.log`` after an exception)."""
    extra = ([f"timeseries_{compare.RUNS3[2]}.npz", f"timeseries_{PREDICTION}.npz",
              "calibrated.toml"] if calibrated else [])
    extra += ["video.mp4"] if video else []
    return ["timeseries_simplified.npz", "timeseries_mujoco.npz", *extra, "transfer.json",
            "transfer.md", "scenario.toml", *(f"figures/{n}" for n in overlay_files(fmt))]


def check_same_plant(scenario: cfg.Scenario, calibrated: cfg.Scenario, *,
                     what: str = "calibrated scenario") -> None:
    """Raise ConfigError naming the first field, other than ``name`` and ``[model]``, where
    ``calibrated`` differs from ``scenario`` (a calibrated model must drive the same plant)."""
    a, b = cfg.to_dict(scenario), cfg.to_dict(calibrated)
    for key in ("name", "model"):
        a.pop(key), b.pop(key)
    diff = _first_difference(a, b, "")
    if diff is not None:
        path, va, vb = diff
        raise cfg.ConfigError(
            f"{what}: {path} = {vb!r} differs from the scenario's {path} = {va!r} (only [model] "
            "and name may differ: the calibrated model must drive the same plant)")


def _first_difference(a: Any, b: Any, path: str) -> tuple[str, Any, Any] | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            sub = f"{path}.{key}" if path else key
            if key not in a or key not in b:
                return sub, a.get(key), b.get(key)
            found = _first_difference(a[key], b[key], sub)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list) and all(isinstance(x, dict) for x in a + b):
        if len(a) != len(b):
            return f"{path} (count)", len(a), len(b)
        for i, (x, y) in enumerate(zip(a, b)):
            found = _first_difference(x, y, f"{path}[{i}]")
            if found:
                return found
        return None
    return None if a == b else (path, a, b)


def prediction_scenario(calibrated: cfg.Scenario) -> cfg.Scenario:
    """The simplified plant that *is* the calibrated model: robot = the controller's model."""
    return calibrated.replace(robot=calibrated.controller_model(), model=cfg.ModelConfig())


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
                 force: bool = False, figure_format: str = "png",
                 calibrated: cfg.Scenario | None = None,
                 video: OutputOptions | None = None) -> TransferResult:
    """Run ``scenario`` on both plants (a fresh controller each) and write the comparison;
    with ``calibrated`` (the same plant, checked by :func:`check_same_plant`, another
    ``[model]``) also MuJoCo under the calibrated controller model (``records`` and ``metrics``
    keys: :data:`compare.RUNS3` and :data:`PREDICTION`).

    ``video``: also ``video.mp4``, both plants in one picture
    (:func:`~snake_mj.presentation.video.write_transfer_video`), with these options' camera,
    frame rate, size and captions; a video that fails is logged and left out, the rest kept.

    A run that fails is written too (its metrics ``completed: false``); its traceback goes to
    ``error.log``. Raises ConfigError for bad input before anything is written.
    """
    if calibrated is not None:
        check_same_plant(scenario, calibrated)
    if video is not None:
        video.check(scenario)
    files = transfer_files(figure_format, calibrated=calibrated is not None,
                           video=video is not None)
    runs = [(plant, scenario, plant) for plant in PLANTS]
    if calibrated is not None:
        runs += [(compare.RUNS3[2], calibrated, "mujoco"),
                 (PREDICTION, prediction_scenario(calibrated), "simplified")]
    search = [str(s) for s in search]
    controllers = {key: make_controller(sc, search) for key, sc, _ in runs}
    for _, sc, plant in runs:   # a fault with no meaning on a plant: before anything is written
        check_plant(sc, plant)
    out_dir = OutputDir(Path(out), planned=files, force=force)
    records: dict[str, RunRecord] = {}
    traces = []
    with out_dir as stage:
        for key, sc, plant in runs:
            try:
                records[key] = simulate(sc, plant=plant, controller=controllers[key])
            except RunFailed as exc:
                records[key] = exc.record
                log.warning(failure_note(exc.record, out_dir.path, what=f"{key} run"))
                if exc.record.meta.get("traceback"):
                    traces.append(f"{key}: {exc.record.meta['failure']}\n\n"
                                  f"{exc.record.meta['traceback']}")
            records[key].save(stage / f"timeseries_{key}.npz")
        metrics = {key: compute_metrics(rec) for key, rec in records.items()}
        if calibrated is not None:
            result = _write_three(stage, records, metrics, scenario, calibrated, figure_format)
        else:
            result = _write_two(stage, records, metrics, scenario, figure_format)
        if video is not None and not _write_video(stage, records, video):
            files.remove("video.mp4")
        if traces:
            write_text(stage / ERROR_LOG, "\n\n".join(traces))
        done = all(m["completed"] for m in metrics.values())
        paths = out_dir.commit(files + ([ERROR_LOG] if traces else []), completed=done)
    return TransferResult(records, metrics, result, out_dir.path, paths)


def _write_video(stage: Path, records: dict[str, RunRecord], opts: OutputOptions) -> bool:
    """``video.mp4``: the simplified run's ghosts over the MuJoCo run; False when it failed."""
    from snake_mj.presentation.video import write_transfer_video

    try:
        write_transfer_video(records["mujoco"], records["simplified"], stage / "video.mp4",
                             fps=opts.fps, width=opts.size[0], height=opts.size[1],
                             camera=opts.camera, caption=opts.caption)
    except Exception as exc:  # noqa: BLE001 - the comparison is kept without it
        log.error("could not write video.mp4: %s: %s", type(exc).__name__, exc)
        return False
    return True


def outcomes(metrics: dict[str, dict[str, Any]]) -> dict[str, str | None]:
    """Each run's ``outcome`` (metrics.json; :func:`snake_mj.analysis.envelope.outcome`), by run."""
    return {key: m.get("outcome") for key, m in metrics.items()}


def _outcome_line(md: str, result: dict[str, Any]) -> str:
    """``md`` (a transfer.md) with a line of each run's outcome under its title."""
    title, _, rest = md.partition("\n\n")
    line = "Outcome: " + ", ".join(f"{k} `{v or '—'}`" for k, v in result["outcome"].items())
    return f"{title}\n\n{line}\n\n{rest}"


def _write_two(stage: Path, records: dict[str, RunRecord], metrics: dict[str, dict[str, Any]],
               scenario: cfg.Scenario, figure_format: str) -> dict[str, Any]:
    """transfer.json, transfer.md, the scenario and the overlays of a two-plant transfer."""
    result = compare.compare(metrics["simplified"], metrics["mujoco"])
    result["outcome"] = outcomes(metrics)
    settings = compare.mujoco_settings(records["mujoco"])
    result["mujoco_settings"] = settings
    write_json(result, stage / "transfer.json")
    write_text(stage / "transfer.md", _outcome_line(compare.markdown(result, settings), result))
    write_text(stage / "scenario.toml", cfg.dumps_toml(scenario))
    plot_overlays(records["simplified"], records["mujoco"], stage / "figures", fmt=figure_format)
    return result


def _write_three(stage: Path, records: dict[str, RunRecord], metrics: dict[str, dict[str, Any]],
                 scenario: cfg.Scenario, calibrated: cfg.Scenario, figure_format: str
                 ) -> dict[str, Any]:
    """transfer.json, transfer.md, the two scenarios and the overlays of a calibrated transfer."""
    result = compare.compare3(*(metrics[k] for k in compare.RUNS3))
    result["outcome"] = outcomes(metrics)
    result["controller_models"] = {
        name: {k: getattr(sc.controller_model(), k) for k in ("c_t", "c_n", "lambda1", "lambda2")}
        for name, sc in (("paper", scenario), ("calibrated", calibrated))}
    result["closed_loop"] = compare.closed_loop_summary(records, metrics, metrics[PREDICTION])
    prediction = metrics[PREDICTION]
    result["prediction"] = {"completed": prediction["completed"],
                            "failure": prediction["failure"], "wall_s": prediction["wall_s"]}
    settings = compare.mujoco_settings(records["mujoco"])
    result["mujoco_settings"] = settings
    write_json(result, stage / "transfer.json")
    write_text(stage / "transfer.md", _outcome_line(compare.markdown3(result, settings), result))
    write_text(stage / "scenario.toml", cfg.dumps_toml(scenario))
    write_text(stage / "calibrated.toml", cfg.dumps_toml(calibrated))
    plot_overlays(records["simplified"], records["mujoco"], stage / "figures", fmt=figure_format,
                  calibrated=records[compare.RUNS3[2]])
    return result
