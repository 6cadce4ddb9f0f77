"""Unit tests of the agent's pieces that need no trained model: schedules, settings,
atomic checkpoint files, run summaries and the training-curve figure."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from moderl_ocp.agent.decisions import probe_count
from moderl_ocp.agent.loop import read_metrics
from moderl_ocp.agent.rundir import checkpoint_dir
from moderl_ocp.agent.rundir_write import atomic_write_json, replace_directory
from moderl_ocp.agent.schedules import ExponentialSchedule
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.agent.sweep import summarise
from moderl_ocp.cli import build_parser


def test_beta_schedule_matches_paper_decay():
    s = AgentSettings.from_preset(
        "paper"
    ).schedule.beta_schedule  # β0 = 10, rate 0.96 every 10 episodes
    assert s(0) == 10.0
    assert s(10) == pytest.approx(9.6)
    assert s(25) == pytest.approx(10 * 0.96**2.5)
    stair = ExponentialSchedule(10.0, 0.96, 10, staircase=True)
    assert stair(19) == pytest.approx(9.6) and stair(20) == pytest.approx(10 * 0.96**2)


def test_delta_schedule_tightens_and_is_clipped():
    s = AgentSettings.from_preset(
        "paper", delta=0.4, delta_rate=0.5, delta_steps=10, delta_min=0.1
    ).schedule.delta_schedule
    assert s(0) == 0.4 and s(10) == pytest.approx(0.2)
    assert s(100) == 0.1
    assert (
        AgentSettings.from_preset("paper").schedule.delta_schedule(50) == 0.3
    )  # constant by default


@pytest.mark.parametrize(
    "field,value,match",
    [
        (
            "delta",
            1.0,
            r"AgentSettings.schedule.delta must be a finite number in \(0, 1\); got 1.0",
        ),
        ("delta", 0.0, r"delta must be a finite number in \(0, 1\); got 0.0"),
        ("beta", -1.0, r"beta must be a finite number in \[0, 1e\+06\]; got -1.0"),
        ("exploit_after", "x", r"exploit_after must be None or one of \['success', 'reached'\]"),
        ("stop_after_success", -1, "stop_after_success must be an integer >= 0; got -1"),
        ("strategy", "random", "strategy must be one of"),
        ("episodes", 0, "episodes must be"),
        ("scenario", "moon", "scenario must be one of"),
        ("num_experts", 1, "num_experts"),
        ("risk", "bonferroni", "risk must be"),
        ("state_margin", -0.1, "state_margin must be"),
        ("state_backoff", float("inf"), "state_backoff must be"),
        ("gating_lengthscale", 0.0, "gating_lengthscale must be"),
        ("state_margin", 3.0, "leaves no room"),
        ("state_margin", True, "state_margin must be"),
        ("beta_after_reached", True, "beta_after_reached"),
    ],
)
def test_settings_validation(field, value, match):
    with pytest.raises(ValueError, match=match):
        AgentSettings.from_preset("paper", **{field: value})


def test_settings_round_trip_and_unknown_fields():
    s = AgentSettings.from_preset("paper", strategy="myopic", delta=0.2, use_mpc=True)
    assert AgentSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    with pytest.raises(ValueError, match="unknown AgentSettings fields"):
        AgentSettings.from_dict({**s.to_dict(), "typo": 1})


def test_replace_directory_survives_interrupted_swap(tmp_path):
    run = tmp_path / "run"
    first = tmp_path / "run" / ".checkpoint.tmp"
    first.mkdir(parents=True)
    atomic_write_json(first / "state.json", {"completed_episodes": 1})
    replace_directory(first, run / "checkpoint")
    assert json.loads((run / "checkpoint" / "state.json").read_text())["completed_episodes"] == 1
    # simulate a kill between the two renames: only the old copy exists
    (run / "checkpoint").rename(run / ".checkpoint.old")
    assert checkpoint_dir(run) == run / ".checkpoint.old"
    second = run / ".checkpoint.tmp"
    second.mkdir()
    atomic_write_json(second / "state.json", {"completed_episodes": 2})
    replace_directory(second, run / "checkpoint")
    assert checkpoint_dir(run) == run / "checkpoint"
    assert json.loads((run / "checkpoint" / "state.json").read_text())["completed_episodes"] == 2
    assert not (run / ".checkpoint.old").exists()


def _metrics(distances, violated):
    return [
        {"episode": i, "return": -d * 100, "violated": v, "reached_target": d <= 0.25,
         "final_distance": d, "train_time_s": 1.0, "solve_time_s": 0.5}
        for i, (d, v) in enumerate(zip(distances, violated, strict=True))
    ]  # fmt: skip


def test_summarise_counts_successes_not_arrivals():
    # episode 1 reaches the target through the turbulent region: an arrival, not a success
    m = _metrics([3.0, 0.2, 0.2, 0.1, 0.3, 0.2, 0.2, 0.1],
                 [False, True, False, False, True, False, False, False])  # fmt: skip
    s = summarise(m)
    assert s["first_reached"] == 1 and s["first_success"] == 2
    assert s["successes"] == 5 and s["solved_by"] == 7  # three successes in a row: 5, 6, 7
    assert s["violating_episodes"] == 2 and s["violation_fraction"] == pytest.approx(2 / 8)
    assert s["violations_after_first_success"] == 1
    assert s["episodes_after_first_success"] == 5
    assert s["final_distance_last"] == 0.1
    assert s["median_episode_time_s"] == pytest.approx(1.5)
    none = summarise(_metrics([3.0, 0.2], [True, True]))
    assert none["first_success"] is None and none["violations_after_first_success"] is None
    assert none["first_reached"] == 1


def test_wilson_interval_matches_the_closed_form():
    from moderl_ocp.agent.sweep import wilson_interval

    lo, hi = wilson_interval(3, 10)  # textbook value: 0.108 .. 0.603
    assert lo == pytest.approx(0.1078, abs=1e-4) and hi == pytest.approx(0.6032, abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(0, 20)[1] == pytest.approx(
        0.1611, abs=1e-4
    )


def test_training_curves_mean_and_interval():
    from moderl_ocp.plotting.figures import _mean_ci, plot_training_curves

    x, mean, ci = _mean_ci([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    np.testing.assert_allclose(mean, [2.0, 3.0, 3.5])  # the short run holds its last value
    assert ci[0] == pytest.approx(1.96 * np.std([1.0, 3.0], ddof=1) / math.sqrt(2))
    fig_r, fig_v = plot_training_curves({"a": [_metrics([1, 0.2], [True, False])] * 2})
    line = fig_v.axes[0].get_lines()[0]
    np.testing.assert_allclose(line.get_ydata(), [1.0, 1.0])  # accumulated violations


def test_read_metrics_of_missing_run_is_empty(tmp_path):
    assert read_metrics(tmp_path) == []


def test_cli_rejects_bad_arguments_before_work(capsys):
    parser = build_parser()
    for argv in (["run", "--delta", "1.5"], ["run", "--episodes", "0"], ["run", "--strategy", "x"]):
        with pytest.raises(SystemExit) as err:
            parser.parse_args(argv)
        assert err.value.code == 2
    assert "must be in the open interval (0, 1); got 1.5" in capsys.readouterr().err


def test_every_command_has_help(capsys):
    parser = build_parser()
    for cmd in ("run", "demo", "plot", "sweep", "solve", "export", "rollout"):
        with pytest.raises(SystemExit) as err:
            parser.parse_args([cmd, "--help"])
        assert err.value.code == 0
    assert "usage" in capsys.readouterr().out


def test_interrupted_swap_keeps_the_old_copy_until_the_new_one_is_in_place(tmp_path, monkeypatch):
    import os

    from moderl_ocp.agent import rundir_write as ck

    run = tmp_path / "run"
    old = run / ".checkpoint.old"
    old.mkdir(parents=True)
    atomic_write_json(old / "state.json", {"completed_episodes": 3})
    tmp = run / ".checkpoint.tmp"
    tmp.mkdir()
    atomic_write_json(tmp / "state.json", {"completed_episodes": 4})
    real_replace = os.replace

    def killed(src, dst):  # the process dies before the new copy is renamed into place
        if str(src).endswith(".checkpoint.tmp"):
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(ck.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        replace_directory(tmp, run / "checkpoint")
    assert checkpoint_dir(run) == old  # the last complete checkpoint survived
    assert json.loads((old / "state.json").read_text())["completed_episodes"] == 3


def test_resume_rejects_settings_flags(tmp_path, capsys):
    from moderl_ocp.cli import main

    assert main(["run", "--resume", str(tmp_path), "--strategy", "greedy", "--delta", "0.2"]) == 2
    err = capsys.readouterr().err
    assert "--strategy, --delta cannot be combined with --resume" in err and "--set" in err


def test_sweep_refuses_a_cell_with_other_settings(tmp_path):
    from moderl_ocp.agent.sweep import _check_existing_cells, cell_name

    cell = AgentSettings.from_preset("paper", seed=1, delta=0.3, progress=False)
    d = tmp_path / cell_name(cell)
    d.mkdir()
    atomic_write_json(d / "settings.json", cell.replace(beta=1.0, episodes=5).to_dict())
    with pytest.raises(ValueError, match=r"other settings \(beta\)"):
        _check_existing_cells(tmp_path, [cell])
    _check_existing_cells(tmp_path, [cell.replace(beta=1.0)])  # only episodes differ: fine


def test_the_suite_refuses_a_run_directory_of_other_settings_before_any_work(tmp_path):
    """A suite run on an --out that holds a cell written with other settings (here: an
    older safe preset, without exploit_patience and with another exploit level) is refused
    naming the fields, before Ray starts: it would otherwise resume and pool that run."""
    from moderl_ocp.agent.suite import run_suite, suite_cells

    cells = suite_cells({"paper": "paper"}, ["safe"], [0.3], [1], 25, tmp_path)
    old = cells[0].settings.replace(exploit_delta=0.2).to_dict()
    del old["exploit"]["exploit_patience"]
    cells[0].run_dir.mkdir(parents=True)
    atomic_write_json(cells[0].run_dir / "settings.json", old)
    with pytest.raises(ValueError, match=r"other settings \(exploit_delta, exploit_patience\)"):
        run_suite(cells, num_cpus=1, progress=False)


def test_planner_recovers_from_an_infeasible_warm_start_and_from_a_failed_solve(monkeypatch):

    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.export import load_snapshot
    from moderl_ocp.ocp import TrajectoryOptimizer

    snap = load_snapshot("models/paper_d0")
    planner = Planner(
        paper_scenario(),
        AgentSettings.from_preset("paper", beta=0.0, strategy="greedy_constrained"),
    )
    # straight up through the unexplored region: violates Pr >= 0.7 under the D0 model
    bad = np.tile([0.0, 5.5], (15, 1))
    plan = planner.plan(snap, beta=0.0, delta=0.3, warm_start=bad)
    assert plan.result.success and plan.usable and plan.result.max_violation <= 1e-6
    assert np.min(plan.result.mode_probs[1:]) >= 0.7 - 1e-6

    # make the solve from the warm start fail: the §5.1 fallback must still give a plan
    real_solve = TrajectoryOptimizer.solve
    calls, results = [], []

    def solve(self, *args, **kwargs):
        warm = kwargs.get("initial_guess") is not None
        calls.append(warm)
        result = real_solve(self, *args, **kwargs)
        if warm:  # pretend IPOPT gave up from the warm start
            result = dataclasses.replace(
                result, success=False, status="Maximum_Iterations_Exceeded", objective=1e9
            )
        results.append(result)
        return result

    monkeypatch.setattr(TrajectoryOptimizer, "solve", solve)
    plan2 = planner.plan(snap, beta=0.0, delta=0.3, warm_start=plan.result.actions)
    assert calls == [True, False]  # the warm-started solve, then the §5.1 fallback
    assert plan2.result is results[1]  # the plan holds the kept solve's own OCPResult
    assert plan2.result.success and plan2.result.max_violation <= 1e-6


def test_planner_problem_carries_the_domain_back_off():
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario

    settings = AgentSettings.from_preset("paper", state_margin=0.2, state_backoff=1.5, risk="joint")
    prob = Planner(paper_scenario(), settings)._problem(beta=2.0, delta=0.25)
    assert (prob.state_margin, prob.state_backoff) == (0.2, 1.5)
    assert (prob.beta, prob.delta, prob.risk) == (2.0, 0.25, "joint")
    assert prob.state_low == paper_scenario().domain_low


def test_beta_after_reached_replaces_the_schedule_once_reached():
    s = AgentSettings.from_preset("paper", beta_after_reached=0.0)
    from moderl_ocp.agent.decisions import beta_for

    assert beta_for(s, 12, reached_before=False) == s.schedule.beta_schedule(12) > 9
    assert beta_for(s, 12, reached_before=True) == 0.0
    paper = AgentSettings.from_preset("paper")
    assert beta_for(paper, 12, reached_before=True) == s.schedule.beta_schedule(12)
    assert (
        AgentSettings.from_preset("paper")
        .with_overrides(["beta_after_reached=0.5"])
        .schedule.beta_after_reached
        == 0.5
    )
    assert s.with_overrides(["beta_after_reached=none"]).schedule.beta_after_reached is None
    with pytest.raises(ValueError, match="beta_after_reached"):
        AgentSettings.from_preset("paper", beta_after_reached=-1.0)


def test_gating_kernel_is_learned_only_from_the_first_arrival_on(tmp_path):
    """``gating_kernel="learned_after_reached"``: the retraining keeps the gating kernel at
    the paper's fixed values while no episode has reached the target, and trains it (the
    lengthscales move) from the first retraining after one has; with
    ``lengthscales_after_reached`` the variance stays 1, also across a save and load."""
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.testing.data import synthetic_two_mode

    data = synthetic_two_mode(100, seed=0)
    kw = dict(max_epochs=10, patience=10, num_inducing_experts=10, num_inducing_gating=10,
              progress=False)  # fmt: skip

    from moderl_ocp.dynamics import load, save

    def lengthscales(model):
        return np.asarray(model.gating.kernel.lengthscales.numpy(), dtype=float)

    def variance(model):
        return float(model.gating.kernel.variance.numpy())

    s = AgentSettings.from_preset("paper", gating_kernel="lengthscales_after_reached", **kw)
    model, _, status = retrain(None, data, s, 0, tmp_path, 0, reached_before=False)
    assert status == "ok" and model.fix_gating_kernel
    np.testing.assert_allclose(lengthscales(model), 0.8, rtol=0, atol=1e-12)
    model, _, status = retrain(model, data, s, 1, tmp_path, 0, reached_before=True)
    assert status == "ok" and not model.fix_gating_kernel and model.fix_gating_variance
    assert np.abs(lengthscales(model) - 0.8).max() > 1e-3
    assert abs(variance(model) - 1.0) < 1e-12
    save(model, tmp_path / "m")
    assert load(tmp_path / "m").fix_gating_variance
    s = AgentSettings.from_preset("paper", gating_kernel="learned_after_reached", **kw)
    model, _, status = retrain(model, data, s, 2, tmp_path, 0, reached_before=True)
    assert status == "ok" and not model.fix_gating_kernel and not model.fix_gating_variance
    assert abs(variance(model) - 1.0) > 1e-4
    from moderl_ocp.agent.decisions import learns_gating_kernel

    assert learns_gating_kernel(AgentSettings.from_preset("paper", gating_kernel="learned"), False)
    assert not learns_gating_kernel(AgentSettings.from_preset("paper"), True)  # fixed: the paper
    with pytest.raises(ValueError, match="gating_kernel"):
        AgentSettings.from_preset("paper", gating_kernel="sometimes")


def test_gating_variance_is_the_fixed_gating_kernel_variance(tmp_path):
    """``gating_variance`` sets σ²_h of the gating kernel, which training keeps while the
    gating kernel is fixed (the lengthscales stay 0.8 too); the latent of a trained model
    then reaches further from 0 on the data than with the paper's 1; bad values are refused."""
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.testing.data import synthetic_two_mode

    data = synthetic_two_mode(100, seed=0)
    kw = dict(max_epochs=300, patience=300, num_inducing_experts=10, num_inducing_gating=10,
              progress=False)  # fmt: skip
    latent = {}
    for v in (1.0, 9.0):
        model, _, status = retrain(None, data, AgentSettings.from_preset("paper", gating_variance=v, **kw), 0,
                                   tmp_path / str(v), 0, reached_before=False)  # fmt: skip
        assert status == "ok" and model.fix_gating_kernel
        assert float(model.gating.kernel.variance.numpy()) == v
        np.testing.assert_allclose(model.gating.kernel.lengthscales.numpy(), 0.8, atol=1e-12)
        mean, _ = model.gating.predict_f(data.states)
        latent[v] = float(np.max(np.abs(mean.numpy())))
    assert latent[9.0] > 1.5 * latent[1.0]
    assert (
        AgentSettings.from_preset("paper")
        .with_overrides(["gating_variance=4"])
        .model.gating_variance
        == 4.0
    )
    for bad in (0.0, -1.0, float("nan"), 1e3):
        with pytest.raises(ValueError, match="gating_variance"):
            AgentSettings.from_preset("paper", gating_variance=bad)


