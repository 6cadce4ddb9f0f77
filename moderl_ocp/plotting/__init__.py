"""Figures of runs and experiments (matplotlib, PNG + PDF)."""

from moderl_ocp.extras import require as _require

_require("matplotlib", "plot", "moderl_ocp.plotting")

from moderl_ocp.plotting.figures import (  # noqa: E402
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
