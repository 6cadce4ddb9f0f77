"""Matplotlib drawing of a scenario: domain, mode regions, start, target, trajectories."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from moderl_ocp.envs.scenario import Scenario


def draw_scenario(
    ax, scenario: Scenario, *, label_regions: bool = True, initial_region: bool = True
) -> None:
    """Draw the domain, the mode regions (dashed red), S0, start and target on ``ax``."""
    lo, hi = scenario.domain_low, scenario.domain_high
    for i, region in enumerate(scenario.regions):
        ax.add_patch(
            Polygon(
                np.array(region.vertices), closed=True, facecolor=(1.0, 0.3, 0.3, 0.18),
                edgecolor="red", linestyle="--", linewidth=1.5,
                label=f"mode {region.mode} (turbulent)" if (label_regions and i == 0) else None,
            )
        )  # fmt: skip
    if initial_region:
        w = scenario.initial_width
        sx, sy = scenario.start
        ax.add_patch(
            Rectangle((sx - w, sy - w), 2 * w, 2 * w, fill=False, edgecolor="grey",
                          linestyle=":", label="initial region $S_0$")
        )  # fmt: skip
    ax.plot(*scenario.start, "o", color="tab:blue", markersize=8, label="start $s_0$")
    ax.plot(*scenario.target, "*", color="black", markersize=14, label="target $s_f$")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def plot_rollout(scenario: Scenario, trajectories: list[np.ndarray], title: str = "", path=None):
    """Figure of trajectories (each (T+1, 2)) over the scenario; saved when ``path`` is given."""
    fig = Figure(figsize=(5.5, 5.5))  # no pyplot: the user's backend stays as it is
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_scenario(ax, scenario)
    for i, traj in enumerate(trajectories):
        traj = np.asarray(traj)
        ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:cyan", alpha=0.8, marker=".",
                label="rollout" if i == 0 else None)  # fmt: skip
    ax.set_title(title or f"scenario '{scenario.name}'")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def render_rgb(scenario: Scenario, trajectory: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 image of the scenario and the trajectory so far."""
    fig = plot_rollout(scenario, [trajectory])
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img
