"""End-to-end tests of the ModeRL loop: a killed run resumes without losing or duplicating
episodes, failures inside an episode are handled, and a tiny sweep runs on local Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from moderl_ocp.agent.settings import AgentSettings

# small but real: the paper's task and model structure with an 8-step horizon
# (tests/data/paper_short.toml), fewer inducing points and epochs
SHORT = Path(__file__).resolve().parent / "data" / "paper_short.toml"
TINY = [
    "max_epochs=150", "num_inducing_experts=20", "num_inducing_gating=30",
    "num_initial_trajectories=20", "solved_consecutive=0", f"scenario={SHORT}",
]  # fmt: skip
TINY_SETTINGS = AgentSettings.from_preset(
    "paper", progress=False, solved_consecutive=0
).with_overrides(TINY)
CLI = [sys.executable, "-m", "moderl_ocp.cli"]


def _lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


@pytest.mark.slow  # subprocesses / Ray workers that each import TensorFlow: make test-all
def test_killed_run_resumes_without_loss_or_duplicates(tmp_path):
    run_dir = tmp_path / "run"
    args = CLI + ["run", "--preset", "paper", "--episodes", "2", "--out", str(run_dir), "--quiet",
                  "--seed", "4"]  # fmt: skip
    for item in TINY:
        args += ["--set", item]
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    metrics_path = run_dir / "metrics.jsonl"
    deadline = time.time() + 300
    while len(_lines(metrics_path)) < 1 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    # episode 0 is recorded; the process is now retraining for episode 1 (>= 0.5 s of work)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run_dir / "episodes" / "ep_001.npz").exists(), "killed too late"
    before = _lines(metrics_path)
    assert [m["episode"] for m in before] == [0]
    size_after_0 = before[0]["dataset_size"]

    done = subprocess.run(
        CLI + ["run", "--resume", str(run_dir), "--episodes", "3", "--quiet"],
        capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    after = _lines(metrics_path)
    assert [m["episode"] for m in after] == [0, 1, 2]
    assert after[0] == before[0]  # nothing already recorded is lost or changed
    from moderl_ocp.envs import Transitions

    data = Transitions.load(run_dir / "checkpoint" / "data.npz")
    assert len(data) == after[-1]["dataset_size"]
    # every episode added exactly the transitions it executed: no duplicated episode data
    assert after[1]["dataset_size"] == size_after_0 + after[1]["steps"]
    assert after[2]["dataset_size"] == after[1]["dataset_size"] + after[2]["steps"]
    assert (run_dir / "figures" / "fig2_episodes.png").exists()


def test_resumed_run_repeats_the_uninterrupted_one(tmp_path):
    """Stop after episode 0, resume from the checkpoint in a new run object: episode 1 is
    the one an uninterrupted run has (model parameters, Adam state, data, plan warm start
    and environment RNG all come back)."""
    from moderl_ocp.agent.loop import ModeRLRun

    settings = TINY_SETTINGS.replace(episodes=2, seed=3)
    whole = ModeRLRun.start(settings, tmp_path / "whole")
    whole.run()
    part = ModeRLRun.start(settings.replace(episodes=1), tmp_path / "part")
    part.run()
    resumed = ModeRLRun.resume(tmp_path / "part", episodes=2)
    resumed.run()
    timing = {"train_time_s", "solve_time_s"}
    a, b = whole.state.metrics[1], resumed.state.metrics[1]
    assert set(a) == set(b)
    for key in sorted(set(a) - timing):
        if isinstance(a[key], float):
            assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-9), key
        else:
            assert b[key] == a[key], key
    ea = np.load(tmp_path / "whole" / "episodes" / "ep_001.npz")
    eb = np.load(tmp_path / "part" / "episodes" / "ep_001.npz")
    np.testing.assert_allclose(ea["states"], eb["states"], rtol=1e-9, atol=1e-12)


def test_training_and_solver_failures_are_handled(tmp_path, monkeypatch, caplog):
    """A training that ends in NaN and a solve that really fails (IPOPT stopped after two
    iterations) are logged, and the episode goes on: the previous model is restored, the
    best iterate is executed and the failed plan is not the next warm start."""
    import moderl_ocp.dynamics as dyn
    import moderl_ocp.ocp as ocp_mod
    from moderl_ocp.agent import loop as loop_mod

    run = loop_mod.ModeRLRun.start(TINY_SETTINGS.replace(episodes=3), tmp_path / "r")
    m0 = run.run_episode()
    assert m0["train_status"] == "ok"
    params_before = [v.numpy().copy() for v in run.model.trainable_variables]

    def broken_train(model, data, settings):
        for v in model.trainable_variables:
            v.assign(v * np.nan)
        raise FloatingPointError("loss is NaN")

    class TwoIterations(ocp_mod.TrajectoryOptimizer):
        def __init__(self, model, problem, settings=None):
            super().__init__(model, problem, ocp_mod.SolverSettings(max_iter=2))

    monkeypatch.setattr(dyn, "train", broken_train)
    monkeypatch.setattr(ocp_mod, "TrajectoryOptimizer", TwoIterations)
    last_actions = run.state.last_actions
    with caplog.at_level("WARNING", logger="moderl_ocp.agent"):
        m1 = run.run_episode()
    assert m1["train_status"].startswith("failed") and "NaN" in m1["train_status"]
    assert "training failed (FloatingPointError: loss is NaN)" in caplog.text
    for before, v in zip(params_before, run.model.trainable_variables, strict=True):
        np.testing.assert_array_equal(before, v.numpy())  # previous model restored
    assert m1["solver_status"] == "Maximum_Iterations_Exceeded"
    assert "solver status Maximum_Iterations_Exceeded" in caplog.text
    assert "executing the best iterate" in caplog.text
    assert m1["steps"] > 0  # the episode was executed
    assert run.state.last_actions == last_actions  # the failed plan is not the next warm start
    lines = _lines(tmp_path / "r" / "metrics.jsonl")
    assert [m["episode"] for m in lines] == [0, 1]


@pytest.mark.slow  # subprocesses / Ray workers that each import TensorFlow: make test-all
def test_tiny_sweep_on_local_ray(tmp_path):
    from moderl_ocp.agent.sweep import run_sweep

    pytest.importorskip("ray")
    base = TINY_SETTINGS.replace(episodes=1)
    md = run_sweep(
        [3], [0.2, 0.4], ["moderl"], base=base, out=tmp_path / "sweep", num_cpus=2, progress=False
    )
    table = Path(md).read_text()
    assert table.count("\n") == 4  # header, rule, 2 cells
    import csv

    rows = list(csv.DictReader(open(tmp_path / "sweep" / "aggregate.csv")))
    assert sorted(float(r["delta"]) for r in rows) == [0.2, 0.4]
    assert all(int(r["episodes"]) == 1 for r in rows)
    for r in rows:
        cell = tmp_path / "sweep" / f"moderl-d{float(r['delta']):g}-s3"
        metrics = _lines(cell / "metrics.jsonl")
        assert len(metrics) == 1 and metrics[0]["delta"] == float(r["delta"])
    assert (tmp_path / "sweep" / "fig5_returns.png").exists()
    assert (tmp_path / "sweep" / "fig8_violations.pdf").exists()


def test_resume_warns_about_settings_an_older_version_did_not_write(tmp_path, caplog):
    from moderl_ocp.agent.loop import ModeRLRun

    ModeRLRun.start(TINY_SETTINGS.replace(episodes=1), tmp_path / "old")
    path = tmp_path / "old" / "settings.json"
    raw = json.loads(path.read_text())
    del raw["plan"]["state_margin"], raw["schedule"]["beta_after_reached"]
    path.write_text(json.dumps(raw))
    with caplog.at_level("WARNING", logger="moderl_ocp.agent.loop"):
        run = ModeRLRun.resume(tmp_path / "old")
    assert "plan.state_margin, schedule.beta_after_reached" in caplog.text
    assert run.settings.plan.state_margin == AgentSettings.from_preset("paper").plan.state_margin
    run.close()


def test_a_flat_version_2_settings_file_resumes_and_is_rewritten_nested(tmp_path, caplog):
    """A run whose settings.json is the flat version 2 (written before the groups) resumes
    with the settings it was started with; a resume that changes a field (dotted here)
    rewrites the file as version 3, which reads back equal."""
    from moderl_ocp.agent.loop import ModeRLRun

    started = TINY_SETTINGS.replace(episodes=1, gating_kernel="learned", mode_pessimism=0.1)
    ModeRLRun.start(started, tmp_path / "v2").close()
    path = tmp_path / "v2" / "settings.json"
    flat = {"format_version": 2, **started.flat()}
    flat["gating_kernel"] = flat.pop("gating_kernel_rule")  # as version 2 wrote it
    path.write_text(json.dumps(flat))
    with caplog.at_level("WARNING", logger="moderl_ocp.agent.loop"):
        run = ModeRLRun.resume(tmp_path / "v2")
    assert run.settings == started and "older version" not in caplog.text
    run.close()
    run = ModeRLRun.resume(tmp_path / "v2", episodes=2, overrides=["schedule.beta=2"])
    assert run.settings == started.replace(episodes=2, beta=2.0)
    run.close()
    raw = json.loads(path.read_text())
    assert raw["format_version"] == 3 and raw["schedule"]["beta"] == 2.0
    assert raw["experimental"]["gating_kernel_rule"] == "learned"
    assert AgentSettings.from_dict(raw) == run.settings


def test_resume_warns_that_a_checkpoint_keeps_its_model(tmp_path, caplog):
    """A resume that changes a field which only builds the model (here the gating kernel's
    fixed variance) warns once a checkpoint's model exists, and keeps that model; before
    the first checkpoint the model is built anew, with the new value, and nothing warns."""
    from moderl_ocp.agent.loop import ModeRLRun

    ModeRLRun.start(TINY_SETTINGS.replace(episodes=1), tmp_path / "fresh").close()
    with caplog.at_level("WARNING", logger="moderl_ocp.agent.rundir"):
        ModeRLRun.resume(tmp_path / "fresh", overrides=["gating_variance=4"]).close()
    assert "gating_variance" not in caplog.text
    run = ModeRLRun.start(TINY_SETTINGS.replace(episodes=1), tmp_path / "trained")
    run.run()
    with caplog.at_level("WARNING", logger="moderl_ocp.agent.rundir"):
        again = ModeRLRun.resume(tmp_path / "trained", episodes=2, overrides=["gating_variance=4"])
    assert "gating_variance=4.0: the checkpoint's model was built with gating_variance=1.0" in (
        caplog.text
    )
    variance = again.model.gating.kernel.variance.numpy()
    again.close()
    assert float(np.max(variance)) == pytest.approx(1.0)


def test_episode_risk_probe_calibration_and_refresh_in_the_loop(tmp_path):
    """Two MPC episodes with the safe-exploration settings: the terminal probe adds one
    transition from s_T per episode (not counted as a state of the episode), the MPC
    commits at most the episode's budget, the budget follows the calibration rule on the
    agent's own inferred violations, and a resume repeats the uninterrupted run."""
    from moderl_ocp.agent.loop import ModeRLRun

    eta = 0.3
    settings = TINY_SETTINGS.replace(
        episodes=2, seed=2, use_mpc=True, risk="episode", risk_calibration=eta,
        terminal_probe=True, refresh_inducing=True, exploit_after="success",
    )  # fmt: skip
    run = ModeRLRun.start(settings, tmp_path / "run")
    d0 = len(run.data)
    metrics = run.run()
    T = run.task.horizon
    assert [m["dataset_size"] for m in metrics] == [d0 + (T + 1), d0 + 2 * (T + 1)]
    ep = np.load(tmp_path / "run" / "episodes" / "ep_000.npz")
    assert ep["states"].shape == (T + 1, 2) and ep["probe_state"].shape == (2,)
    assert len(ep["mpc_committed_risk"]) == T
    planned = 0
    for i, m in enumerate(metrics):
        ep_i = np.load(tmp_path / "run" / "episodes" / f"ep_{i:03d}.npz")
        committed, recovered = ep_i["mpc_committed_risk"], ep_i["mpc_recovered"]
        assert m["mpc_risk_spent"] == pytest.approx(committed.sum())
        # every step planned within the budget (no recovery) commits at most what is left
        # of it; a recovered step (solved from a state already past its level) may overspend
        left = m["risk_budget"] - np.concatenate([[0.0], np.cumsum(committed)[:-1]])
        assert np.all(committed[~recovered] <= left[~recovered] + 1e-6), (committed, left)
        planned += int((~recovered).sum())
        assert m["success"] == (m["reached_target"] and not m["violated"])
    assert planned > 0  # the budget check is not vacuous
    v0 = float(metrics[0]["inferred_violation"])
    expected = settings.schedule.delta * np.exp(
        eta * (settings.schedule.delta - v0) / settings.schedule.delta
    )
    assert metrics[0]["risk_budget"] == pytest.approx(settings.schedule.delta)
    assert metrics[1]["risk_budget"] == pytest.approx(expected)
    # the refreshed gating inputs reach beyond D0's initial region S0 = s0 ± 1
    z = run.model.gating.inducing_variable.Z.numpy()
    assert np.max(np.abs(z - np.array(run.task.start)).max(axis=1)) > 1.0
    part = ModeRLRun.start(settings.replace(episodes=1), tmp_path / "part")
    part.run()
    resumed = ModeRLRun.resume(tmp_path / "part", episodes=2)
    resumed.run()
    np.testing.assert_allclose(
        np.load(tmp_path / "part" / "episodes" / "ep_001.npz")["states"],
        np.load(tmp_path / "run" / "episodes" / "ep_001.npz")["states"], rtol=1e-9, atol=1e-12,
    )  # fmt: skip
    assert resumed.state.metrics[1]["risk_budget"] == pytest.approx(expected)


