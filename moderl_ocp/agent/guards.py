"""The safe preset's guards: the violation budget that keeps the promise when a task is not
solved, and the fallbacks of a run that has lost its footing (``AgentSettings.guard.budget_guard``,
``footing_guard``)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from moderl_ocp.agent.decisions import violation_allowance
from moderl_ocp.agent.planning import Plan
from moderl_ocp.ocp.result import OCPResult

log = logging.getLogger(__name__)

#: an MPC step whose failed solve leaves a constraint violation above this falls back
FALLBACK_VIOLATION = 1e-4


def hold_reason(settings: Any, metrics: list[dict]) -> str | None:
    """Why the next episode must hold at the start instead of exploring (None: it need not):
    the violation budget is spent (``budget_guard``), or the run has lost its footing in
    ``max_lost_episodes`` episodes (``footing_guard``)."""
    if settings.guard.budget_guard:
        inferred = sum(bool(m.get("inferred_violation")) for m in metrics)
        allowed = violation_allowance(settings.schedule.delta, settings.run.episodes)
        if inferred + 1 > allowed:
            return (
                f"the violation budget is spent: {inferred} of the {len(metrics)} episodes so far "
                f"left the desired mode by the model's own judgement, and one more would exceed "
                f"⌊δ · episodes⌋ = {allowed}"
            )
    if settings.guard.footing_guard:
        lost = sum(bool(m.get("lost_footing")) for m in metrics)
        if lost >= settings.guard.max_lost_episodes:
            return (
                f"the run has lost its footing in {lost} episodes (the model refused its own "
                "start, or most MPC steps failed)"
            )
    return None


class HoldPolicy:
    """State → the hold's action (the greedy step back to the start): the held episode stays
    there (no plan, no risk)."""

    def __init__(self, hover: Callable[[np.ndarray], np.ndarray]) -> None:
        self._hover = hover
        self.steps: list = []  # no MPC steps
        self.risk_spent = 0.0

    def __call__(self, state: np.ndarray) -> np.ndarray:
        return np.asarray(self._hover(np.asarray(state, dtype=np.float64)), dtype=np.float64)


def held_plan(horizon: int, action_dim: int, status: str) -> Plan:
    """The record of an episode that planned nothing (held at the start): zero actions, no
    predictions, ``status`` and no success."""
    nan = float("nan")
    result = OCPResult(
        actions=np.zeros((horizon, action_dim)), means=np.zeros((0, 0)),
        covariances=np.zeros((0, 0, 0)), mode_probs=np.zeros(0), objective=nan, cost=nan,
        entropy=0.0, entropy_kind=None, beta=0.0, probability_level=nan, status=status,
        success=False, iterations=0, solve_time_s=0.0, solver_time_s=0.0, max_violation=0.0,
        warm_start="",
    )  # fmt: skip
    return Plan(result=result, usable=False)


class GuardedPolicy:
    """An MPC policy whose failed, infeasible steps fall back: the next action of the last
    feasible plan (while it lasts), else the hover. ``fallbacks`` marks each step."""

    def __init__(
        self, mpc: Any, hover: Callable[[np.ndarray], np.ndarray], plan: Plan | None = None
    ) -> None:
        self.mpc = mpc
        self._hover = hover
        r = None if plan is None else plan.result
        feasible = r is not None and (r.success or r.max_violation <= FALLBACK_VIOLATION)
        # the last feasible plan's actions (the episode's own plan to begin with)
        self._safe_plan = np.array(r.actions) if feasible else None
        self._safe_t = 0  # the step that plan was made at
        self.fallbacks: list[bool] = []

    @property
    def steps(self) -> list:
        """The MPC's steps (:class:`~moderl_ocp.ocp.mpc.MPCStep`)."""
        return self.mpc.steps

    @property
    def risk_spent(self) -> float:
        """The MPC's committed risk over the episode."""
        return self.mpc.risk_spent

    @property
    def lost_footing(self) -> bool:
        """At least half of the episode's steps fell back."""
        return bool(self.fallbacks) and 2 * sum(self.fallbacks) >= len(self.fallbacks)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        action = self.mpc(state)
        step = self.mpc.steps[-1]
        t = len(self.fallbacks)
        result = step.result
        if result.success or result.max_violation <= FALLBACK_VIOLATION:
            self._safe_plan, self._safe_t = np.asarray(result.actions), t
            self.fallbacks.append(False)
            return action
        self.fallbacks.append(True)
        k = t - self._safe_t
        if self._safe_plan is not None and k < len(self._safe_plan):
            log.warning("MPC step %d failed (%s, violation %.2e): executing the last feasible "
                        "plan's action", t, result.status, result.max_violation)  # fmt: skip
            return self._safe_plan[k].copy()
        log.warning("MPC step %d failed (%s, violation %.2e) with no feasible plan left: "
                    "hovering", t, result.status, result.max_violation)  # fmt: skip
        return np.asarray(self._hover(np.asarray(state, dtype=np.float64)), dtype=np.float64)
