"""Initial data collection D0 (paper §3, App. C): random actions from the start state."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from moderl_ocp.envs.quadcopter import QuadcopterNavigation
from moderl_ocp.envs.transitions import Transitions


def _unwrap(env: gym.Env) -> QuadcopterNavigation:
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, QuadcopterNavigation):
        raise TypeError(
            f"env must be a QuadcopterNavigation (or a wrapper of one); got {type(base).__name__}"
        )
    return base


def collect_initial_dataset(
    env: gym.Env,
    num_trajectories: int = 50,
    width: float = 1.0,
    seed: int | None = None,
    action_scale: float = 0.5,
    min_transitions: int = 0,
) -> Transitions:
    """Random-action trajectories from s0, each stopped when it leaves S0 = s0 ± width.

    Each trajectory starts at the scenario's start state and takes uniformly random
    actions in the action box shrunk by ``action_scale`` about its centre (full-range
    actions of ±7 leave S0 in a single step; 0.5 gives D0 sizes like the paper's 109). It stops after the transition that leaves S0 (so
    every recorded *state* lies in S0), when the episode ends, or after T steps.

    Args:
        env: a ``QuadcopterNavigation`` (possibly wrapped).
        num_trajectories: number of random trajectories N0 (≥ 1).
        width: half-width of the box S0 around the start state (> 0).
        seed: seeds both the environment noise and the random actions.
        action_scale: fraction of the action box to sample from, in (0, 1].
        min_transitions: keep adding trajectories beyond ``num_trajectories`` until D0
            holds at least this many transitions (e.g. the number of inducing points).

    Returns:
        The ``Transitions`` (states, actions, next_states, hidden modes).
    """
    if int(num_trajectories) != num_trajectories or num_trajectories < 1:
        raise ValueError(f"num_trajectories must be an integer >= 1; got {num_trajectories!r}")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be a positive number; got {width!r}")
    if not (np.isfinite(action_scale) and 0 < action_scale <= 1):
        raise ValueError(f"action_scale must be in (0, 1]; got {action_scale!r}")
    base = _unwrap(env)
    scenario = base.scenario
    rng = np.random.default_rng(seed)
    centre = 0.5 * (np.array(scenario.action_low) + np.array(scenario.action_high))
    half = 0.5 * (np.array(scenario.action_high) - np.array(scenario.action_low)) * action_scale
    low, high = centre - half, centre + half
    s0 = np.array(scenario.start)
    states, actions, next_states, modes = [], [], [], []
    i = -1
    while i + 1 < num_trajectories or len(states) < min_transitions:
        i += 1
        if i > 100 * max(num_trajectories, min_transitions):
            raise RuntimeError("collect_initial_dataset: could not reach min_transitions")
        obs, info = env.reset(seed=None if seed is None else int(seed) * 100_003 + i)
        for _ in range(scenario.horizon):
            a = rng.uniform(low, high)
            mode = scenario.mode_at(obs)
            nxt, _, terminated, truncated, info = env.step(a)
            states.append(obs)
            actions.append(info.get("clipped_action", a))
            next_states.append(nxt)
            modes.append(mode)
            obs = nxt
            if terminated or truncated or np.any(np.abs(nxt - s0) >= width):
                break
    return Transitions(np.array(states), np.array(actions), np.array(next_states), np.array(modes))