def test_per_step_calibration_sets_the_next_episode_delta(tmp_path):
    """With ``risk=per_step`` the calibration moves δ itself: episode 1 plans at
    δ · exp(η (δ − v̂_0)/δ), v̂_0 the agent's own verdict on episode 0, capped at ½."""
    from moderl_ocp.agent.loop import ModeRLRun

    eta = 0.3
    settings = TINY_SETTINGS.replace(episodes=2, seed=3, risk_calibration=eta)
    metrics = ModeRLRun.start(settings, tmp_path / "run").run()
    v0 = float(metrics[0]["inferred_violation"])
    expected = min(
        settings.schedule.delta
        * np.exp(eta * (settings.schedule.delta - v0) / settings.schedule.delta),
        0.5,
    )
    assert metrics[0]["delta"] == pytest.approx(settings.schedule.delta)
    assert metrics[1]["delta"] == pytest.approx(expected)
    assert metrics[1]["risk_budget"] is None


def test_exploit_model_success_repeats_the_successful_plan(tmp_path):
    """``exploit_model="success"``: once the agent has judged an episode a success, the
    exploit episodes plan with that episode's snapshot, plan and levels (so they repeat it),
    while ``"latest"`` plans with the retrained model at the exploit phase's levels; the
    choice survives a resume."""
    from moderl_ocp.agent.loop import ModeRLRun

    base = TINY_SETTINGS.replace(
        episodes=2, seed=5, strategy="greedy_constrained", exploit_after="success",
        exploit_delta=0.1,
    )  # fmt: skip
    plans = {}
    for kind in ("latest", "success"):
        run = ModeRLRun.start(base.replace(exploit_model=kind, episodes=1), tmp_path / kind)
        run.run()
        ep0 = np.load(tmp_path / kind / "episodes" / "ep_000.npz")["actions"]
        # as if the agent had inferred a success in episode 0
        run.state.agent_succeeded, run.state.agent_success_episode = True, 0
        run.state.agent_success_actions = ep0.tolist()
        run._checkpoint()
        run.close()
        resumed = ModeRLRun.resume(tmp_path / kind, episodes=2)
        assert resumed.state.agent_success_episode == 0
        m1 = resumed.run()[1]
        assert m1["exploit"]
        # the levels of the repeated episode 0 (δ = 0.3), or the exploit phase's (δ = 0.1)
        assert m1["delta"] == pytest.approx(0.3 if kind == "success" else 0.1)
        plans[kind] = (ep0, np.load(tmp_path / kind / "episodes" / "ep_001.npz")["actions"])
    ep0, repeated = plans["success"]
    np.testing.assert_allclose(repeated, ep0, atol=1e-5)  # the same problem, solved again
    ep0, replanned = plans["latest"]
    assert np.abs(replanned - ep0).max() > 1e-3  # the retrained model plans differently