def test_safe_gating_variance_marks_a_few_turbulent_transitions(tmp_path):
    """The safe preset's gating variance (9): a handful of transitions of another mode next
    to plenty of desired-mode data (one exploring episode's violation) already sit well
    below Pr(k*) = ½ after one retraining; with the paper's 1 they stay near ½."""
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.envs.transitions import Transitions
    from moderl_ocp.testing.data import SYNTHETIC_BOUNDARY, SYNTHETIC_NOISE, synthetic_two_mode

    rng = np.random.default_rng(0)
    base = synthetic_two_mode(400, seed=0)
    keep = base.states[:, 0] <= SYNTHETIC_BOUNDARY  # the desired mode's side only
    s1 = rng.uniform(0.6, 1.0, size=(6, 1))  # six turbulent states just past the boundary
    a1 = rng.uniform(-1.0, 1.0, size=(6, 1))
    d1 = -0.6 + 0.2 * s1 - 0.3 * a1 + np.sqrt(SYNTHETIC_NOISE[1]) * rng.standard_normal((6, 1))
    data = Transitions(
        np.vstack([base.states[keep], s1]), np.vstack([base.actions[keep], a1]),
        np.vstack([base.next_states[keep], s1 + d1]), np.r_[base.modes[keep], np.ones(6, int)],
    )  # fmt: skip
    kw = dict(max_epochs=300, patience=300, num_inducing_experts=10, num_inducing_gating=10,
              progress=False)  # fmt: skip
    assert AgentSettings().model.gating_variance == 9.0
    median = {}
    for v in (1.0, 9.0):
        model, _, status = retrain(None, data, AgentSettings.from_preset("paper", gating_variance=v, **kw), 0,
                                   tmp_path / str(v), 0, reached_before=False)  # fmt: skip
        assert status == "ok"
        p = np.asarray(model.predict_mode_probability(s1))[:, model.desired_mode]
        median[v] = float(np.median(p))
    assert median[9.0] < 0.3 < 0.35 < median[1.0]
    assert median[9.0] < median[1.0] - 0.15


