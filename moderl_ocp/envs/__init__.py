"""Environments: the quadcopter navigation task, scenarios, and data collection."""

from moderl_ocp.envs.collect import collect_initial_dataset
from moderl_ocp.envs.quadcopter import QuadcopterNavigation
from moderl_ocp.envs.registration import ENV_ID
from moderl_ocp.envs.scenario import (
    SCENARIOS,
    ModeRegion,
    Scenario,
    get_scenario,
    obstacle_scenario,
    paper_scenario,
    tip_scenario,
)
from moderl_ocp.envs.transitions import Transitions

__all__ = [
    "ENV_ID",
    "SCENARIOS",
    "ModeRegion",
    "QuadcopterNavigation",
    "Scenario",
    "Transitions",
    "collect_initial_dataset",
    "get_scenario",
    "obstacle_scenario",
    "tip_scenario",
    "paper_scenario",
]
