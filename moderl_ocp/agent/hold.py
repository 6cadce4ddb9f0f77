"""An episode that holds at the start instead of exploring (the guards' fallback): the
greedy step back to the start under the model, no plan, no new data."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from moderl_ocp.agent.decisions import EpisodeLevels
from moderl_ocp.agent.episode import episode_metrics, execute_episode
from moderl_ocp.agent.guards import HoldPolicy, held_plan
from moderl_ocp.agent.hover import hover_action
from moderl_ocp.agent.planning import Plan
from moderl_ocp.agent.risk import inferred_violation
from moderl_ocp.agent.rundir_write import write_episode

log = logging.getLogger(__name__)


def start_hover(model: Any, task: Any):
    """State → the action whose predicted next state is nearest the task's start (in
    expectation, the model's variance included), on the task's action box."""
    low, high = np.asarray(task.action_low), np.asarray(task.action_high)
    start = np.asarray(task.start, dtype=np.float64)
    return lambda state: hover_action(model, state, low, high, goal=start)


def held_episode(
    run: Any, i: int, lv: EpisodeLevels, reason: str, *, lost: bool, times: tuple[float, str]
) -> tuple[dict, Plan, bool]:
    """Execute episode ``i`` of ``run`` (a :class:`~moderl_ocp.agent.loop.ModeRLRun`) as a
    hold at the start and write its ``episodes/ep_<i>.npz``; returns (metrics, the held plan,
    whether the agent inferred a violation). ``lost`` marks a run that lost its footing;
    ``times`` are the episode's (training seconds, training status)."""
    if not any(m.get("held") for m in run.state.metrics) or lost:
        log.warning("episode %d holds at the start instead of exploring: %s", i, reason)
    sc = run.task
    plan = held_plan(sc.horizon, len(sc.action_low), "held")
    executed = execute_episode(run.env, sc, plan, HoldPolicy(start_hover(run.model, sc)))
    inferred = inferred_violation(run.model, executed["transitions"])
    metrics = episode_metrics(
        i, sc, run.settings.run.solved_distance, plan, executed, 0.0, lv.delta, times[0],
        times[1], 0.0, len(run.data),
    )  # fmt: skip
    metrics.update(
        inferred_violation=inferred, exploit=lv.exploit, mode_margin=lv.margin,
        risk_budget=None, held=True, lost_footing=lost, fallback_steps=0, hold_reason=reason,
    )  # fmt: skip
    ds = len(sc.start)
    write_episode(
        run.run_dir, i, actions=executed["actions"], pred_means=np.zeros((0, ds)),
        pred_covs=np.zeros((0, ds, ds)), pred_mode_probs=np.zeros(0),
        states=executed["states"], executed_actions=executed["actions"],
        modes=executed["modes"], **executed["mpc"],
    )  # fmt: skip
    return metrics, plan, inferred