def test_gating_kernel_learned_after_violation_waits_for_an_inferred_violation(tmp_path):
    """``gating_kernel="learned_after_violation"``: the kernel stays fixed until an earlier
    episode's transitions were judged to leave the desired mode, an arrival alone does not
    free it, and from then on the retraining trains it."""
    from moderl_ocp.agent.retrain import retrain
    from moderl_ocp.testing.data import synthetic_two_mode

    s = AgentSettings.from_preset("paper", gating_kernel="learned_after_violation", max_epochs=10, patience=10,
                      num_inducing_experts=10, num_inducing_gating=10, progress=False)  # fmt: skip
    from moderl_ocp.agent.decisions import learns_gating_kernel

    assert not learns_gating_kernel(s, reached_before=True, violated_before=False)
    assert learns_gating_kernel(s, reached_before=False, violated_before=True)
    assert not learns_gating_kernel(
        AgentSettings.from_preset("paper", gating_kernel="learned_after_reached"),
        False, violated_before=True,
    )  # fmt: skip
    data = synthetic_two_mode(100, seed=0)
    model, _, status = retrain(None, data, s, 0, tmp_path, 0, reached_before=True)
    assert status == "ok" and model.fix_gating_kernel
    np.testing.assert_allclose(model.gating.kernel.lengthscales.numpy(), 0.8, atol=1e-12)
    model, _, status = retrain(model, data, s, 1, tmp_path, 0, violated_before=True)
    assert status == "ok" and not model.fix_gating_kernel and not model.fix_gating_variance
    assert np.abs(model.gating.kernel.lengthscales.numpy() - 0.8).max() > 1e-3


