"""The hover action of the terminal probe's dwell: the action whose predicted state change
under the desired mode's GP is smallest, so that the agent stays at s_T and the gating
gets several observations where the plan met the frontier of what it knows.

On a system with inertia (the point mass: p' = p + v·dt) the next position does not
depend on the action, and the smallest one-step change is to coast on. When the task
names the coordinates its modes depend on (``Task.mode_axes``), the dwell holds those
instead: the action that, taken twice, moves them least, which brakes."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import qmc

#: candidate actions scored per call (a scrambled Sobol set over the action box, plus 0)
HOVER_CANDIDATES = 1024


def hover_action(
    model: Any, state: np.ndarray, low: np.ndarray, high: np.ndarray, seed: int = 0,
    goal: np.ndarray | None = None, hold_axes: tuple[int, ...] | None = None,
) -> np.ndarray:  # fmt: skip
    """The action in [low, high] with the smallest ‖E[Δs | state, a]‖ under the desired
    expert (with ``goal``: the smallest expected ‖s' − goal‖², the model's variance of Δs
    included, so that the greedy step back to ``goal`` keeps to actions the data pin
    down; with ``hold_axes``: the smallest change of those coordinates over two steps of
    the same action, E-means chained, so that a system with inertia brakes): the best of
    the zero action (clipped to the box) and ``HOVER_CANDIDATES`` Sobol points of the box,
    then of as many in a box of one point spacing round it (fixed ``seed``:
    deterministic)."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    state = np.asarray(state, dtype=np.float64).reshape(1, -1)
    sobol = qmc.Sobol(d=len(low), scramble=True, seed=seed).random(HOVER_CANDIDATES)
    best = np.clip(np.zeros_like(low), low, high)
    spacing = 2 * (high - low) / HOVER_CANDIDATES ** (1 / len(low))
    lo, hi = low, high
    for _ in range(2):  # the whole box, then one spacing round the best
        actions = np.vstack([best, lo + sobol * (hi - lo)])
        mean, var = model.predict_experts_delta(
            np.hstack([np.repeat(state, len(actions), axis=0), actions])
        )
        step = np.asarray(mean)[model.desired_mode]
        if hold_axes is not None and goal is None:  # two steps of a: E[s''] − s on the axes
            after = np.repeat(state, len(actions), axis=0) + step
            second, _ = model.predict_experts_delta(np.hstack([after, actions]))
            moved = step + np.asarray(second)[model.desired_mode]
            score = np.linalg.norm(moved[:, list(hold_axes)], axis=1)
        elif goal is None:
            score = np.linalg.norm(step, axis=1)
        else:  # E‖s' − goal‖²: the miss of the mean plus the model's variance of Δs
            miss = state + step - np.asarray(goal, dtype=np.float64)
            score = np.sum(miss**2, axis=1) + np.sum(np.asarray(var)[model.desired_mode], axis=1)
        best = actions[int(np.argmin(score))]
        lo, hi = np.maximum(best - spacing / 2, low), np.minimum(best + spacing / 2, high)
    return best
