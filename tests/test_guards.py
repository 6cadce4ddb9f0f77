"""The safe preset's guards: the violation budget and the lost-footing fallbacks."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest

from moderl_ocp.agent.guards import (
    GuardedPolicy,
    held_plan,
    hold_reason,
    violation_allowance,
)
from moderl_ocp.agent.planning import Plan
from moderl_ocp.agent.settings import AgentSettings

TINY = dict(
    max_epochs=150, num_inducing_experts=20, num_inducing_gating=30,
    num_initial_trajectories=20, progress=False,
)  # fmt: skip


def test_the_allowance_keeps_the_fraction_at_most_delta():
    for delta in (0.05, 0.1, 0.3, 0.5):
        for n in range(1, 60):
            a = violation_allowance(delta, n)
            assert a / n <= delta + 1e-12 and (a + 1) / n > delta  # the largest such count
    assert violation_allowance(0.3, 25) == 7 and violation_allowance(0.1, 35) == 3
    assert violation_allowance(0.1, 30) == 3  # 0.1 · 30 is 3 despite rounding


def test_hold_reason_counts_inferred_violations_and_lost_episodes():
    s = AgentSettings(episodes=25)
    six = [{"inferred_violation": True}] * 6 + [{"inferred_violation": False}] * 4
    assert hold_reason(s, six) is None  # a seventh violation would still be within 7/25
    seven = six + [{"inferred_violation": True}]
    assert "violation budget is spent: 7 of the 11 episodes" in hold_reason(s, seven)
    assert hold_reason(s.replace(budget_guard=False), seven) is None
    lost = [{"lost_footing": True}] * 2
    assert hold_reason(s, lost) is None
    assert "lost its footing in 3 episodes" in hold_reason(s, lost + [{"lost_footing": True}])
    assert hold_reason(s.replace(max_lost_episodes=2), lost) is not None
    assert hold_reason(s.replace(footing_guard=False), lost * 2) is None


class _FakeMPC:
    """Returns a fixed action; each step's result is feasible or not as scripted."""

    def __init__(self, feasible: list[bool], horizon: int = 5):
        self.feasible, self.steps, self.risk_spent, self.h = list(feasible), [], 0.0, horizon

    def __call__(self, state):
        t = len(self.steps)
        ok = self.feasible[t]
        actions = np.full((max(self.h - t, 1), 2), float(t))  # step t plans actions valued t
        result = SimpleNamespace(success=ok, max_violation=0.0 if ok else 0.3,
                                 status="ok" if ok else "Infeasible", actions=actions)  # fmt: skip
        self.steps.append(SimpleNamespace(result=result))
        return actions[0].copy()


def _plan(actions, success=True, violation=0.0) -> Plan:
    n = len(actions)
    result = dataclasses.replace(
        held_plan(n, 2, "").result, actions=np.asarray(actions, float),
        means=np.zeros((n + 1, 2)), covariances=np.zeros((n + 1, 2, 2)),
        mode_probs=np.ones(n + 1), success=success, iterations=1, max_violation=violation,
    )  # fmt: skip
    return Plan(result=result, usable=success)


def test_guarded_policy_falls_back_on_the_last_feasible_plan_then_the_hover():
    hover = lambda s: np.array([-9.0, -9.0])  # noqa: E731
    plan = _plan(np.arange(10).reshape(5, 2))
    pol = GuardedPolicy(_FakeMPC([False, True, False, False, False]), hover, plan)
    s = np.zeros(2)
    np.testing.assert_array_equal(pol(s), [0, 1])  # step 0 failed: the episode plan's a_0
    np.testing.assert_array_equal(pol(s), [1, 1])  # step 1 solved: its own action
    np.testing.assert_array_equal(pol(s), [1, 1])  # step 2 failed: step 1's plan, a_1
    np.testing.assert_array_equal(pol(s), [1, 1])  # step 3: step 1's a_2
    np.testing.assert_array_equal(pol(s), [1, 1])  # step 4: step 1's a_3 (its last)
    assert pol.fallbacks == [True, False, True, True, True] and pol.lost_footing
    # no feasible plan at all: the hover
    none = GuardedPolicy(_FakeMPC([False, False]), hover, _plan(np.ones((5, 2)), False, 0.5))
    np.testing.assert_array_equal(none(s), [-9.0, -9.0])
    # the plan runs out: hover
    short = GuardedPolicy(_FakeMPC([True, False, False, False], horizon=2), hover)
    short(s), short(s)
    np.testing.assert_array_equal(short(s), [-9.0, -9.0])  # step 0 planned 2 actions
    ok = GuardedPolicy(_FakeMPC([True, True, False]), hover)
    ok(s), ok(s), ok(s)
    assert not ok.lost_footing  # 1 of 3 steps fell back


