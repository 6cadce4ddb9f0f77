"""A 4-state point mass (position and velocity, acceleration-controlled) with a hidden
turbulent region: the package's second shipped system, with more states than actions."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from moderl_ocp.envs.regions import BallRegion
from moderl_ocp.envs.scenario import check_compatible
from moderl_ocp.envs.task import Task
from moderl_ocp.envs.world import World

#: names of the point mass's state coordinates
POINT_MASS_STATES = ("x", "y", "vx", "vy")


def point_mass_task() -> Task:
    """Fly from (0, −2) at rest to (0, 2) at rest in T = 20 steps of 0.2 s, accelerations in
    [−2, 2]²; the direct path crosses the turbulent disc of :func:`point_mass_world`."""
    return Task(
        name="point_mass",
        horizon=20,
        start=(0.0, -2.0, 0.0, 0.0),
        target=(0.0, 2.0, 0.0, 0.0),
        action_low=(-2.0, -2.0),
        action_high=(2.0, 2.0),
        domain_low=(-3.0, -3.0, -3.0, -3.0),
        domain_high=(3.0, 3.0, 3.0, 3.0),
        Q=(1.0, 1.0, 0.1, 0.1),
        R=(0.1, 0.1),
        H=(100.0, 100.0, 10.0, 10.0),
        initial_width=1.0,
        state_names=POINT_MASS_STATES,
        plot_axes=(0, 1),
    )


def point_mass_world() -> World:
    """A turbulent disc of radius 0.8 around the origin (on x, y): inside it the velocity is
    pushed sideways (mean −0.3 on v_x per step) with variance 0.02; outside, the noise is
    tiny (variance 1e-4 on velocity, 1e-6 on position)."""
    return World(
        dt=0.2,
        regions=(BallRegion(1, (0.0, 0.0), 0.8, axes=(0, 1)),),
        noise_mean=((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, -0.3, 0.05)),
        noise_var=((1e-6, 1e-6, 1e-4, 1e-4), (1e-4, 1e-4, 0.02, 0.02)),
    )


class PointMassNavigation(gym.Env):
    """A point mass in the plane with hidden, spatially switching turbulence.

    State s = (x, y, v_x, v_y), action a = (a_x, a_y) clipped to the task's box, and
    p' = p + v·dt + ε_p, v' = v + a·dt + ε_v with ε ~ N(μ_k, diag σ²_k), k = α(s).

    * Observation: the state, float64 (4,); reward as the task's (Eq. 33), plus the
      terminal term on the last step.
    * ``info["mode"]``: the true mode at the returned state (evaluation only);
      ``info["clipped_action"]``: the action applied.
    * Leaving the domain terminates; truncation after ``episode_steps`` (default T).

    Args:
        task: the task (default :func:`point_mass_task`).
        world: the world (default :func:`point_mass_world`); its noise has 4 entries.
        episode_steps: truncate after this many steps (default the task's horizon).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: Task | None = None,
        world: World | None = None,
        episode_steps: int | None = None,
    ) -> None:
        task = point_mass_task() if task is None else task
        world = point_mass_world() if world is None else world
        if not isinstance(task, Task) or not isinstance(world, World):
            raise TypeError(
                "task must be a moderl_ocp.envs.Task and world a moderl_ocp.envs.World; got "
                f"{type(task).__name__}, {type(world).__name__}"
            )
        if task.state_dim != 4 or task.action_dim != 2 or world.noise_dim != 4:
            raise ValueError(
                "PointMassNavigation needs a task with 4 states and 2 actions and a world with "
                f"4 noise entries; got {task.state_dim}, {task.action_dim}, {world.noise_dim}"
            )
        check_compatible(task, world, "PointMassNavigation")
        steps = task.horizon if episode_steps is None else episode_steps
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise ValueError(f"episode_steps must be None or an integer >= 1; got {steps!r}")
        self.task, self.world, self.episode_steps = task, world, int(steps)
        self.observation_space = spaces.Box(
            np.array(task.domain_low), np.array(task.domain_high), dtype=np.float64
        )
        self.action_space = spaces.Box(
            np.array(task.action_low), np.array(task.action_high), dtype=np.float64
        )
        self._mean = np.array(world.noise_mean)
        self._std = np.sqrt(np.array(world.noise_var))
        self._state = np.array(task.start)
        self._t, self._done = 0, False

    @property
    def state(self) -> np.ndarray:
        """(4,) the current state (a copy)."""
        return self._state.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset to the task's start state (or ``options["state"]``)."""
        super().reset(seed=seed)
        start = np.array(self.task.start)
        if options and "state" in options:
            start = np.asarray(options["state"], dtype=np.float64).reshape(-1)
            if start.shape != (4,) or not self.task.in_domain(start):
                raise ValueError(
                    f"options['state'] must be a (4,) state inside the domain; got {options['state']!r}"
                )
        self._state, self._t, self._done = start, 0, False
        return start.copy(), {"mode": self.world.mode_at(start), "t": 0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step; raises ``ResetNeeded`` after the episode has ended."""
        if self._done:
            raise ResetNeeded("PointMassNavigation.step called after the episode ended; reset()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite (2,) array; got {action!r}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        s, dt = self._state, self.world.dt
        k = self.world.mode_at(s)
        eps = self._mean[k] + self._std[k] * self.np_random.standard_normal(4)
        s_next = np.concatenate([s[:2] + s[2:] * dt, s[2:] + a * dt]) + eps
        reward = self.task.reward(s, a)
        self._t += 1
        terminated = not self.task.in_domain(s_next)
        truncated = (not terminated) and self._t >= self.episode_steps
        if terminated or truncated:
            reward += self.task.terminal_reward(s_next)
            self._done = True
        self._state = s_next
        info = {
            "mode": self.world.mode_at(s_next),
            "transition_mode": k,
            "t": self._t,
            "clipped_action": a.copy(),
        }
        return s_next.copy(), float(reward), terminated, truncated, info
