"""What a run is about: its task and its environment, and how a run directory records them.

A run's system comes either from ``AgentSettings.run.scenario`` (a shipped name or a scenario
file: the run directory keeps the resolved file as ``scenario.json``, so a resumed run does
not depend on the original file), or from the caller (``scenario = "custom"``: any Gymnasium
env with Box spaces plus a :class:`~moderl_ocp.envs.Task`; the task is kept as
``task.json``, and the env must be handed to :meth:`ModeRLRun.resume` again).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moderl_ocp.envs import Scenario, ScenarioSpec, Task, resolve_scenario
from moderl_ocp.envs.collect import check_box_env, task_of
from moderl_ocp.runfiles import (  # noqa: F401  (re-exported: the run's system files)
    CUSTOM_SCENARIO,
    run_task,
    saved_spec,
    saved_task,
)

log = logging.getLogger(__name__)


@dataclass
class RunSystem:
    """The env a run acts in and the task it plans for.

    Attributes:
        env: the Gymnasium env (Box observation and action spaces).
        task: the task (a :class:`Task`, or the quadcopter :class:`Scenario`, which has the
            same fields and methods).
        spec: the :class:`ScenarioSpec` when the system is a shipped one, else None.
    """

    env: Any
    task: Any
    spec: ScenarioSpec | None


def build_system(
    scenario: str, terminal_probe: int, env: Any = None, task: Task | None = None,
    spec: ScenarioSpec | None = None,
) -> RunSystem:  # fmt: skip
    """The system of a run: ``env``/``task`` if given, else the (resolved) scenario, whose
    env allows ``terminal_probe`` (the probe's steps; True: 1) steps after the T planned."""
    probe = int(terminal_probe)
    if env is not None:
        task = task_of(env, task)
        check_box_env(env, task)
        return RunSystem(env, task, None)
    if task is not None:
        raise ValueError("task= needs env= too (the env the task is to be solved in)")
    if scenario == CUSTOM_SCENARIO and spec is None:
        raise ValueError(
            "this run uses a user environment (AgentSettings.run.scenario = 'custom'); pass it "
            "again: ModeRLRun.resume(run_dir, env=your_env)"
        )
    spec = spec if spec is not None else resolve_scenario(scenario)
    env = spec.make_env(episode_steps=spec.task.horizon + probe)
    planning_task: Task | Scenario = spec.scenario if spec.system == "quadcopter" else spec.task
    return RunSystem(env, planning_task, spec)


def check_start(env: Any, task: Any, seed: int) -> None:
    """ValueError unless ``env.reset`` returns the task's start state (the plans start
    there). Resets ``env`` with ``seed``."""
    obs, _ = env.reset(seed=seed)
    obs = np.asarray(obs, dtype=np.float64).reshape(-1)
    start = np.array(task.start)
    if obs.shape != start.shape or not np.allclose(obs, start, atol=1e-6):
        raise ValueError(
            f"env.reset() returned {obs.tolist()} but the task's start is {list(task.start)}; "
            "the agent plans from task.start, so the env must reset there"
        )


def check_resume_env(run_dir: Path, scenario: str, env: Any) -> None:
    """A run on a user env (``scenario == "custom"``) must be given its env again; a run on
    a shipped system or a scenario file must not be given one."""
    custom = scenario == CUSTOM_SCENARIO
    if env is not None and not custom:
        raise ValueError(
            f"env= is only for runs started with a user env; {run_dir} runs the scenario "
            f"{scenario!r} (its world is in scenario.json)"
        )
    if custom and env is None:
        raise ValueError(
            f"{run_dir} runs a user environment (AgentSettings.run.scenario = 'custom'); pass "
            "it again: ModeRLRun.resume(run_dir, env=your_env)"
        )


def save_system(run_dir: Path, system: RunSystem) -> None:
    """Record the system in the run directory (scenario.json or task.json)."""
    from moderl_ocp.agent.rundir_write import write_scenario, write_task

    if system.spec is not None:
        write_scenario(run_dir, system.spec.to_dict())
    else:
        write_task(run_dir, _task(system.task).to_dict())


def _task(task: Any) -> Task:
    return task.task if isinstance(task, Scenario) else task


def settings_task(scenario: str) -> Task | Scenario | None:
    """The task behind ``AgentSettings.run.scenario`` (validates a scenario file in full), or
    None for ``custom``. A file that no longer exists is accepted (a run directory keeps its
    own copy, scenario.json); a file that exists must be valid."""
    if scenario == CUSTOM_SCENARIO:
        return None
    from moderl_ocp.envs.scenario_file import is_scenario_path

    if is_scenario_path(scenario) and not Path(scenario).exists():
        return None
    try:
        spec = resolve_scenario(scenario)
    except ValueError as err:
        if is_scenario_path(scenario):
            raise
        raise ValueError(
            f"AgentSettings.run.scenario: {err}, or {CUSTOM_SCENARIO!r} (an env and task handed to "
            "ModeRLRun.start)"
        ) from None
    return spec.scenario if spec.system == "quadcopter" else spec.task