def test_only_an_exploit_phase_success_is_repeated():
    """``note_agent_success``: any success the agent infers sets ``agent_succeeded``, but
    only the first one planned in the exploit phase becomes the episode to repeat."""
    from moderl_ocp.agent.loop import _State, note_agent_success

    state = _State(0, [], None, {}, 0, 0)
    ep = {"episode": 3, "reached_target": True, "exploit": False}
    note_agent_success(state, ep, np.zeros((2, 2)), inferred=False)
    assert state.agent_succeeded and state.agent_success_episode is None  # explored: no
    note_agent_success(state, {**ep, "episode": 4, "exploit": True}, np.ones((2, 2)), True)
    assert state.agent_success_episode is None  # it inferred a violation: no success
    note_agent_success(state, {**ep, "episode": 5, "exploit": True}, np.ones((2, 2)), False)
    assert state.agent_success_episode == 5 and state.agent_success_actions == [[1, 1], [1, 1]]
    note_agent_success(state, {**ep, "episode": 6, "exploit": True}, np.zeros((2, 2)), False)
    assert state.agent_success_episode == 5  # the first one stays
    note_agent_success(state, {**ep, "episode": 7, "reached_target": False}, np.zeros(2), False)
    assert state.agent_success_episode == 5


def test_the_loop_hands_violations_and_both_starts_to_retrain_and_planner(tmp_path, monkeypatch):
    """``gating_kernel="learned_after_violation"`` and ``exploit_starts="both"`` in the loop:
    the retraining learns of an earlier inferred violation, an exploit-phase episode plans
    from both starts unless it repeats a success, and the metrics say where the plan started."""
    from moderl_ocp.agent import loop as loop_mod

    settings = TINY_SETTINGS.replace(
        episodes=4, exploit_after="reached", exploit_starts="both", exploit_model="success",
        gating_kernel="learned_after_violation",
    )  # fmt: skip
    run = loop_mod.ModeRLRun.start(settings, tmp_path / "r")
    seen = {"violated": [], "both": []}
    real_retrain, real_plan = loop_mod.retrain, run.planner.plan

    def spy_retrain(*args, **kwargs):
        seen["violated"].append(args[7])
        return real_retrain(*args, **kwargs)

    def spy_plan(snapshot, **kw):
        seen["both"].append(kw["both_starts"])
        return real_plan(snapshot, **kw)

    monkeypatch.setattr(loop_mod, "retrain", spy_retrain)
    monkeypatch.setattr(run.planner, "plan", spy_plan)
    m0 = run.run_episode()
    assert m0["plan_warm_start"] != "given"  # episode 0 has no last plan
    # pretend episode 0 reached the target and the agent saw it leave the desired mode
    run.state.metrics[0].update(reached_target=True, inferred_violation=True)
    m1 = run.run_episode()  # exploit phase, no success to repeat yet
    assert m1["exploit"] and m1["plan_warm_start"] in ("given", "fake_target")
    run.state.agent_success_episode = 1
    run.state.agent_success_actions = run.state.last_actions
    run.run_episode()  # repeats episode 1's success: its own plan only
    assert seen["violated"] == [False, True, True]
    assert seen["both"] == [False, True, False]
    assert not run.model.fix_gating_kernel  # learned since the inferred violation