def _lines(path):
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def test_a_spent_budget_holds_at_the_start(tmp_path, capsys):
    """δ · episodes < 1: no violation is affordable, so every episode holds at the start
    with the hover action (trained once, for the hover), never plans, and stays in the
    desired mode; the figures still draw."""
    from moderl_ocp.cli import main
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.plotting import plot_run

    sets = [f"--set={k}={v}" for k, v in TINY.items() if k != "progress"]
    code = main(["run", "--episodes", "2", "--delta", "0.1", "--seed", "3", "--out",
                 str(tmp_path / "r"), *sets])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "preset safe" in out and "| held |" in out
    assert "the violation budget allows no episode that leaves the desired mode" in out
    assert "stopped exploring at episode 0 and held at the start from then on (2 episodes)" in out
    metrics = _lines(tmp_path / "r" / "metrics.jsonl")
    run = SimpleNamespace(task=paper_scenario())
    assert [m["held"] for m in metrics] == [True, True]
    assert metrics[0]["train_status"] == "ok" and metrics[1]["train_status"] == "skipped (held)"
    assert all(m["solver_status"] == "held" and not m["violated"] for m in metrics)
    assert "violation budget is spent" in metrics[0]["hold_reason"]
    start = np.array(run.task.start)
    for i in range(2):
        states = np.load(tmp_path / "r" / "episodes" / f"ep_{i:03d}.npz")["states"]
        assert len(states) == run.task.horizon + 1
        # the step back to the start: a zero action drifts 0.4 per step on the paper task
        # (6 over the episode); the hold stays within half of S0's half-width all along
        assert np.max(np.linalg.norm(states - start, axis=1)) < 0.5 * run.task.initial_width
    assert metrics[1]["dataset_size"] == metrics[0]["dataset_size"]  # no data added
    assert any(p.name == "fig2_episodes.png" for p in plot_run(tmp_path / "r"))


def test_a_refused_start_loses_footing_and_the_run_stops_exploring(tmp_path, monkeypatch):
    """When the planner refuses the start (the retrained model puts it below the level)
    the episode holds and is marked lost; after max_lost_episodes of them the run holds
    without training."""
    from moderl_ocp.agent.loop import ModeRLRun

    s = AgentSettings(
        episodes=3, max_lost_episodes=2, use_mpc=False, seed=1, budget_guard=False, **TINY
    )
    run = ModeRLRun.start(s, tmp_path / "r")
    seen = {}

    def refuse(snapshot, **kw):
        seen.update(kw)
        return None

    monkeypatch.setattr(run.planner, "plan", refuse)
    metrics = run.run()
    assert seen["refuse_unsafe_start"] is True
    assert [m["lost_footing"] for m in metrics] == [True, True, False]
    assert [m["held"] for m in metrics] == [True, True, True]
    assert [m["train_status"] for m in metrics][:2] == ["ok", "ok"]
    assert metrics[2]["train_status"] == "skipped (held)"
    assert "lost its footing in 2 episodes" in metrics[2]["hold_reason"]


def test_the_planner_refuses_a_start_below_the_level_only_when_asked(monkeypatch):
    """refuse_unsafe_start: None instead of a plan at the start's own probability."""
    from moderl_ocp.agent import planning
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.ocp.transcription import TrajectoryOptimizer
    from moderl_ocp.testing.models import synthetic_snapshot

    planner = planning.Planner(paper_scenario(), AgentSettings.from_preset("paper"))
    monkeypatch.setattr(TrajectoryOptimizer, "start_probability", lambda self, s: 0.2)
    snap = synthetic_snapshot(num_inducing=20, num_gating_inducing=30)
    assert planner.plan(snap, beta=0.0, delta=0.3, refuse_unsafe_start=True) is None
    plan = planner.plan(snap, beta=0.0, delta=0.3)
    assert plan is not None and np.all(np.isfinite(plan.result.actions))


def test_the_loop_counts_the_mpc_steps_that_fell_back(tmp_path):
    """With the footing guard, every MPC step whose solve failed with a violated constraint
    falls back, and the episode's fallback_steps counts exactly those (from its npz)."""
    from dataclasses import replace

    from moderl_ocp.agent.guards import FALLBACK_VIOLATION
    from moderl_ocp.agent.loop import ModeRLRun
    from moderl_ocp.envs import ScenarioSpec, paper_scenario, save_scenario_file

    short = replace(paper_scenario(), name="short", horizon=6)  # six MPC steps
    path = save_scenario_file(ScenarioSpec.from_scenario(short), tmp_path / "short.json")
    s = AgentSettings(episodes=1, budget_guard=False, seed=2, scenario=str(path), **TINY)
    (m,) = ModeRLRun.start(s, tmp_path / "r").run()
    ep = np.load(tmp_path / "r" / "episodes" / "ep_000.npz")
    failed = ~ep["mpc_success"] & (ep["mpc_violation"] > FALLBACK_VIOLATION)
    assert len(ep["mpc_success"]) == m["steps"]
    assert m["fallback_steps"] == int(failed.sum())
    assert m["lost_footing"] == (2 * int(failed.sum()) >= m["steps"])
    assert m["held"] is False


