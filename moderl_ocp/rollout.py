"""A short rollout with a picture: the smallest end-to-end check of a scenario.

Works for every shipped system (the quadcopter scenarios ``paper``, ``obstacle``, ``tip``
and the ``point_mass``) and for scenario files (docs/scenarios.md).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from moderl_ocp.envs import ScenarioSpec, collect_initial_dataset, resolve_scenario

#: gains of the naive point-mass controller a = KP (p* - p) + KD (v* - v) (critically damped
#: at dt = 0.2: it stops near the target within the shipped horizon of 20 steps)
POINT_MASS_GAINS = (1.0, 2.0)


def naive_action(spec: ScenarioSpec, state: np.ndarray) -> np.ndarray:
    """The naive controller towards the target, which ignores the modes (clipped to the box).

    Quadcopter: the velocity that closes a quarter of the gap per step, less mode 0's drift.
    Point mass: a PD law on position and velocity (:data:`POINT_MASS_GAINS`).
    """
    task, world = spec.task, spec.world
    state = np.asarray(state, dtype=np.float64)
    target = np.array(task.target)
    if spec.system == "quadcopter":
        action = (target - state) / (world.dt * 4) - np.array(world.noise_mean[0]) / world.dt
    else:
        kp, kd = POINT_MASS_GAINS
        action = kp * (target[:2] - state[:2]) + kd * (target[2:] - state[2:])
    return np.clip(action, task.action_low, task.action_high)


def rollout_demo(
    scenario: str | os.PathLike | ScenarioSpec = "paper",
    out: str | Path = "runs/rollout",
    seed: int = 0,
) -> dict:
    """Collect D0 and one naive rollout towards the target; write ``rollout.png`` and
    ``summary.json`` into ``out``.

    Args:
        scenario: a shipped name (``paper``, ``obstacle``, ``tip``, ``point_mass``), a
            JSON/TOML scenario file, or a :class:`ScenarioSpec`.
        out: the output directory (created).
        seed: seeds D0's random actions and the env's noise.

    Returns:
        A summary dict (system, number of D0 transitions, the rollout's return and steps,
        whether it entered a mode other than the desired one, and the path of the picture).
    """
    from moderl_ocp.extras import require

    require("matplotlib", "plot", "the rollout's picture")
    spec = scenario if isinstance(scenario, ScenarioSpec) else resolve_scenario(scenario)
    task = spec.task
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = spec.make_env()
    d0 = collect_initial_dataset(env, num_trajectories=50, width=task.initial_width, seed=seed)
    obs, info = env.reset(seed=seed)
    states, modes, total = [obs], [info["mode"]], 0.0
    for _ in range(task.horizon):
        obs, reward, terminated, truncated, info = env.step(naive_action(spec, obs))
        total += float(reward)
        states.append(obs)
        modes.append(info["mode"])
        if terminated or truncated:
            break
    path = out / "rollout.png"
    _draw(spec, np.array(states), d0, f"'{spec.name}': naive controller, return {total:.1f}", path)
    summary = {
        "scenario": spec.name,
        "system": spec.system,
        "d0_transitions": len(d0),
        "return": total,
        "steps": len(states) - 1,
        "entered_turbulent_mode": bool(np.any(np.array(modes) != task.desired_mode)),
        "figure": str(path),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _draw(spec: ScenarioSpec, states: np.ndarray, d0, title: str, path: Path) -> None:
    """The rollout and D0 over the task's plane (``plot_axes``) and the world's regions."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from moderl_ocp.envs.projection import Projection
    from moderl_ocp.envs.render import draw_scenario

    proj = Projection.of(spec.task)
    fig = Figure(figsize=(5.5, 5.5))  # no pyplot: the user's backend stays as it is
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_scenario(ax, spec.task, world=spec.world)
    xy = proj.points(states)
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:cyan", alpha=0.8, marker=".", label="rollout")
    for s, n in zip(d0.states, d0.next_states, strict=True):
        seg = proj.points(np.vstack([s, n]))
        ax.plot(seg[:, 0], seg[:, 1], color="tab:green", alpha=0.3, linewidth=0.8)
    ax.plot([], [], color="tab:green", alpha=0.5, label=f"D0 ({len(d0)} transitions)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
