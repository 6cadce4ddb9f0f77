"""A short random-action rollout with a picture: the smallest end-to-end check of a scenario."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from moderl_ocp.envs import QuadcopterNavigation, collect_initial_dataset, get_scenario


def rollout_demo(scenario: str = "paper", out: str | Path = "runs/rollout", seed: int = 0) -> dict:
    """Collect D0 and one straight-to-target rollout; write ``rollout.png`` and a summary.

    Returns:
        A summary dict (number of D0 transitions, the rollout's return, modes visited,
        and the path of the picture).
    """
    from moderl_ocp.envs.render import plot_rollout

    sc = get_scenario(scenario)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = QuadcopterNavigation(scenario=sc)
    d0 = collect_initial_dataset(env, num_trajectories=50, width=sc.initial_width, seed=seed)
    obs, info = env.reset(seed=seed)
    modes = [info["mode"]]
    total = 0.0
    for _ in range(sc.horizon):
        # naive proportional controller towards the target (ignores the modes)
        action = (
            np.clip((np.array(sc.target) - obs) / (sc.dt * 4), sc.action_low, sc.action_high)
            - np.array(sc.noise_mean[0]) / sc.dt
        )
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        modes.append(info["mode"])
        if terminated or truncated:
            break
    trajectory = env.trajectory
    d0_states = [np.vstack([s, n]) for s, n in zip(d0.states, d0.next_states, strict=True)]
    fig = plot_rollout(sc, [trajectory], title=f"'{sc.name}': naive controller, return {total:.1f}")
    ax = fig.axes[0]
    for seg in d0_states:
        ax.plot(seg[:, 0], seg[:, 1], color="tab:green", alpha=0.3, linewidth=0.8)
    ax.plot([], [], color="tab:green", alpha=0.5, label=f"D0 ({len(d0)} transitions)")
    ax.legend(loc="upper left", fontsize=7)
    path = out / "rollout.png"
    fig.savefig(path, dpi=120)
    summary = {
        "scenario": sc.name,
        "d0_transitions": len(d0),
        "return": total,
        "steps": len(trajectory) - 1,
        "entered_turbulent_mode": bool(np.any(np.array(modes) != sc.desired_mode)),
        "figure": str(path),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