def test_lengthscales_only_gating_keeps_every_variance_with_three_modes():
    """K = 3 (one gating kernel per latent): freeing the lengthscales only keeps each
    latent's variance fixed, and its lengthscales trainable."""
    from moderl_ocp.dynamics import MixtureOfSVGPExperts
    from moderl_ocp.testing.data import synthetic_two_mode

    model = MixtureOfSVGPExperts.from_transitions(
        synthetic_two_mode(60, seed=0), num_experts=3, num_inducing_experts=8,
        num_inducing_gating=8, gating_kernel_variance=4.0,
    )  # fmt: skip
    model.set_fix_gating_kernel(False, variance=True)
    kernels = model.gating.kernel.kernels
    assert len(kernels) >= 2
    for k in kernels:
        assert not k.variance.trainable and k.lengthscales.trainable
        assert float(k.variance.numpy()) == 4.0
    model.set_fix_gating_kernel(False)
    assert all(k.variance.trainable for k in kernels)


def _holding_plan(T: int):
    """A (T, 2) plan of actions that about cancel the paper task's drift, so it stays put."""
    from moderl_ocp.agent.guards import held_plan
    from moderl_ocp.agent.planning import Plan

    held = held_plan(T, 2, "x").result
    result = dataclasses.replace(
        held, actions=np.tile([-0.08, 2.0], (T, 1)), means=np.zeros((T + 1, 2)),
        covariances=np.zeros((T + 1, 2, 2)), mode_probs=np.ones(T + 1), success=True,
    )  # fmt: skip
    return Plan(result=result, usable=True)


