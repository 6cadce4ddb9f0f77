"""The agent's closed-loop risk bookkeeping: the calibrated summed-risk budget
(``risk="episode"``), the calibrated per-step δ (``per_step``, ``joint``) and the
label-free judgement of whether an episode left the desired mode (docs/agent.md). What an
episode plans with is decided in :mod:`moderl_ocp.agent.decisions`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def risk_budget(
    risk: str, delta: float, log_offset: float, horizon: int, exploit: bool
) -> float | None:
    """``risk="episode"``: δ_i · exp(log_offset), capped at T·δ_i (which the per-step cap
    1 − δ_i already implies), or δ_i when exploiting; None for the per-step risks."""
    if risk != "episode":
        return None
    if exploit:
        return float(delta)
    return float(delta * min(math.exp(log_offset), horizon))


#: The largest per-step δ the calibration hands out: a level 1 − δ ≥ ½ keeps "the desired
#: mode is the likelier one" at every planned state.
MAX_CALIBRATED_DELTA = 0.5


def calibrated_delta(risk: str, delta: float, log_offset: float, exploit: bool) -> float:
    """``per_step``/``joint``: the δ of this episode's levels, δ_i · exp(log_offset), at most
    :data:`MAX_CALIBRATED_DELTA` (δ_i itself when exploiting or for ``episode``, whose
    budget carries the calibration instead)."""
    if risk == "episode" or exploit:
        return float(delta)
    return float(min(delta * math.exp(log_offset), max(MAX_CALIBRATED_DELTA, delta)))


def calibration_step(rate: float, delta: float, violated: bool) -> float:
    """The change of the budget's log offset after one episode: η (δ − v̂) / δ."""
    return rate * (delta - float(violated)) / delta


def violation_states(model: Any, transitions: Any) -> np.ndarray:
    """The (N, Ds) states s of the transitions ``model`` attributes to a mode other than k*
    (responsibility Pr(α = k* | s, a, s') < 1/2); none for no model or no transitions."""
    if model is None or len(transitions) == 0:
        return np.asarray(transitions.states, dtype=np.float64)[:0]
    post = model.predict_responsibilities(
        transitions.states, transitions.actions, transitions.next_states
    )
    return np.asarray(transitions.states, dtype=np.float64)[post[:, model.desired_mode] < 0.5]


def inferred_violation(model: Any, transitions: Any) -> bool:
    """Whether ``model`` attributes any of the transitions to a mode other than k*: the
    agent's own judgement, without labels (:func:`violation_states`)."""
    return len(violation_states(model, transitions)) > 0
