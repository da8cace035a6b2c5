"""snake_mj: formation control of snake robots, on the paper's simplified model and on MuJoCo.

The public API::

    import snake_mj
    sc = snake_mj.load("experiments/paper_formation.toml")      # a validated Scenario
    record = snake_mj.simulate(sc, plant="mujoco")                # arrays of one run
    result = snake_mj.run(sc, out="out/x", plant="mujoco")        # the run with every file
    sweep = snake_mj.load_sweep("experiments/sweeps/transfer_envelope.toml", quick=True)
    table = snake_mj.run_sweep(sweep, out="out/envelope").rows     # one row per point and plant

The subpackages are layers, each importing only from those below it: the one table of
them is docs/architecture.md ("Layers"; tests/test_architecture.py checks it).
"""

from __future__ import annotations

from importlib import metadata as _metadata
from typing import TYPE_CHECKING, Any

try:
    __version__ = _metadata.version("snake_mj")
except _metadata.PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["ConfigError", "OutputOptions", "RunFailed", "RunRecord", "RunResult", "Scenario",
           "__version__", "load", "load_sweep", "run", "run_sweep", "simulate"]

_EXPORTS = {
    "ConfigError": "snake_mj.core.config", "Scenario": "snake_mj.core.config",
    "load": "snake_mj.core.config", "RunRecord": "snake_mj.simulation.record",
    "RunFailed": "snake_mj.simulation.runner", "simulate": "snake_mj.simulation.runner",
    "OutputOptions": "snake_mj.studies.run", "RunResult": "snake_mj.studies.run",
    "run": "snake_mj.studies.run",
    "load_sweep": "snake_mj.studies.sweep.spec", "run_sweep": "snake_mj.studies.sweep.engine",
}

if TYPE_CHECKING:  # pragma: no cover
    from snake_mj.core.config import ConfigError, Scenario, load
    from snake_mj.simulation.record import RunRecord
    from snake_mj.simulation.runner import RunFailed, simulate
    from snake_mj.studies.run import OutputOptions, RunResult, run
    from snake_mj.studies.sweep.engine import run_sweep
    from snake_mj.studies.sweep.spec import load_sweep


def __getattr__(name: str) -> Any:
    """The public names, imported on first use (``import snake_mj`` stays light)."""
    if name in _EXPORTS:
        import importlib
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'snake_mj' has no attribute {name!r}")
