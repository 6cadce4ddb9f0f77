"""The agent's closed-loop risk bookkeeping: the calibrated summed-risk budget
(``risk="episode"``), the calibrated per-step δ (``per_step``, ``joint``) and the label-free judgement of whether an episode left the desired mode (docs/agent.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from moderl_ocp.agent.settings import AgentSettings


@dataclass(frozen=True)
class EpisodeLevels:
    """What one episode plans with.

    Attributes:
        exploit: the episode belongs to the exploit phase (``AgentSettings.exploit_after``).
        beta: the exploration weight β_i (0 when exploiting).
        target_delta: δ_i of the schedule (or ``exploit_delta``): what the calibration
            steers the episode frequency to.
        delta: the δ of the per-step levels after the calibration.
        margin: the mode margin r (``exploit_margin`` when exploiting, if set).
        budget: the summed-risk budget of ``risk="episode"``; None otherwise.
    """

    exploit: bool
    beta: float
    target_delta: float
    delta: float
    margin: float
    budget: float | None


def violation_allowance(delta: float, episodes: int) -> int:
    """⌊δ · episodes⌋: the most episodes the agent may infer to have left the desired mode
    over a run of ``episodes`` and still keep its fraction ≤ δ."""
    return int(math.floor(delta * episodes + 1e-9))


def paced_delta(delta: float, allowed: int, inferred: int) -> float:
    """``budget_pacing``: δ scaled by the share of the violation allowance still unspent,
    δ · (allowed − inferred) / allowed (δ itself when nothing is allowed or left)."""
    if allowed <= 0 or inferred <= 0:
        return float(delta)
    return float(delta * max(allowed - inferred, 1) / allowed)


def episode_levels(
    settings: AgentSettings,
    episode: int,
    *,
    reached_before: bool,
    agent_succeeded: bool,
    log_offset: float,
    horizon: int,
    inferred: int = 0,
) -> EpisodeLevels:
    """The β, δ, margin and budget of episode ``episode`` under ``settings``, given whether
    an earlier episode reached the target, whether the agent inferred a success of its own,
    the calibration's log offset, and how many episodes it inferred to have violated."""
    after = settings.exploit_after
    exploit = (after == "success" and agent_succeeded) or (after == "reached" and reached_before)
    beta = 0.0 if exploit else settings.beta_for(episode, reached_before)
    target = float(settings.delta_schedule(episode))
    if exploit and settings.exploit_delta is not None:
        target = float(settings.exploit_delta)
    elif settings.budget_pacing and not exploit:
        target = paced_delta(target, violation_allowance(settings.delta, settings.episodes),
                             inferred)  # fmt: skip
    delta = calibrated_delta(settings.risk, target, log_offset, exploit)
    return EpisodeLevels(
        exploit=bool(exploit), beta=float(beta), target_delta=target, delta=delta,
        margin=settings.margin_for(exploit),
        budget=risk_budget(settings.risk, delta, log_offset, horizon, exploit),
    )  # fmt: skip


def exploit_levels(settings: AgentSettings, episode: int, horizon: int) -> EpisodeLevels:
    """The levels episode ``episode`` would exploit with (β = 0, ``exploit_delta`` or the
    schedule's δ, the exploit margin, the uncalibrated budget), whatever its phase."""
    delta = float(settings.delta_schedule(episode))
    if settings.exploit_delta is not None:
        delta = float(settings.exploit_delta)
    return EpisodeLevels(
        exploit=True, beta=0.0, target_delta=delta, delta=delta,
        margin=settings.margin_for(True),
        budget=risk_budget(settings.risk, delta, 0.0, horizon, True),
    )  # fmt: skip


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


def inferred_violation(model: Any, transitions: Any) -> bool:
    """Whether ``model`` attributes any of the transitions to a mode other than k*
    (responsibility Pr(α = k* | s, a, s') < 1/2): the agent's own judgement, without labels."""
    if model is None or len(transitions) == 0:
        return False
    post = model.predict_responsibilities(
        transitions.states, transitions.actions, transitions.next_states
    )
    return bool(np.any(post[:, model.desired_mode] < 0.5))
