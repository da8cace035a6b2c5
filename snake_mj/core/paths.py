"""Where the project's data files live (scenario configs, models), for an editable install
run from anywhere and for a run from a checkout."""

from __future__ import annotations

from pathlib import Path

from snake_mj.core.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _find(name: str) -> Path:
    for base in (ROOT, Path.cwd()):
        if (base / name).is_dir():
            return base / name
    raise ConfigError(f"{name}/: not found next to the package ({ROOT}) or in the current "
                      "directory; run from a snake_mj checkout (pip install -e .)")


def experiments_dir() -> Path:
    """The scenario configs (``experiments/``)."""
    return _find("experiments")


def models_dir() -> Path:
    """The generated MJCF files (``models/``)."""
    return _find("models")
