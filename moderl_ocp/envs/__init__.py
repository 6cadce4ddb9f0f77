"""Environments: the quadcopter and point-mass systems, tasks, worlds, scenarios (and
scenario files), mode regions, and data collection."""

from moderl_ocp.envs.collect import collect_initial_dataset
from moderl_ocp.envs.point_mass import PointMassNavigation, point_mass_task, point_mass_world
from moderl_ocp.envs.quadcopter import QuadcopterNavigation
from moderl_ocp.envs.regions import BallRegion, BoxRegion, PredicateRegion
from moderl_ocp.envs.registration import ENV_ID, POINT_MASS_ID
from moderl_ocp.envs.scenario import (
    SCENARIOS,
    ModeRegion,
    Scenario,
    get_scenario,
    obstacle_scenario,
    paper_scenario,
    tip_scenario,
)
from moderl_ocp.envs.scenario_file import (
    SHIPPED_SCENARIO_NAMES,
    ScenarioSpec,
    load_scenario_file,
    resolve_scenario,
    save_scenario_file,
)
from moderl_ocp.envs.task import Task
from moderl_ocp.envs.transitions import Transitions
from moderl_ocp.envs.world import World

__all__ = [
    "ENV_ID",
    "POINT_MASS_ID",
    "SCENARIOS",
    "SHIPPED_SCENARIO_NAMES",
    "BallRegion",
    "BoxRegion",
    "ModeRegion",
    "PointMassNavigation",
    "PredicateRegion",
    "QuadcopterNavigation",
    "Scenario",
    "ScenarioSpec",
    "Task",
    "Transitions",
    "World",
    "collect_initial_dataset",
    "get_scenario",
    "load_scenario_file",
    "obstacle_scenario",
    "paper_scenario",
    "point_mass_task",
    "point_mass_world",
    "resolve_scenario",
    "save_scenario_file",
    "tip_scenario",
]
