"""Gymnasium registration of the package's environments."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "moderl_ocp/QuadcopterNavigation-v0"


def register_environments() -> None:
    """Register ``moderl_ocp/QuadcopterNavigation-v0`` once (idempotent)."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="moderl_ocp.envs.quadcopter:QuadcopterNavigation",
        # The scenario sets the horizon; the env truncates itself.
        max_episode_steps=None,
        disable_env_checker=False,
    )
