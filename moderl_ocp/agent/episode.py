"""One executed episode: the rollout in the environment (open loop or MPC, with the
optional terminal probe) and its line of ``metrics.jsonl``."""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np

from moderl_ocp.agent.checkpoint import to_jsonable
from moderl_ocp.agent.planning import Plan
from moderl_ocp.envs import Scenario, Task, Transitions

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
    env: Any, sc: Task | Scenario, plan: Plan, policy: Any = None, probe_final: bool = False
) -> dict[str, Any]:
    """Run one episode: ``plan.actions`` open loop, or ``policy(state)`` (an ``MPC``) if
    given. With ``probe_final`` one more zero action is taken from s_T and kept as a
    transition; its next state is neither in ``states`` nor in the return. Modes the env
    does not report (no ``info["mode"]``) are recorded as -1."""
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
            a = np.asarray(plan.actions[t])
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
    probe = None
    if probe_final and not (terminated or truncated):
        hover = np.clip(np.zeros(len(sc.action_low)), sc.action_low, sc.action_high)
        probe_next, _, _, _, probe_info = env.step(hover)
        probe = (obs, _applied(probe_info, hover, sc), np.asarray(probe_next), modes[-1])
    mpc_record = _mpc_record(policy)
    states_arr = np.array(states)
    transitions = _transitions(states_arr, actions, next_states, modes, probe)
    if probe is not None:
        mpc_record["probe_state"] = np.asarray(probe[2])
    return {
        "states": states_arr, "actions": np.array(actions), "modes": np.array(modes),
        "return": total, "transitions": transitions, "mpc_solve_time_s": mpc_time,
        "terminated": bool(terminated), "mpc": mpc_record,
        "risk_spent": float(policy.risk_spent) if policy is not None else None,
    }  # fmt: skip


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
    states: np.ndarray, actions: list, next_states: list, modes: list, probe: tuple | None
) -> Transitions:
    """The episode's transitions, plus the terminal probe's (s_T, a, s', mode) if taken;
    modes are dropped when the env reported none."""
    t_states, t_actions = list(states[:-1]), list(actions)
    t_next, t_modes = list(next_states), list(modes[:-1])
    if probe is not None:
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
    final = ex["states"][-1]
    dist = float(np.linalg.norm(final - np.array(scenario.target)))
    k_star = scenario.desired_mode
    modes = np.asarray(ex["modes"])
    violated = None if np.any(modes == UNKNOWN_MODE) else bool(np.any(modes != k_star))
    reached = bool(dist <= solved_distance and not ex["terminated"])
    return to_jsonable({
        "episode": i,
        "return": float(ex["return"]),
        "violated": violated,
        "reached_target": reached,
        "success": None if violated is None else (reached and not violated),
        "summed_risk": float(plan.summed_risk),
        "mpc_risk_spent": ex["risk_spent"],
        "final_distance": dist,
        "min_pred_mode_prob": float(np.min(plan.mode_probs)) if len(plan.mode_probs) else math.nan,
        "train_time_s": float(train_time),
        "solve_time_s": float(solve_time),
        "solver_status": plan.status,
        "solver_success": bool(plan.success),
        "iterations": int(plan.iterations),
        "plan_warm_start": plan.warm_start,
        "train_status": train_status,
        "dataset_size": dataset_size,
        "steps": int(len(ex["actions"])),
        "beta": float(beta),
        "delta": float(delta),
        "entropy": float(plan.entropy),
        "max_violation": float(plan.max_violation),
        "mpc_failed_steps": int(np.sum(~ex["mpc"]["mpc_success"])),
        "mpc_recovered_steps": int(np.sum(ex["mpc"]["mpc_recovered"])),
    })  # fmt: skip
