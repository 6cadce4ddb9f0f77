"""One executed episode: the rollout in the environment (open loop or MPC, with the
optional terminal probe) and its line of ``metrics.jsonl``."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from moderl_ocp.agent.decisions import probe_count
from moderl_ocp.agent.hover import hover_action
from moderl_ocp.agent.planning import Plan
from moderl_ocp.agent.rundir_write import to_jsonable
from moderl_ocp.envs import Scenario, Task, Transitions
from moderl_ocp.ocp.problem import constraint_level

log = logging.getLogger(__name__)

#: the mode recorded when the env does not report ``info["mode"]``
UNKNOWN_MODE = -1


def _mode(info: dict) -> int:
    mode = info.get("mode")
    return UNKNOWN_MODE if mode is None else int(mode)


def _applied(info: dict, a: np.ndarray, sc: Task | Scenario) -> np.ndarray:
    """The action the env applied: its ``info["clipped_action"]``, else ``a`` clipped to the
    task's box."""
    if "clipped_action" in info:
        return np.asarray(info["clipped_action"], dtype=np.float64)
    return np.clip(np.asarray(a, dtype=np.float64), sc.action_low, sc.action_high)


def execute_episode(
    env: Any, sc: Task | Scenario, plan: Plan, policy: Any = None, probe_final: int = 0,
    hover: Callable[[np.ndarray], np.ndarray] | None = None,
    dwell_continues: Callable[[np.ndarray], bool] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Run one episode: ``plan.result.actions`` open loop, or ``policy(state)`` (an ``MPC``) if
    given. With ``probe_final`` = n ≥ 1 (True: 1) n more actions are taken from s_T
    (``hover(state)``, else zero; fewer if the env ends first) and kept as transitions;
    they are not in ``states`` nor in the return. The states the dwell passes through
    after s_T (the inputs of probes 2..n) are in ``dwell_modes``, and a violation there
    is the episode's; the last probe's next state counts for nothing. With
    ``dwell_continues``, probes 2..n are taken only while it accepts the current state
    (``probe.dwell_guard``). Modes the env does not report (no ``info["mode"]``) are
    recorded as -1."""
    obs, info = env.reset()
    obs = np.asarray(obs, dtype=np.float64)
    states, actions, modes = [obs], [], [_mode(info)]
    next_states = []
    mpc_time = 0.0
    total = 0.0
    terminated = truncated = False
    for t in range(sc.horizon):
        if policy is not None:
            t0 = time.perf_counter()
            a = policy(obs)
            mpc_time += time.perf_counter() - t0
        else:
            a = np.array(plan.result.actions[t])  # a writable copy
        if not np.all(np.isfinite(a)):
            log.warning("non-finite action %s at step %d; holding still instead", a, t)
            a = np.zeros_like(np.asarray(sc.action_low))
        nxt, _, terminated, truncated, info = env.step(a)
        nxt = np.asarray(nxt, dtype=np.float64)
        applied = _applied(info, a, sc)
        total += sc.reward(obs, applied)
        actions.append(applied)
        next_states.append(nxt)
        states.append(nxt)
        modes.append(_mode(info))
        obs = nxt
        if terminated or truncated:
            break
    total += sc.terminal_reward(obs)
    probes = _probe(env, sc, obs, modes[-1], int(probe_final), terminated or truncated, hover,
                    dwell_continues)  # fmt: skip
    mpc_record = _mpc_record(policy)
    states_arr = np.array(states)
    transitions = _transitions(states_arr, actions, next_states, modes, probes)
    if probes:
        mpc_record["probe_state"] = np.asarray(probes[-1][2])
        mpc_record["dwell_modes"] = np.array([p[3] for p in probes[1:]], dtype=int)
    return {
        "states": states_arr, "actions": np.array(actions), "modes": np.array(modes),
        "return": total, "transitions": transitions, "mpc_solve_time_s": mpc_time,
        "terminated": bool(terminated), "mpc": mpc_record,
        "risk_spent": float(policy.risk_spent) if policy is not None else None,
        "dwell_modes": mpc_record.get("dwell_modes", np.zeros(0, dtype=int)),
    }  # fmt: skip


def _probe(env: Any, sc: Task | Scenario, obs: np.ndarray, mode: int, steps: int,
           ended: bool, hover: Callable | None,
           dwell_continues: Callable | None = None) -> list[tuple]:  # fmt: skip
    """Up to ``steps`` probe actions from s_T (``hover(s)``, else zero), as (s, a, s',
    mode at s) tuples; none after the episode ended, and no more once the env ends or, from
    the second on, once ``dwell_continues`` refuses the current state."""
    probes: list[tuple] = []
    zero = np.clip(np.zeros(len(sc.action_low)), sc.action_low, sc.action_high)
    while len(probes) < steps and not ended:
        if probes and dwell_continues is not None and not dwell_continues(obs):
            log.info("the dwell stops after %d probe actions: the model puts the state "
                     "below the level", len(probes))  # fmt: skip
            break
        a = zero if hover is None else np.clip(hover(obs), sc.action_low, sc.action_high)
        nxt, _, terminated, truncated, info = env.step(a)
        nxt = np.asarray(nxt, dtype=np.float64)
        probes.append((obs, _applied(info, a, sc), nxt, mode))
        obs, mode, ended = nxt, _mode(info), terminated or truncated
    return probes


def probe_hover(settings: Any, model: Any, task: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    """The terminal probe's action rule: None (the zero action) for a single probe step,
    else ``state → hover_action(model, state, …)`` on the task's action box, so that a
    dwell of ``probe_steps`` stays at s_T (a zero action may drift: 0.4 per step on the
    paper task); on a task that names its ``mode_axes`` the dwell holds those coordinates
    (the point mass brakes instead of coasting on at its arrival velocity)."""
    if probe_count(settings) <= 1:
        return None
    low, high = np.asarray(task.action_low), np.asarray(task.action_high)
    return lambda state: hover_action(model, state, low, high, hold_axes=task.mode_axes)


def dwell_rule(settings: Any, model: Any, level: float) -> Callable[[np.ndarray], bool] | None:
    """``probe.dwell_guard``: state → whether the dwell may go on from it, Pr(α = k* | s)
    ≥ ``level`` under ``model``; None without the guard or without a dwell."""
    if not settings.probe.dwell_guard or probe_count(settings) <= 1:
        return None

    def continues(state: np.ndarray) -> bool:
        s = np.asarray(state, dtype=np.float64).reshape(1, -1)
        return bool(np.asarray(model.predict_mode_probability(s))[0, model.desired_mode] >= level)

    return continues


def probe_rules(
    settings: Any, model: Any, task: Any, delta: float
) -> tuple[int, Callable[[np.ndarray], np.ndarray] | None, Callable[[np.ndarray], bool] | None]:
    """The terminal probe of an episode planned at per-step ``delta``: how many actions
    (:func:`~moderl_ocp.agent.decisions.probe_count`), the hover rule
    (:func:`probe_hover`) and the dwell guard at the episode's level (:func:`dwell_rule`),
    the last three arguments of :func:`execute_episode`."""
    level = constraint_level(delta, task.horizon, settings.plan.risk)
    return (probe_count(settings), probe_hover(settings, model, task),
            dwell_rule(settings, model, level))  # fmt: skip


def _mpc_record(policy: Any) -> dict[str, np.ndarray]:
    """Per MPC step: solved, recovered, constraint violation and committed risk."""
    steps = policy.steps if policy is not None else []
    return {
        "mpc_success": np.array([st.result.success for st in steps], dtype=bool),
        "mpc_recovered": np.array([st.recovered for st in steps], dtype=bool),
        "mpc_violation": np.array([st.result.max_violation for st in steps], dtype=np.float64),
        "mpc_committed_risk": np.array([st.committed_risk for st in steps], dtype=np.float64),
    }


def _transitions(
    states: np.ndarray, actions: list, next_states: list, modes: list, probes: list[tuple]
) -> Transitions:
    """The episode's transitions, plus the terminal probe's (s, a, s', mode) ones if taken;
    modes are dropped when the env reported none."""
    t_states, t_actions = list(states[:-1]), list(actions)
    t_next, t_modes = list(next_states), list(modes[:-1])
    for probe in probes:
        t_states.append(probe[0])
        t_actions.append(probe[1])
        t_next.append(probe[2])
        t_modes.append(probe[3])
    known = np.array(t_modes)
    return Transitions(
        np.array(t_states), np.array(t_actions), np.array(t_next),
        None if np.all(known == UNKNOWN_MODE) else known,
    )  # fmt: skip


def episode_metrics(
    i: int, scenario: Task | Scenario, solved_distance: float, plan: Plan, ex: dict, beta: float,
    delta: float, train_time: float, train_status: str, solve_time: float, dataset_size: int,
) -> dict:  # fmt: skip
    """The ``metrics.jsonl`` object of episode ``i`` (see docs/agent.md, "Metrics").
    ``violated`` and ``success`` are None when the env did not report every mode."""
    final, r = ex["states"][-1], plan.result
    dist = float(np.linalg.norm(final - np.array(scenario.target)))
    k_star = scenario.desired_mode
    modes = np.concatenate([ex["modes"], ex.get("dwell_modes", [])]).astype(int)
    violated = None if np.any(modes == UNKNOWN_MODE) else bool(np.any(modes != k_star))
    reached = bool(dist <= solved_distance and not ex["terminated"])
    return to_jsonable({
        "episode": i,
        "return": float(ex["return"]),
        "violated": violated,
        "reached_target": reached,
        "success": None if violated is None else (reached and not violated),
        "summed_risk": float(r.summed_risk),
        "mpc_risk_spent": ex["risk_spent"],
        "final_distance": dist,
        "min_pred_mode_prob": float(np.min(r.mode_probs)) if len(r.mode_probs) else math.nan,
        "train_time_s": float(train_time),
        "solve_time_s": float(solve_time),
        "solver_status": r.status,
        "solver_success": bool(r.success),
        "iterations": int(r.iterations),
        "plan_warm_start": r.warm_start,
        "plan_target": None if plan.target is None else list(plan.target),
        "train_status": train_status,
        "dataset_size": dataset_size,
        "steps": int(len(ex["actions"])),
        "beta": float(beta),
        "delta": float(delta),
        "entropy": float(r.entropy),
        "max_violation": float(r.max_violation),
        "mpc_failed_steps": int(np.sum(~ex["mpc"]["mpc_success"])),
        "mpc_recovered_steps": int(np.sum(ex["mpc"]["mpc_recovered"])),
    })  # fmt: skip