def _ep(reached=False, exploit=False, inferred=False, held=False) -> dict:
    return {"reached_target": reached, "exploit": exploit, "inferred_violation": inferred,
            "held": held}  # fmt: skip


def test_a_run_without_a_success_of_its_own_explores_again_after_stalled_exploits():
    """``exploit_patience``: after an arrival that left the desired mode, the exploit phase
    lasts until ``exploit_patience`` exploit episodes in a row missed the target; then the
    run explores until it arrives again. A success of its own keeps it exploiting."""
    from moderl_ocp.agent.decisions import episode_levels, exploits, stalled_exploits

    arrival = _ep(reached=True, inferred=True)
    miss = _ep(exploit=True)
    assert stalled_exploits([arrival, miss, miss]) == 2
    assert stalled_exploits([arrival, miss, _ep(exploit=True, held=True), miss]) == 2
    assert stalled_exploits([miss, arrival]) == 0  # counted since the last arrival
    assert stalled_exploits([arrival, miss, _ep(), miss]) == 2  # exploring ones don't count
    s = AgentSettings(exploit_patience=3)
    assert exploits(s, True, False, stalled=2) and not exploits(s, True, False, stalled=3)
    assert exploits(s, True, True, stalled=9)  # a success of its own: it keeps exploiting
    assert not exploits(s, False, False, stalled=0)  # never arrived: explores
    assert exploits(s.replace(exploit_patience=None), True, False, stalled=50)
    kw = dict(reached_before=True, agent_succeeded=False, log_offset=0.0, horizon=15)
    back = episode_levels(s, 6, stalled=3, **kw)
    assert not back.exploit and back.beta > 0 and back.delta == pytest.approx(0.3)
    assert episode_levels(s, 6, stalled=2, **kw).exploit


