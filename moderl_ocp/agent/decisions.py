"""The per-episode decisions of a ModeRL run, made from its settings in one place: explore
or exploit, the levels an episode plans with (β, δ, margin, budget), which starts a plan
is solved from, whether the gating kernel is trained, how many probe actions follow the
plan. The settings themselves (:mod:`moderl_ocp.agent.settings`) hold only values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from moderl_ocp.agent.risk import calibrated_delta, risk_budget

if TYPE_CHECKING:
    from moderl_ocp.agent.settings import AgentSettings


@dataclass(frozen=True)
class EpisodeLevels:
    """What one episode plans with.

    Attributes:
        exploit: the episode belongs to the exploit phase (``exploit.exploit_after``).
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


def stalled_exploits(metrics: list[dict]) -> int:
    """Exploit-phase episodes (not held) since the last one that reached the target that
    did not reach it: what ``exploit.exploit_patience`` counts."""
    count = 0
    for m in reversed(metrics):
        if m["reached_target"]:
            break
        count += bool(m.get("exploit")) and not m.get("held")
    return count


def exploits(
    settings: AgentSettings, reached_before: bool, agent_succeeded: bool, stalled: int = 0
) -> bool:
    """Whether an episode belongs to the exploit phase (``exploit.exploit_after``), given
    whether an earlier episode reached the target, whether the agent inferred a success
    of its own, and how many exploit episodes since the last arrival did not reach it
    (:func:`stalled_exploits`; ``exploit_patience`` of them send a run without a success
    of its own back to exploring)."""
    after, patience = settings.exploit.exploit_after, settings.exploit.exploit_patience
    if after == "success":
        return agent_succeeded
    if after != "reached" or not reached_before:
        return False
    return agent_succeeded or patience is None or stalled < patience


def beta_for(settings: AgentSettings, episode: int, reached_before: bool) -> float:
    """β of an exploring ``episode``: the schedule, or ``beta_after_reached`` once the target
    has been reached in an earlier episode (when that is set)."""
    after = settings.schedule.beta_after_reached
    if reached_before and after is not None:
        return float(after)
    return settings.schedule.beta_schedule(episode)


def margin_for(settings: AgentSettings, exploit: bool) -> float:
    """The mode margin r of an episode: ``exploit_margin`` when exploiting (if set), else
    ``mode_margin``."""
    if exploit and settings.exploit.exploit_margin is not None:
        return float(settings.exploit.exploit_margin)
    return float(settings.plan.mode_margin)


def episode_levels(
    settings: AgentSettings,
    episode: int,
    *,
    reached_before: bool,
    agent_succeeded: bool,
    log_offset: float,
    horizon: int,
    inferred: int = 0,
    stalled: int = 0,
) -> EpisodeLevels:
    """The β, δ, margin and budget of episode ``episode`` under ``settings``, given whether
    an earlier episode reached the target, whether the agent inferred a success of its own,
    the calibration's log offset, how many episodes it inferred to have violated, and how
    many exploit episodes since the last arrival missed the target
    (:func:`stalled_exploits`)."""
    exploit = exploits(settings, reached_before, agent_succeeded, stalled)
    beta = 0.0 if exploit else beta_for(settings, episode, reached_before)
    sch, risk = settings.schedule, settings.plan.risk
    target = float(sch.delta_schedule(episode))
    if exploit and settings.exploit.exploit_delta is not None:
        target = float(settings.exploit.exploit_delta)
    elif settings.experimental.budget_pacing and not exploit:
        allowed = violation_allowance(sch.delta, settings.run.episodes)
        target = paced_delta(target, allowed, inferred)
    delta = calibrated_delta(risk, target, log_offset, exploit)
    return EpisodeLevels(
        exploit=bool(exploit), beta=float(beta), target_delta=target, delta=delta,
        margin=margin_for(settings, exploit),
        budget=risk_budget(risk, delta, log_offset, horizon, exploit),
    )  # fmt: skip


def exploit_levels(settings: AgentSettings, episode: int, horizon: int) -> EpisodeLevels:
    """The levels episode ``episode`` would exploit with (β = 0, ``exploit_delta`` or the
    schedule's δ, the exploit margin, the uncalibrated budget), whatever its phase."""
    delta = float(settings.schedule.delta_schedule(episode))
    if settings.exploit.exploit_delta is not None:
        delta = float(settings.exploit.exploit_delta)
    return EpisodeLevels(
        exploit=True, beta=0.0, target_delta=delta, delta=delta,
        margin=margin_for(settings, True),
        budget=risk_budget(settings.plan.risk, delta, 0.0, horizon, True),
    )  # fmt: skip


def tries_exploit_first(settings: AgentSettings, exploit: bool) -> bool:
    """Whether an exploring episode first solves the exploit phase's problem and exploits
    with it when it reaches the target (``exploit.exploit_when_reachable``)."""
    return settings.exploit.exploit_when_reachable and not exploit


def repeats_success(settings: AgentSettings, exploit: bool) -> bool:
    """Whether an exploit-phase episode repeats the agent's own success, when it has one
    (``exploit.exploit_model="success"``)."""
    return exploit and settings.exploit.exploit_model == "success"


def plans_both_starts(settings: AgentSettings, exploit: bool, repeat: bool) -> bool:
    """Whether an episode's plan is solved from the §5.1 warm start as well as from the last
    plan (``exploit.exploit_starts``): exploit-phase episodes that repeat no success."""
    return settings.exploit.exploit_starts == "both" and exploit and not repeat


def steers_to_frontier(settings: AgentSettings, beta: float) -> bool:
    """Whether an exploring plan (β > 0) steers to the frontier of an optimistic route
    instead of the target (``experimental.explore_target``)."""
    return settings.experimental.explore_target == "frontier" and beta > 0


def gating_kernel_rule(settings: AgentSettings) -> str:
    """The gating kernel's rule in force: ``experimental.gating_kernel_rule`` when set,
    else ``model.gating_kernel``."""
    return settings.experimental.gating_kernel_rule or settings.model.gating_kernel


def learns_gating_kernel(
    settings: AgentSettings, reached_before: bool, violated_before: bool = False
) -> bool:
    """Whether the retraining trains the gating kernel's hyperparameters, given whether an
    earlier episode reached the target and whether the agent inferred a violation in an
    earlier episode."""
    kind = gating_kernel_rule(settings)
    return (
        kind == "learned"
        or (kind.endswith("_after_reached") and reached_before)
        or (kind == "learned_after_violation" and violated_before)
    )


def gating_kernel_fixing(
    settings: AgentSettings, reached_before: bool, violated_before: bool = False
) -> tuple[bool, bool]:
    """(kernel fixed, variance fixed) of the retraining, the arguments of
    ``MixtureOfSVGPExperts.set_fix_gating_kernel``."""
    learn = learns_gating_kernel(settings, reached_before, violated_before)
    return not learn, gating_kernel_rule(settings) == "lengthscales_after_reached"


def probe_count(settings: AgentSettings) -> int:
    """Probe actions taken after the T planned steps: ``probe.probe_steps``, or 0 without
    ``probe.terminal_probe``."""
    return settings.probe.probe_steps if settings.probe.terminal_probe else 0
