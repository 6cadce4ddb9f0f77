"""Figures of runs and experiments (matplotlib, PNG + PDF)."""

from moderl_ocp.plotting.figures import (
    plot_entropy_maps,
    plot_episode_panels,
    plot_run,
    plot_strategy_comparison,
    plot_training_curves,
    save_figure,
)

__all__ = [
    "plot_entropy_maps",
    "plot_episode_panels",
    "plot_run",
    "plot_strategy_comparison",
    "plot_training_curves",
    "save_figure",
]