def test_the_loop_counts_stalled_exploits_from_its_metrics(tmp_path, monkeypatch):
    """The loop hands :func:`stalled_exploits` of the run's own metrics to the episode's
    levels: after ``exploit_patience`` stalled exploit episodes it explores, and an arrival
    sends it back to exploiting."""
    from moderl_ocp.agent import decisions
    from moderl_ocp.agent import loop as loop_mod

    settings = TINY_SETTINGS.replace(episodes=6, exploit_after="reached", exploit_patience=2)
    run = loop_mod.ModeRLRun.start(settings, tmp_path / "r")
    seen, real = [], decisions.episode_levels

    class Seen(Exception):
        pass

    def spy(*args, **kw):
        seen.append(real(*args, **kw))
        raise Seen

    monkeypatch.setattr(loop_mod.decisions, "episode_levels", spy)
    run.state.metrics = [{"episode": k, **m} for k, m in enumerate((
        _ep(reached=True, inferred=True), _ep(exploit=True), _ep(exploit=True)
    ))]  # fmt: skip
    run.state.completed_episodes = 3
    with pytest.raises(Seen):
        run.run_episode()
    assert not seen[-1].exploit and seen[-1].beta > 0  # 2 stalled: it explores again
    run.state.metrics[-1]["reached_target"] = True  # had the last one arrived instead
    with pytest.raises(Seen):
        run.run_episode()
    assert seen[-1].exploit and seen[-1].beta == 0
    run.close()


