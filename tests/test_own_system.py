"""The ModeRL loop on a user's system: a 4-state Gymnasium env handed to ModeRLRun with a
task, two episodes (open loop, then MPC) with a resume in between; an env without
``info["mode"]``."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest

from moderl_ocp.agent.episode import episode_metrics, execute_episode
from moderl_ocp.agent.guards import held_plan
from moderl_ocp.agent.planning import Plan
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.envs import POINT_MASS_ID, Task, point_mass_task, point_mass_world

TINY = AgentSettings.from_preset(
    "paper", progress=False, solved_consecutive=0, num_initial_trajectories=4,
    num_inducing_experts=10, num_inducing_gating=10, max_epochs=60, episodes=1,
    state_backoff=0.5,
)  # fmt: skip


def _short_task() -> Task:
    return dataclasses.replace(point_mass_task(), name="pm_short", horizon=5)


def test_four_state_user_env_two_episodes_with_a_resume(tmp_path):
    from moderl_ocp.agent.loop import ModeRLRun
    from moderl_ocp.envs import Transitions

    task = _short_task()
    run_dir = tmp_path / "run"
    run = ModeRLRun.start(TINY, run_dir, env=gym.make(POINT_MASS_ID, task=task), task=task)
    assert run.settings.run.scenario == "custom"
    assert run.data.state_dim == 4 and run.data.action_dim == 2
    first = run.run()
    assert [m["episode"] for m in first] == [0]
    ckpt_data = Transitions.load(run_dir / "checkpoint" / "data.npz")
    rng = json.loads((run_dir / "checkpoint" / "state.json").read_text())["env_rng"]

    with pytest.raises(ValueError, match="pass it again"):
        ModeRLRun.resume(run_dir, episodes=2)  # the user env must be handed back
    env = gym.make(POINT_MASS_ID, task=task)
    again = ModeRLRun.resume(run_dir, episodes=2, overrides=["use_mpc=true"], env=env)
    assert again.task == task  # read back from task.json
    np.testing.assert_array_equal(again.data.states, ckpt_data.states)
    assert again.env.np_random.bit_generator.state == rng
    metrics = again.run()
    assert [m["episode"] for m in metrics] == [0, 1]
    assert metrics[1]["dataset_size"] == metrics[0]["dataset_size"] + metrics[1]["steps"]
    mpc = np.load(run_dir / "episodes" / "ep_001.npz")["mpc_success"]
    assert len(mpc) == metrics[1]["steps"]  # episode 1 ran closed loop: one solve per step

    # what was recorded is what the point mass did: p' = p + v·dt + ε_p, v' = v + a·dt + ε_v
    # with ε ~ N(μ_k, diag σ²_k) of the mode k at s: every residual within 6 σ_k of μ_k
    # (a sign-flipped or missing a·dt is ≥ 50 σ off whenever |a| ≥ 0.15 in mode 0); actions
    # within the task's box; the true modes match the world
    world, dt = point_mass_world(), point_mass_world().dt
    mean, std = np.array(world.noise_mean), np.sqrt(np.array(world.noise_var))
    for ep in (0, 1):
        rec = np.load(run_dir / "episodes" / f"ep_{ep:03d}.npz")
        s, a = rec["states"], rec["executed_actions"]
        assert s.shape[1] == 4 and rec["pred_means"].shape == (task.horizon + 1, 4)
        k = world.modes_at(s[:-1])
        model = np.hstack([s[:-1, :2] + s[:-1, 2:] * dt, s[:-1, 2:] + a * dt])
        z = (s[1:] - model - mean[k]) / std[k]
        assert np.all(np.abs(z) < 6.0), (ep, z)
        assert np.abs(a).max() > 0.15  # the actions are not all ~0 (else a·dt is unchecked)
        assert np.all(a >= -2) and np.all(a <= 2)
        np.testing.assert_array_equal(rec["modes"], world.modes_at(s))
        assert isinstance(metrics[ep]["violated"], bool)
    model_json = json.loads((run_dir / "snapshots" / "ep_001" / "snapshot.json").read_text())
    names = [e["name"] for e in model_json["metadata"]["state"]]
    assert names == ["x", "y", "vx", "vy"]

    from moderl_ocp.plotting import plot_run

    written = plot_run(run_dir)  # figures on the (x, y) plane
    assert any(p.name == "fig2_episodes.png" for p in written)


class _NoModes(gym.Wrapper):
    """A user env that reports no mode and no applied action."""

    def reset(self, **kwargs):
        obs, _ = self.env.reset(**kwargs)
        return obs, {}

    def step(self, action):
        obs, r, term, trunc, _ = self.env.step(action)
        return obs, r, term, trunc, {}


def test_an_env_without_modes_gives_no_violation_metrics():
    task = _short_task()
    env = _NoModes(gym.make(POINT_MASS_ID, task=task))
    env.reset(seed=0)
    actions = np.tile([[3.0, 1.0]], (task.horizon, 1))  # beyond the box: clipped to 2
    result = dataclasses.replace(
        held_plan(task.horizon, 2, "x").result, actions=actions, means=np.zeros((9, 4)),
        covariances=np.zeros((9, 4, 4)), mode_probs=np.ones(9), success=True,
    )  # fmt: skip
    plan = Plan(result=result, usable=True)
    ex = execute_episode(env, task, plan)
    assert ex["transitions"].modes is None
    np.testing.assert_array_equal(ex["actions"], np.tile([[2.0, 1.0]], (task.horizon, 1)))
    expect = sum(task.reward(s, a) for s, a in zip(ex["states"][:-1], ex["actions"], strict=True))
    assert ex["return"] == pytest.approx(expect + task.terminal_reward(ex["states"][-1]))
    m = episode_metrics(0, task, 0.25, plan, ex, 1.0, 0.3, 0.0, "ok", 0.0, 8)
    assert m["violated"] is None and m["success"] is None
    assert m["final_distance"] == pytest.approx(np.linalg.norm(ex["states"][-1] - task.target))


def test_a_run_from_a_scenario_file_keeps_its_own_copy(tmp_path):
    """D0 comes from the file's world; the run resumes after the file is gone."""
    from moderl_ocp.agent.loop import ModeRLRun
    from moderl_ocp.envs import BoxRegion, ScenarioSpec, World, save_scenario_file

    world = World(
        dt=0.2, regions=(BoxRegion(1, (-1.0, -2.6), (1.0, -1.4), axes=(0, 1)),),
        noise_mean=((0.0,) * 4, (0.0, 0.0, 0.5, 0.0)), noise_var=((1e-6,) * 4, (1e-3,) * 4),
    )  # fmt: skip
    task = dataclasses.replace(_short_task(), start=(2.0, -2.0, 0.0, 0.0))
    path = save_scenario_file(ScenarioSpec("point_mass", task, world), tmp_path / "mine.toml")
    settings = TINY.replace(scenario=str(path))
    run = ModeRLRun.start(settings, tmp_path / "run")
    run.close()
    assert run.spec.world == world and run.task == task
    assert run.scenario is run.task  # the old name, read-only
    with pytest.raises(AttributeError):
        run.scenario = task
    d0 = run.data
    assert np.all(np.abs(d0.states - task.start) < task.initial_width)
    # the hidden modes D0 recorded are the file world's (the box is next to s0)
    np.testing.assert_array_equal(d0.modes, world.modes_at(d0.states))
    path.unlink()
    again = ModeRLRun.resume(tmp_path / "run")
    assert again.spec.world == world and again.task == task
    np.testing.assert_array_equal(again.data.states, d0.states)
    again.close()
    with pytest.raises(ValueError, match="only for runs started with a user env"):
        ModeRLRun.resume(tmp_path / "run", env=gym.make(POINT_MASS_ID))