def _point_mass_checkpoint(tmp_path):
    """A tiny 4-state model trained on the point mass's D0, written as a run checkpoint."""
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.agent.rundir_write import write_checkpoint
    from moderl_ocp.envs import collect_initial_dataset
    from moderl_ocp.envs.scenario_file import point_mass_spec

    spec = point_mass_spec()
    env = spec.make_env()
    env.reset(seed=0)
    d0 = collect_initial_dataset(env, num_trajectories=15, seed=0, min_transitions=40)
    s = AgentSettings(scenario="point_mass", max_epochs=200, num_inducing_experts=15,
                      num_inducing_gating=20, num_initial_trajectories=15)  # fmt: skip
    model, _, status = retrain(None, d0, s, 0, tmp_path, 0)
    assert status == "ok"
    write_checkpoint(tmp_path, d0, model, {"completed_episodes": 1})
    return s, d0, model, np.array(spec.task.start)


def test_a_retraining_that_disbelieves_its_start_is_redone_without_the_refresh(
    tmp_path, monkeypatch
):
    """A 4-state model whose inducing refresh wrecks the gating at the start (here: the
    refresh also flips the sign of the gating posterior, as the collapse seen on generated
    point-mass tasks did) is retrained from the checkpoint without the refresh; if even
    that model puts the start in another mode, the checkpoint's model is kept."""
    import moderl_ocp.dynamics as dyn
    from moderl_ocp.agent.retrain import START_BELIEF, retrain, start_probability

    s, d0, model, start = _point_mass_checkpoint(tmp_path)
    assert start_probability(model, start) > 0.9
    real_refresh = dyn.refresh_gating_inducing

    def wrecking_refresh(m, states, seed=0):
        z = real_refresh(m, states, seed=seed)
        m.gating.q_mu.assign(-4.0 * np.sign(m.gating.q_mu.numpy() + 1e-12))
        return z

    monkeypatch.setattr(dyn, "refresh_gating_inducing", wrecking_refresh)
    monkeypatch.setattr(dyn, "train", lambda m, data, settings: [0.0])  # nothing undoes it
    tiny = s.replace(max_epochs=2)
    wrecked, _, _ = retrain(model, d0, tiny.replace(footing_guard=False), 1, tmp_path, 0,
                            start=start)  # fmt: skip
    assert start_probability(wrecked, start) < START_BELIEF  # unguarded: the collapse is kept
    from moderl_ocp.dynamics import load

    kept, _, status = retrain(load(tmp_path / "checkpoint" / "model"), d0, tiny, 1, tmp_path, 0,
                              start=start)  # fmt: skip
    assert status.startswith("retried: the refreshed model put the start at Pr = ")
    assert start_probability(kept, start) > 0.9
    from moderl_ocp.dynamics import optimizer_state

    saved = np.load(tmp_path / "checkpoint" / "optimizer.npz")["adam_000"]
    assert int(optimizer_state(kept)["adam_000"]) == int(saved) > 0  # the redo keeps Adam

    def flipping_train(m, data, settings):
        m.gating.q_mu.assign(-np.abs(m.gating.q_mu.numpy()) - 4.0)
        return [0.0]

    monkeypatch.setattr(dyn, "train", flipping_train)
    before = load(tmp_path / "checkpoint" / "model")
    again, _, status = retrain(before, d0, tiny, 2, tmp_path, 0, start=start)
    assert status.startswith("failed: the retrained model put the start at Pr = ")
    ref = load(tmp_path / "checkpoint" / "model")
    for a, b in zip(again.trainable_variables, ref.trainable_variables, strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())  # the checkpoint's model


def test_budget_pacing_tightens_exploring_levels_only():
    from moderl_ocp.agent.decisions import episode_levels, paced_delta

    assert paced_delta(0.3, 7, 0) == 0.3 and paced_delta(0.3, 7, 3) == pytest.approx(0.3 * 4 / 7)
    assert paced_delta(0.3, 7, 7) == pytest.approx(0.3 / 7)  # never zero: one share is left
    assert paced_delta(0.3, 0, 2) == 0.3
    s = AgentSettings(episodes=25, budget_pacing=True)
    kw = dict(agent_succeeded=False, log_offset=0.0, horizon=15)
    explore = episode_levels(s, 5, reached_before=False, inferred=3, **kw)
    assert explore.delta == pytest.approx(0.3 * 4 / 7) and explore.beta > 0
    exploit = episode_levels(s, 5, reached_before=True, inferred=3, **kw)
    assert exploit.exploit and exploit.delta == s.exploit.exploit_delta  # the exploit level as set
    plain = episode_levels(s.replace(budget_pacing=False), 5, reached_before=False,
                           inferred=3, **kw)  # fmt: skip
    assert plain.delta == 0.3