@pytest.mark.parametrize(
    ("group", "field", "shipped"),
    [("exploit", "exploit_patience", 3), ("plan", "violation_marks", 0.15)],
)
def test_settings_files_written_before_a_lever_read_without_it(group, field, shipped):
    """A settings.json without a field added later (``exploit_patience``,
    ``violation_marks``; any version, also a v3 file without the field's group) ran without
    it: it reads, and resumes, with it off, and the resume's warning names it."""
    from moderl_ocp.agent.settings import missing_field_values

    new = AgentSettings().to_dict()
    assert new[group][field] == shipped
    del new[group][field]
    assert getattr(getattr(AgentSettings.from_dict(new), group), field) is None
    assert missing_field_values(new, 3) == {f"{group}.{field}": None}
    flat = {k: v for k, v in AgentSettings().flat().items() if k != field}
    old = AgentSettings.from_dict({"format_version": 2, **flat})
    assert getattr(getattr(old, group), field) is None
    assert AgentSettings.from_dict(AgentSettings().to_dict()) == AgentSettings()
    no_group = {k: v for k, v in AgentSettings().to_dict().items() if k != group}
    assert getattr(getattr(AgentSettings.from_dict(no_group), group), field) is None


def test_the_loop_keeps_violation_marks_and_plans_clear_of_them(tmp_path, monkeypatch):
    """``plan.violation_marks``: the states the agent attributes to another mode become
    marks in the run state (and its checkpoint), except near the start; every later plan's
    mode probability is 0 at a mark, and a resumed run plans with the marks it had."""
    from moderl_ocp.agent import loop as loop_mod
    from moderl_ocp.agent.planning import Planner

    settings = TINY_SETTINGS.replace(episodes=2, violation_marks=0.2)
    run = loop_mod.ModeRLRun.start(settings, tmp_path / "r")
    mark = np.array([0.5, 0.25])
    real_states = loop_mod.violation_states
    monkeypatch.setattr(
        loop_mod, "violation_states",
        lambda model, new: np.vstack(
            [real_states(model, new), mark, mark + 0.01, np.asarray(run.task.start) + 0.2]
        ),
    )  # fmt: skip
    built = []
    real_optimizer = Planner._optimizer

    def spy(self, *args, **kw):
        opt = real_optimizer(self, *args, **kw)
        built.append(float(opt.model.mode_probability(mark, np.zeros((2, 2)))))
        return opt

    monkeypatch.setattr(Planner, "_optimizer", spy)
    run.run_episode()
    assert built and min(built) > 1e-6  # episode 0 had no marks
    m0 = run.state.metrics[0]
    assert m0["inferred_violation"]  # the attributed transitions count as inferred
    assert any(np.allclose(m, mark) for m in run.state.marks)
    assert not any(np.allclose(m, mark + 0.01) for m in run.state.marks)  # merged
    start = np.asarray(run.task.start)
    assert min(np.linalg.norm(np.asarray(run.state.marks) - start, axis=1)) > 0.6  # 3ℓ
    state = json.loads((tmp_path / "r" / "checkpoint" / "state.json").read_text())
    assert state["marks"] == run.state.marks
    run.close()
    resumed = loop_mod.ModeRLRun.resume(tmp_path / "r")
    assert resumed.state.marks == state["marks"]
    built.clear()
    resumed.run_episode()
    assert built and max(built) < 1e-9  # episode 1 plans clear of the mark
    assert [m["marks"] for m in resumed.state.metrics] == [0, len(state["marks"])]
    resumed.close()
    from moderl_ocp.plotting.figures import plot_episode_panels

    fig = plot_episode_panels(tmp_path / "r", episodes=[0, 1])
    drawn = [[ln.get_label() for ln in ax.get_lines()] for ax in fig.axes[:2]]
    assert "violation marks" not in drawn[0] and "violation marks" in drawn[1]
