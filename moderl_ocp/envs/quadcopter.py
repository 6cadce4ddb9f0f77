"""The velocity-controlled 2D quadcopter with hidden, spatially switching dynamic modes."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from moderl_ocp.envs.scenario import Scenario, paper_scenario


class QuadcopterNavigation(gym.Env):
    """Mode-constrained quadcopter navigation (paper App. B).

    State s = (x, y), action a = (v_x, v_y) (or any D = dim s = dim a) clipped to the scenario's box, and
    s' = s + a·dt + ε with ε ~ N(μ_k, diag(σ²_k)), k = α(s) the true mode at s.

    * Observation: the state alone, float64 (D,).
    * Reward: −(s − s_f)ᵀQ(s − s_f) − aᵀRa for the state s the action is taken in;
      the final step (truncation after ``horizon`` steps, or termination on leaving
      the domain) adds −(s_T − s_f)ᵀH(s_T − s_f).
    * ``info["mode"]``: the true mode at the returned state; ``info["transition_mode"]``:
      the mode that governed the step. For evaluation only, never for learning.
    * On leaving the domain the episode terminates and the observation is the state
      actually reached (which lies outside ``observation_space``).
    * After ``terminated`` or ``truncated``, ``step`` raises
      ``gymnasium.error.ResetNeeded`` until ``reset`` is called (Gymnasium's convention:
      the episode is over, the env needs a reset).

    Args:
        scenario: the task; defaults to :func:`paper_scenario`.
        render_mode: ``None`` or ``"rgb_array"``.
        episode_steps: truncate after this many steps (default: the scenario's horizon T).
            The ModeRL agent uses T + 1 for its terminal probe: one more step from s_T, so
            that the mode at the final state is observed like every other.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        scenario: Scenario | None = None,
        render_mode: str | None = None,
        episode_steps: int | None = None,
    ) -> None:
        if scenario is None:
            scenario = paper_scenario()
        if not isinstance(scenario, Scenario):
            raise TypeError(
                f"scenario must be a moderl_ocp.envs.Scenario; got {type(scenario).__name__}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}; got {render_mode!r}"
            )
        if episode_steps is None:
            episode_steps = scenario.horizon
        if (
            isinstance(episode_steps, bool)
            or not isinstance(episode_steps, int | np.integer)
            or episode_steps < 1
        ):
            raise ValueError(
                f"episode_steps must be None or an integer >= 1; got {episode_steps!r}"
            )
        self.episode_steps = int(episode_steps)
        self.scenario = scenario
        self.render_mode = render_mode
        self.observation_space = spaces.Box(
            low=np.array(scenario.domain_low), high=np.array(scenario.domain_high), dtype=np.float64
        )
        self.action_space = spaces.Box(
            low=np.array(scenario.action_low), high=np.array(scenario.action_high), dtype=np.float64
        )
        self._noise_mean = np.array(scenario.noise_mean)
        self._noise_std = np.sqrt(np.array(scenario.noise_var))
        self._state = np.array(scenario.start, dtype=np.float64)
        self._t = 0
        self._trajectory: list[np.ndarray] = [self._state.copy()]
        self._done = False

    @property
    def task(self):
        """The scenario's :class:`~moderl_ocp.envs.task.Task` (what the agent sees)."""
        return self.scenario.task

    @property
    def state(self) -> np.ndarray:
        """(D,) the current state (a copy)."""
        return self._state.copy()

    @property
    def trajectory(self) -> np.ndarray:
        """(t+1, D) states visited in the current episode."""
        return np.array(self._trajectory)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset to the start state (or ``options["state"]``)."""
        super().reset(seed=seed)
        start = np.array(self.scenario.start, dtype=np.float64)
        if options and "state" in options:
            start = np.asarray(options["state"], dtype=np.float64).reshape(-1)
            if start.shape != (self.scenario.state_dim,) or not self.scenario.in_domain(start):
                raise ValueError(
                    f"options['state'] must be a ({self.scenario.state_dim},) state inside the "
                    f"domain; got {options['state']!r}"
                )
        self._state = start
        self._t = 0
        self._trajectory = [start.copy()]
        self._done = False
        return start.copy(), {"mode": self.scenario.mode_at(start), "t": 0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of the dynamics; raises ``ResetNeeded`` after the episode has ended."""
        if self._done:
            raise ResetNeeded(
                f"QuadcopterNavigation.step called after the episode ended (terminated or "
                f"truncated at t = {self._t}); call reset() before stepping again"
            )
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.scenario.action_dim,):
            raise ValueError(
                f"action must have shape ({self.scenario.action_dim},); got {np.shape(action)}"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite; got {a}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        s = self._state
        k = self.scenario.mode_at(s)
        eps = self._noise_mean[k] + self._noise_std[k] * self.np_random.standard_normal(a.size)
        s_next = s + a * self.scenario.dt + eps
        reward = self.scenario.reward(s, a)
        self._t += 1
        terminated = not self.scenario.in_domain(s_next)
        truncated = (not terminated) and self._t >= self.episode_steps
        if terminated or truncated:
            reward += self.scenario.terminal_reward(s_next)
            self._done = True
        self._state = s_next
        self._trajectory.append(s_next.copy())
        info = {
            "mode": self.scenario.mode_at(s_next),
            "transition_mode": k,
            "t": self._t,
            "clipped_action": a.copy(),
        }
        return s_next.copy(), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from moderl_ocp.envs.render import render_rgb

        return render_rgb(self.scenario, self.trajectory)
