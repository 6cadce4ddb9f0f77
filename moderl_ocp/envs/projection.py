"""A 2-D view of an N-D task: two named state coordinates, the others held at the start.

Figures of a 2-D task show the state plane itself; for any other state dimension they show
the plane of ``task.plot_axes`` (named by ``task.state_names``), with the gating maps
evaluated at states whose remaining coordinates are those of the start state s0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Projection:
    """The plane figures draw on.

    Attributes:
        axes: the two state indices (i, j) on the figure's x and y axes.
        names: their names.
        low: (2,) domain lower corner on the plane.
        high: (2,) domain upper corner on the plane.
        base: (Ds,) the state whose other coordinates the plane's points take.
    """

    axes: tuple[int, int]
    names: tuple[str, str]
    low: np.ndarray
    high: np.ndarray
    base: np.ndarray

    @classmethod
    def of(cls, task: Any) -> Projection:
        """The projection of a Task or Scenario (``plot_axes``, ``state_names``)."""
        axes = tuple(getattr(task, "plot_axes", (0, 1)))
        n = len(task.start)
        names = tuple(getattr(task, "state_names", None) or [f"s{i}" for i in range(n)])
        if n == 2 and names == ("s0", "s1"):
            names = ("x", "y")
        i, j = axes
        lo, hi = np.array(task.domain_low), np.array(task.domain_high)
        return cls(
            (i, j), (names[i], names[j]), lo[[i, j]], hi[[i, j]], np.array(task.start, float)
        )

    def embed(self, points: np.ndarray) -> np.ndarray:
        """(N, Ds) states of (N, 2) points on the plane."""
        pts = np.asarray(points, dtype=np.float64)
        out = np.tile(self.base, (pts.shape[0], 1))
        out[:, list(self.axes)] = pts
        return out

    def points(self, states: np.ndarray) -> np.ndarray:
        """(N, 2) coordinates of (N, Ds) states on the plane."""
        return np.asarray(states)[:, list(self.axes)]

    def covariances(self, covs: np.ndarray) -> np.ndarray:
        """(N, 2, 2) marginal covariances on the plane of (N, Ds, Ds) ones."""
        idx = np.array(self.axes)
        return np.asarray(covs)[:, idx[:, None], idx[None, :]]
