"""Initial data collection D0 (paper §3, App. C): random actions from the start state."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from moderl_ocp.envs.task import Task
from moderl_ocp.envs.transitions import Transitions


def task_of(env: gym.Env, task: Task | None = None) -> Task:
    """``task`` if given, else the env's own (``env.unwrapped.task``, as the shipped
    environments have); TypeError when neither exists."""
    if task is not None:
        if not isinstance(task, Task):
            raise TypeError(f"task must be a moderl_ocp.envs.Task; got {type(task).__name__}")
        return task
    base = getattr(env, "unwrapped", env)
    own = getattr(base, "task", None)
    if not isinstance(own, Task):
        raise TypeError(
            f"env {type(base).__name__} has no moderl_ocp Task; pass task=Task(...) "
            "(start, horizon, action bounds, ...)"
        )
    return own


def check_box_env(env: gym.Env, task: Task) -> None:
    """TypeError/ValueError unless ``env`` has Box observation and action spaces of the
    task's state and action dimensions."""
    obs, act = env.observation_space, env.action_space
    for name, space, dim in (
        ("observation", obs, task.state_dim),
        ("action", act, task.action_dim),
    ):
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(
                f"env.{name}_space must be a gymnasium.spaces.Box; got {type(space).__name__}"
            )
        if space.shape != (dim,):
            raise ValueError(
                f"env.{name}_space has shape {space.shape} but the task {task.name!r} needs ({dim},)"
            )


def collect_initial_dataset(
    env: gym.Env,
    num_trajectories: int = 50,
    width: float = 1.0,
    seed: int | None = None,
    action_scale: float = 0.5,
    min_transitions: int = 0,
    task: Task | None = None,
) -> Transitions:
    """Random-action trajectories from s0, each stopped when it leaves S0 = s0 ± width.

    Each trajectory starts where ``env.reset`` puts it (the task's start state) and takes
    uniformly random actions in the task's action box shrunk by ``action_scale`` about its
    centre (full-range actions of ±7 leave S0 in a single step; 0.5 gives D0 sizes like the
    paper's 109). It stops after the transition that leaves S0 (so every recorded *state*
    lies in S0), when the episode ends, or after T steps.

    Args:
        env: any Gymnasium env with Box observation and action spaces (possibly wrapped);
            ``info["mode"]``, when the env reports it, is kept for evaluation only.
        num_trajectories: number of random trajectories N0 (≥ 1).
        width: half-width of the box S0 around the start state (> 0).
        seed: seeds both the environment noise and the random actions.
        action_scale: fraction of the action box to sample from, in (0, 1].
        min_transitions: keep adding trajectories beyond ``num_trajectories`` until D0
            holds at least this many transitions (e.g. the number of inducing points).
        task: the task (start, horizon, action box); default the env's own ``task``.

    Returns:
        The ``Transitions`` (states, actions, next_states, hidden modes or None when the env
        reports none; -1 for single unknown entries).
    """
    if int(num_trajectories) != num_trajectories or num_trajectories < 1:
        raise ValueError(f"num_trajectories must be an integer >= 1; got {num_trajectories!r}")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be a positive number; got {width!r}")
    if not (np.isfinite(action_scale) and 0 < action_scale <= 1):
        raise ValueError(f"action_scale must be in (0, 1]; got {action_scale!r}")
    task = task_of(env, task)
    check_box_env(env, task)
    rng = np.random.default_rng(seed)
    centre = 0.5 * (np.array(task.action_low) + np.array(task.action_high))
    half = 0.5 * (np.array(task.action_high) - np.array(task.action_low)) * action_scale
    low, high = centre - half, centre + half
    s0 = np.array(task.start)
    states, actions, next_states, modes = [], [], [], []
    i = -1
    while i + 1 < num_trajectories or len(states) < min_transitions:
        i += 1
        if i > 100 * max(num_trajectories, min_transitions):
            raise RuntimeError("collect_initial_dataset: could not reach min_transitions")
        obs, info = env.reset(seed=None if seed is None else int(seed) * 100_003 + i)
        obs = np.asarray(obs, dtype=np.float64)
        for _ in range(task.horizon):
            a = rng.uniform(low, high)
            mode = info.get("mode", -1)
            nxt, _, terminated, truncated, info = env.step(a)
            nxt = np.asarray(nxt, dtype=np.float64)
            states.append(obs)
            actions.append(
                info.get("clipped_action", np.clip(a, task.action_low, task.action_high))
            )
            next_states.append(nxt)
            modes.append(mode)
            obs = nxt
            if terminated or truncated or np.any(np.abs(nxt - s0) >= width):
                break
    known = np.array(modes)
    return Transitions(
        np.array(states), np.array(actions), np.array(next_states),
        None if np.all(known < 0) else known,
    )  # fmt: skip