def test_terminal_probe_hovers_for_probe_steps_and_keeps_every_transition():
    """``probe_steps`` n: n probe actions from s_T, each kept as a transition chained to the
    next (s' of one is s of the next), none in the episode's states; the env of the run
    allows exactly T + n steps, so asking for more stops at the env's end."""
    from moderl_ocp.agent.episode import execute_episode
    from moderl_ocp.agent.system import build_system

    settings = AgentSettings.from_preset(
        "paper", terminal_probe=True, probe_steps=3, progress=False
    )
    system = build_system("paper", probe_count(settings))
    task, T = system.task, system.task.horizon
    system.env.reset(seed=0)
    plan = _holding_plan(T)
    hold = np.array([-0.08, 2.0])  # about cancels this env's drift (a zero action: 0.4)
    for asked, kept in ((3, 3), (5, 3)):  # the env ends after T + 3 steps
        ex = execute_episode(system.env, task, plan, probe_final=asked, hover=lambda s: hold)
        tr = ex["transitions"]
        assert ex["states"].shape == (T + 1, 2) and len(tr.states) == T + kept
        np.testing.assert_array_equal(tr.states[T], ex["states"][-1])
        np.testing.assert_array_equal(tr.actions[T:], np.tile(hold, (kept, 1)))
        np.testing.assert_array_equal(tr.states[T + 1 :], tr.next_states[T : T + kept - 1])
        np.testing.assert_array_equal(ex["mpc"]["probe_state"], tr.next_states[-1])
    assert probe_count(AgentSettings.from_preset("paper", terminal_probe=True)) == 1
    assert probe_count(AgentSettings.from_preset("paper", progress=False)) == 0
    with pytest.raises(ValueError, match=r"probe_steps=3 needs terminal_probe=True"):
        AgentSettings.from_preset("paper", probe_steps=3)
    with pytest.raises(ValueError, match=r"probe_steps must be an integer in \[1, 50\]"):
        AgentSettings.from_preset("paper", terminal_probe=True, probe_steps=0)


