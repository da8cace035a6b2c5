"""Figures drawn from run records (never simulating): a run's figure set (:mod:`.run`), the
two-plant overlays (:mod:`.overlays`), on one style and palette (:mod:`.style`)."""

from snake_mj.presentation.figures.overlays import overlay_files, plot_overlays
from snake_mj.presentation.figures.run import RUN_FIGURES, plot_run, run_figure_files
from snake_mj.presentation.figures.style import FIGURE_FORMATS, save_figure

__all__ = ["FIGURE_FORMATS", "RUN_FIGURES", "overlay_files", "plot_overlays", "plot_run",
           "run_figure_files", "save_figure"]
