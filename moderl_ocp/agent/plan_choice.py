"""Which plan an episode executes: the exploit level's plan when it already reaches the
target, the episode's own plan, and, in the exploit phase, the problem of the agent's
exploring success when the exploit level cannot reach the target."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from moderl_ocp.agent.decisions import (
    EpisodeLevels,
    exploit_levels,
    plans_both_starts,
    tries_exploit_first,
)
from moderl_ocp.agent.planning import Plan, Planner, reaches

log = logging.getLogger(__name__)

#: what :func:`choose_plan` needs of the exploring success: its snapshot, planned actions
#: and levels (β, δ, margin, budget), read only when the exploit level falls short
SuccessInputs = Callable[[], tuple[Any, Any, EpisodeLevels]]


def choose_plan(
    planner: Planner, snap, lv: EpisodeLevels, warm_start, *, episode: int, repeat: bool,
    explore_success: SuccessInputs | None = None,
) -> tuple[Plan | None, EpisodeLevels, bool]:  # fmt: skip
    """The plan episode ``episode`` executes, the levels it was planned at, and whether it
    is the exploring success's problem.

    * An exploring episode (``exploit_when_reachable``) exploits when the exploit level's
      plan reaches the target.
    * Otherwise the episode is planned at its own levels ``lv``.
    * An exploit episode that repeats no exploit success and whose plan falls short of
      the target (``exploit_model="success"``): the exploring success's problem, solved
      greedily (β = 0) at that episode's δ and margin on that episode's model, warm-started
      from its plan. The exploit level is tighter than the exploring one, and its safe set
      may not yet join the start to the target though the exploring success found a way.
      Used only when that plan reaches the target too.
    """
    s, guard = planner.settings, planner.settings.guard.footing_guard
    if tries_exploit_first(s, lv.exploit):
        lx = exploit_levels(s, episode, planner.task.horizon)
        plan = planner.reachable_plan(snap, lx, warm_start)
        if plan is not None:
            return plan, lx, False
    plan = planner.plan(
        snap, warm_start=warm_start, both_starts=plans_both_starts(s, lv.exploit, repeat),
        refuse_unsafe_start=guard, beta=lv.beta, delta=lv.delta, risk_budget=lv.budget,
        margin=lv.margin,
    )  # fmt: skip
    fallback = lv.exploit and not repeat and explore_success is not None
    if not fallback or plan is None or reaches(plan, planner.task.target, s.run.solved_distance):
        return plan, lv, False
    snap_s, actions_s, lv_s = explore_success()
    lv_s = replace(lv_s, exploit=True, beta=0.0)
    again = planner.plan(
        snap_s, warm_start=actions_s, both_starts=False, refuse_unsafe_start=guard, beta=0.0,
        delta=lv_s.delta, risk_budget=lv_s.budget, margin=lv_s.margin,
    )  # fmt: skip
    if not reaches(again, planner.task.target, s.run.solved_distance):
        return plan, lv, False
    log.info(
        "the exploit level falls short of the target: the exploring success's problem "
        "(δ %.3g) reaches it", lv_s.delta,
    )  # fmt: skip
    return again, lv_s, True