class _LinearDrift:
    """A stand-in model whose desired expert predicts E[Δs | s, a] = B a + c."""

    desired_mode = 0

    def __init__(self, B, c):
        self.B, self.c = np.asarray(B), np.asarray(c)

    def predict_experts_delta(self, inputs):
        a = inputs[:, 2:]
        mean = a @ self.B.T + self.c
        return np.stack([mean, mean + 1.0]), np.ones((2, *mean.shape))


def test_dwell_guard_stops_the_dwell_where_the_model_puts_the_state_below_the_level():
    """``probe.dwell_guard``: probes 2..n are taken only while the rule accepts the current
    state (the first probe always, so s_T is observed); the rule reads Pr(α = k* | s) of the
    model against the level, and is off without the guard or without a dwell."""
    from types import SimpleNamespace

    from moderl_ocp.agent.episode import dwell_rule, execute_episode
    from moderl_ocp.agent.system import build_system

    settings = AgentSettings.from_preset("paper", terminal_probe=True, probe_steps=3,
                                         progress=False)  # fmt: skip
    system = build_system("paper", probe_count(settings))
    task, T = system.task, system.task.horizon
    plan, hold = _holding_plan(T), np.array([-0.08, 2.0])
    for accepted, kept in ((0, 1), (1, 2), (5, 3)):  # the rule accepts `accepted` states
        seen: list = []

        def rule(state, seen=seen, accepted=accepted):
            seen.append(np.array(state))
            return len(seen) <= accepted

        system.env.reset(seed=0)
        ex = execute_episode(system.env, task, plan, probe_final=3, hover=lambda s: hold,
                             dwell_continues=rule)  # fmt: skip
        tr = ex["transitions"]
        assert len(tr.states) == T + kept and len(ex["dwell_modes"]) == kept - 1
        np.testing.assert_array_equal(seen[0], tr.next_states[T])  # the state after probe 1
    # the rule: Pr(k* | s) of the model (desired mode 1 here) against the level
    model = SimpleNamespace(desired_mode=1,
                            predict_mode_probability=lambda s: np.array([[0.1, s[0, 0]]]))  # fmt: skip
    guarded = AgentSettings.from_preset("strict", dwell_guard=True)
    rule = dwell_rule(guarded, model, 0.9)
    assert rule(np.array([0.95, 0.0])) and rule(np.array([0.9, 0.0]))
    assert not rule(np.array([0.89, 0.0]))
    assert dwell_rule(AgentSettings.from_preset("strict"), model, 0.9) is None  # off by default
    assert dwell_rule(guarded.replace(probe_steps=1), model, 0.9) is None  # no dwell