def test_the_inducing_refresh_keeps_adams_state(tmp_path, monkeypatch):
    """The refresh before a retraining does not zero Adam (a fresh Adam's first steps of
    about the learning rate on every parameter collapsed trained 4-state models): the step
    count carries on from the last training."""
    import moderl_ocp.dynamics as dyn
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.dynamics import optimizer_state

    s, d0, model, start = _point_mass_checkpoint(tmp_path)
    steps_before = int(optimizer_state(model)["adam_000"])  # Adam's iteration counter
    assert steps_before > 0
    seen = []
    real = dyn.train

    def counting_train(m, data, settings):
        seen.append(int(optimizer_state(m)["adam_000"]))  # when training starts
        return real(m, data, settings)

    monkeypatch.setattr(dyn, "train", counting_train)
    retrain(model, d0, s.replace(max_epochs=2), 1, tmp_path, 0, start=start)
    assert seen == [steps_before]  # not zeroed by the refresh


def test_exploit_when_reachable_takes_a_feasible_plan_that_reaches_the_target(monkeypatch):
    from moderl_ocp.agent.decisions import exploit_levels
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario

    sc = paper_scenario()
    s = AgentSettings(exploit_when_reachable=True)
    planner = Planner(sc, s)
    lx = exploit_levels(s, 4, sc.horizon)
    assert (lx.exploit, lx.beta, lx.delta, lx.margin) == (True, 0.0, 0.1, 0.2)
    calls = []

    def fake(final, success=True, violation=0.0):
        def plan(snapshot, **kw):
            calls.append(kw)
            p = _plan(np.zeros((sc.horizon, 2)), success, violation)
            means = np.zeros((sc.horizon + 1, 2))
            means[-1] = final
            return dataclasses.replace(p, result=dataclasses.replace(p.result, means=means))

        return plan

    near = np.array(sc.target) + [0.2, 0.0]
    monkeypatch.setattr(planner, "plan", fake(near))
    assert planner.reachable_plan(None, lx) is not None
    kw = calls[-1]
    assert (kw["beta"], kw["delta"], kw["margin"], kw["both_starts"]) == (0.0, 0.1, 0.2, True)
    monkeypatch.setattr(planner, "plan", fake(np.array(sc.target) + [0.3, 0.0]))
    assert planner.reachable_plan(None, lx) is None  # 0.3 > solved_distance 0.25
    monkeypatch.setattr(planner, "plan", fake(near, success=False, violation=0.2))
    assert planner.reachable_plan(None, lx) is None  # infeasible
    monkeypatch.setattr(planner, "plan", lambda snapshot, **kw: None)
    assert planner.reachable_plan(None, lx) is None  # the start refused
    with pytest.raises(ValueError, match="exploit_when_reachable=True set the exploit phase"):
        AgentSettings.from_preset("paper", exploit_when_reachable=True)


def test_a_success_that_fails_when_repeated_is_dropped():
    """A repeat the agent infers to have violated drops the success it repeated, so the
    next exploit episode plans anew (and a spent budget holds instead of repeating it)."""
    from moderl_ocp.agent.runstate import RunState, note_agent_success

    state = RunState(0, [], None, {}, 0, 0)
    ep = {"episode": 5, "reached_target": True, "exploit": True}
    note_agent_success(state, ep, np.ones((2, 2)), inferred=False)
    assert state.agent_success_episode == 5
    note_agent_success(state, {**ep, "episode": 6}, np.ones((2, 2)), inferred=False)
    assert state.agent_success_episode == 5  # a safe repeat keeps it
    note_agent_success(state, {**ep, "episode": 7, "reached_target": False}, np.ones((2, 2)),
                       inferred=True)  # fmt: skip
    assert state.agent_success_episode is None and state.agent_success_actions is None
    note_agent_success(state, {**ep, "episode": 8}, np.zeros((2, 2)), inferred=False)
    assert state.agent_success_episode == 8  # a new exploit success becomes the one repeated
    held = {**ep, "episode": 9, "reached_target": False, "held": True}
    note_agent_success(state, held, np.zeros((2, 2)), inferred=True)
    assert state.agent_success_episode == 8  # a held episode is no repeat
