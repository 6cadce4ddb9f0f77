"""Gymnasium registration of the package's environments."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "moderl_ocp/QuadcopterNavigation-v0"
#: the 4-state point mass (:class:`moderl_ocp.envs.point_mass.PointMassNavigation`)
POINT_MASS_ID = "moderl_ocp/PointMass-v0"


def register_environments() -> None:
    """Register ``moderl_ocp/QuadcopterNavigation-v0`` and ``moderl_ocp/PointMass-v0`` once
    (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="moderl_ocp.envs.quadcopter:QuadcopterNavigation",
            # The scenario sets the horizon; the env truncates itself.
            max_episode_steps=None,
            disable_env_checker=False,
        )
    if POINT_MASS_ID not in gym.registry:
        gym.register(
            id=POINT_MASS_ID,
            entry_point="moderl_ocp.envs.point_mass:PointMassNavigation",
            max_episode_steps=None,  # the task sets the horizon
            disable_env_checker=False,
        )