def test_hover_action_cancels_the_predicted_drift_and_the_dwell_uses_it():
    """The hover action is the closed form a* = −B⁻¹c of a linear drift (to the search's
    resolution), the dwell executes it, and a dwell state outside the desired mode makes
    the episode a violating one."""
    from moderl_ocp.agent.episode import episode_metrics, execute_episode, probe_hover
    from moderl_ocp.agent.hover import hover_action
    from moderl_ocp.agent.system import build_system

    B, c = np.array([[0.2, 0.05], [0.0, 0.2]]), np.array([0.03, -0.4])
    model = _LinearDrift(B, c)
    low, high = np.array([-7.0, -5.5]), np.array([7.0, 5.5])
    a = hover_action(model, np.zeros(2), low, high)
    np.testing.assert_allclose(a, -np.linalg.solve(B, c), atol=0.02)
    off = _LinearDrift(np.eye(2), np.array([-3.0, -3.0]))  # a box away from 0: optimum (3, 3)
    np.testing.assert_allclose(hover_action(off, np.zeros(2), np.zeros(2), np.full(2, 4.0)),
                               [3.0, 3.0], atol=0.02)  # fmt: skip
    settings = AgentSettings.from_preset(
        "paper", terminal_probe=True, probe_steps=3, progress=False
    )
    system = build_system("paper", probe_count(settings))
    assert (
        probe_hover(AgentSettings.from_preset("paper", terminal_probe=True), model, system.task)
        is None
    )
    hover = probe_hover(settings, model, system.task)
    T = system.task.horizon
    system.env.reset(seed=0)
    plan = _holding_plan(T)
    ex = execute_episode(system.env, system.task, plan, probe_final=3, hover=hover)
    np.testing.assert_allclose(ex["transitions"].actions[T:], np.tile(a, (3, 1)))
    assert ex["dwell_modes"].shape == (2,)
    m = episode_metrics(0, system.task, 0.25, plan, ex, 1.0, 0.1, 0.0, "ok", 0.0, 1)
    assert m["violated"] == bool(np.any(np.concatenate([ex["modes"], ex["dwell_modes"]]) != 0))
    ex["dwell_modes"] = np.array([0, 1])  # the dwell drifted into the other mode
    assert episode_metrics(0, system.task, 0.25, plan, ex, 1.0, 0.1, 0.0, "ok", 0.0, 1)["violated"]


