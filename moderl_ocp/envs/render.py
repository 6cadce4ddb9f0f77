"""Matplotlib drawing of a scenario: domain, mode regions, start, target, trajectories."""

from __future__ import annotations

import numpy as np

from moderl_ocp.extras import require

require("matplotlib", "plot", "drawing a scenario")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from moderl_ocp.envs.regions import BallRegion, BoxRegion, ModeRegion  # noqa: E402
from moderl_ocp.envs.scenario import Scenario  # noqa: E402

_REGION_STYLE = {
    "facecolor": (1.0, 0.3, 0.3, 0.18), "edgecolor": "red", "linestyle": "--", "linewidth": 1.5,
}  # fmt: skip


def _region_patch(region, axes: tuple[int, int], n: int):
    """The patch of ``region`` on the plane ``axes``, or None when it does not live there."""
    own = getattr(region, "axes", None)
    own = tuple(range(n)) if own is None else tuple(own)
    if tuple(own) != tuple(axes):
        return None
    if isinstance(region, ModeRegion):
        return Polygon(np.array(region.vertices), closed=True, **_REGION_STYLE)
    if isinstance(region, BallRegion):
        return Circle(region.centre, region.radius, **_REGION_STYLE)
    if isinstance(region, BoxRegion):
        lo, hi = np.array(region.low), np.array(region.high)
        return Rectangle(lo, *(hi - lo), **_REGION_STYLE)
    return None  # a predicate region has no shape to draw


def draw_scenario(
    ax, scenario, *, label_regions: bool = True, initial_region: bool = True, world=None
) -> None:
    """Draw the domain, the mode regions (dashed red), S0, start and target on ``ax``.

    ``scenario`` is a :class:`Scenario` or a :class:`~moderl_ocp.envs.Task` (then the mode
    regions come from ``world``, if given). States of dimension ≠ 2 are drawn on the plane
    of ``task.plot_axes``; regions that do not live on that plane are left out."""
    from moderl_ocp.envs.projection import Projection

    proj = Projection.of(scenario)
    n = len(scenario.start)
    regions = scenario.regions if isinstance(scenario, Scenario) else getattr(world, "regions", ())
    labelled = False
    for region in regions:
        patch = _region_patch(region, proj.axes, n)
        if patch is None:
            continue
        if label_regions and not labelled:
            patch.set_label(f"mode {region.mode} (turbulent)")
            labelled = True
        ax.add_patch(patch)
    start, target = proj.points(np.array([scenario.start, scenario.target]))
    if initial_region:
        w = scenario.initial_width
        sx, sy = start
        ax.add_patch(
            Rectangle((sx - w, sy - w), 2 * w, 2 * w, fill=False, edgecolor="grey",
                          linestyle=":", label="initial region $S_0$")
        )  # fmt: skip
    ax.plot(*start, "o", color="tab:blue", markersize=8, label="start $s_0$")
    ax.plot(*target, "*", color="black", markersize=14, label="target $s_f$")
    ax.set_xlim(proj.low[0], proj.high[0])
    ax.set_ylim(proj.low[1], proj.high[1])
    ax.set_aspect("equal")
    ax.set_xlabel(proj.names[0])
    ax.set_ylabel(proj.names[1])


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