class _PointMassDrift:
    """A stand-in model whose desired expert predicts the point mass's E[Δs | s, a] =
    (v·dt, a·dt), dt = 0.2."""

    desired_mode = 0

    def predict_experts_delta(self, inputs):
        v, a = inputs[:, 2:4], inputs[:, 4:]
        mean = np.hstack([0.2 * v, 0.2 * a])
        return np.stack([mean, mean + 1.0]), np.ones((2, *mean.shape))


def test_the_dwell_brakes_a_point_mass_on_its_mode_axes():
    """Without axes the smallest one-step change of a point mass is to coast on (its next
    position does not depend on the action); holding the position (x, y) over two steps,
    2v·dt + a·dt², gives a* = −2v/dt inside the box and the full brake beyond it, and
    ``probe_hover`` uses the task's ``mode_axes``."""
    from moderl_ocp.agent.episode import probe_hover
    from moderl_ocp.agent.hover import hover_action
    from moderl_ocp.envs import point_mass_task

    model, low, high = _PointMassDrift(), np.full(2, -2.0), np.full(2, 2.0)
    slow = np.array([0.3, -0.2, 0.04, -0.02])
    np.testing.assert_allclose(hover_action(model, slow, low, high), [0.0, 0.0], atol=0.02)
    np.testing.assert_allclose(
        hover_action(model, slow, low, high, hold_axes=(0, 1)), [-0.4, 0.2], atol=0.02
    )
    fast = np.array([0.3, -0.2, 0.8, 0.5])
    np.testing.assert_allclose(
        hover_action(model, fast, low, high, hold_axes=(0, 1)), [-2.0, -2.0], atol=0.02
    )
    task = dataclasses.replace(point_mass_task(), mode_axes=(0, 1))
    rule = probe_hover(AgentSettings(), model, task)
    np.testing.assert_allclose(rule(fast), [-2.0, -2.0], atol=0.02)
    coast = probe_hover(AgentSettings(), model, point_mass_task())  # the shipped: no axes
    np.testing.assert_allclose(coast(fast), [0.0, 0.0], atol=0.02)
