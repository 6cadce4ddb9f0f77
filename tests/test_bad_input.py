"""Every bad input is refused before work starts with a one-line error naming the
argument or file, the value and what is accepted; no traceback on the CLI; no silent
wrong result; no run directory damaged or overwritten."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.cli import main
from moderl_ocp.ocp import OCPProblem, SolverSettings, TrajectoryOptimizer
from moderl_ocp.testing.models import linear_gaussian_model

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "moderl_ocp.cli"]
MODEL = str(ROOT / "models" / "paper_d0")
BOX = dict(action_low=(-1.0, -1.0), action_high=(1.0, 1.0))


# ------------------------------------------------------------- 1. validated up front
@pytest.mark.parametrize(
    "changes,match",
    [
        (dict(delta_rate=1e6, episodes=2), r"delta_rate=1000000.0 .* reach 1.194 >= 1"),
        (dict(delta=0.5, delta_rate=2.0, delta_steps=1, episodes=3), r"δ must stay in \(0, 1\)"),
        (dict(delta_steps=0), "delta_steps must be an integer >= 1"),
        (dict(beta_steps=0), "beta_steps must be an integer >= 1"),
        (dict(beta_rate=1e6, episodes=30), "β schedule exceed"),
        (dict(num_experts=6), r"num_experts must be in 2..5; got 6: K = 2"),
        (dict(num_inducing_gating=1_000_000), r"num_inducing_gating .* \[1, 1000\] .*O\(M³\)"),
        (dict(num_inducing_experts=5000), r"num_inducing_experts .*limit is 1000"),
        (dict(num_initial_trajectories=10**7), "num_initial_trajectories"),
        (dict(beta=float("nan")), "beta must be a finite number; got nan"),
        (dict(delta=float("inf")), "delta must be a finite number"),
        (dict(gating_lengthscale=float("nan")), "gating_lengthscale"),
        (dict(beta_after_reached=float("inf")), "beta_after_reached"),
        (dict(episodes=2.5), "episodes must be an integer"),
        (dict(seed=-1), r"seed must be an integer in \[0, 2147483647\]"),
        (dict(use_mpc="yes"), "use_mpc must be true or false"),
        (dict(solved_distance=0.0), "solved_distance"),
        (dict(delta_rate=1e300), r"delta_rate=1e\+300 .* reach 1e\+869 >= 1"),  # no overflow
        (dict(delta=0.005), r"delta=0.005 is below delta_min=0.01"),
        (dict(delta_min=0.9), r"delta=0.3 is below delta_min=0.9"),
        (dict(beta=2e6), r"beta must be a finite number in \[0, 1e\+06\]"),
        (dict(beta_after_reached=1e300), r"beta_after_reached must be .* \[0, 1e\+06\]"),
        (dict(beta=10, beta_rate=10, beta_steps=1, episodes=8), "β schedule exceed 1e\\+06"),
    ],
)
def test_agent_settings_refused_up_front(changes, match):
    with pytest.raises(ValueError, match=match):
        AgentSettings.from_preset("paper", **changes)


def test_a_tightening_delta_schedule_is_accepted():
    s = AgentSettings.from_preset(
        "paper", delta_rate=0.5, episodes=200
    )  # clamps at delta_min, stays in (0, 1)
    assert all(0 < s.schedule.delta_schedule(i) < 1 for i in range(200))
    s = AgentSettings.from_preset(
        "paper", delta=0.3, delta_rate=1.05, episodes=30
    )  # 0.3·1.05^2.9 < 1
    assert s.schedule.delta_schedule(29) < 1


# ------------------------------------------------------------------ CLI, in process
@pytest.mark.parametrize(
    "argv,match",
    [
        (["run", "--beta", "nan"], "--beta: must be a finite number; got nan"),
        (["run", "--delta", "inf"], "--delta: must be a finite number"),
        (["run", "--delta-schedule", "0"], "--delta-schedule: must be a finite number > 0"),
        (["run", "--seed", "-3"], r"--seed: must be an integer in \[0, "),
        (["run", "--episodes", "x"], "--episodes: must be an integer >= 1; got 'x'"),
        (["solve", "--model", MODEL, "--horizon", "1000"], r"--horizon: must be .*\[1, 200\]"),
        (["solve", "--model", MODEL, "--start", "nan", "0"], "--start: must be a finite number"),
        (
            ["sweep", "--scenario", "nope.toml"],
            "--scenario: scenario file 'nope.toml' does not exist",
        ),
        (["rollout", "--scenario", "nope"], "--scenario: scenario must be one of"),
        (["sweep", "--num-cpus", "0"], "--num-cpus: must be an integer >= 1; got 0"),
    ],
)
def test_cli_argument_errors(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert __import__("re").search(match, err), err


@pytest.mark.parametrize(
    "argv,match",
    [
        (["run", "--delta-schedule", "1e6", "--episodes", "2"], "reach 1.194 >= 1"),
        (["run", "--set", "delta_steps=0"], "delta_steps must be an integer >= 1"),
        (["run", "--set", "num_experts=6"], "num_experts must be in 2..5"),
        (["run", "--set", "num_inducing_gating=1000000"], "limit is 1000"),
        (["run", "--set", "beta=nan"], "beta must be a finite number"),
        (["run", "--set", "terminal_probe=maybe"], r"cannot read 'maybe' as a boolean \(true"),
        (["run", "--set", "probe_steps=2.5"], "cannot read '2.5' as an integer"),
        (["solve", "--model", MODEL, "--beta", "1e308"], r"beta must be .* \[0, 1e\+06\]"),
        (["plot", "/no/such/run"], "run directory /no/such/run does not exist"),
        (["plot", __file__], "is not a directory"),
        (["solve", "--model", MODEL, "--target", "1e300", "0"], "target .* outside the domain"),
        (["solve", "--model", MODEL, "--start", "-9", "0"], "start .* outside the domain"),
    ],
)
def test_cli_setting_errors_exit_2_with_one_line(argv, match, capsys, tmp_path):
    if argv[0] == "run":
        argv = argv + ["--out", str(tmp_path / "r")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert __import__("re").search(match, err), err
    assert not (tmp_path / "r").exists()  # refused before the directory was made


# --------------------------------------------------------------- 2. solver options
@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(ipopt_options={"no_such_option": 1}), ValueError, "'no_such_option' is not an IPOPT"),
        (dict(ipopt_options={"max_iter": "abc"}), TypeError, r"\['max_iter'\] must be an integer"),
        (dict(ipopt_options={"max_iter": 1.5}), TypeError, "max_iter"),
        (dict(ipopt_options={"tol": -1.0}), ValueError, r"\['tol'\] must be a real number > 0"),
        (dict(ipopt_options={"tol": float("nan")}), ValueError, "tol"),
        (dict(ipopt_options={"mu_strategy": "fast"}), ValueError, "monotone"),
        (dict(ipopt_options={"print_level": 99}), ValueError, "<= 12"),
        (dict(solver="snopt"), ValueError, r"solver must be one of \['ipopt', 'sqpmethod'\]"),
        (dict(solver="sqpmethod", ipopt_options={"mu_strategy": "adaptive"}), ValueError, "sqp"),
        (dict(solver="sqpmethod", ipopt_options={"max_iter": "x"}), TypeError, "integer"),
        (dict(plugin_options={"no_such": 1}), ValueError, "Unknown option: no_such"),
        (dict(plugin_options={"print_time": "abc"}), ValueError, "print_time"),
        (dict(max_iter=True), TypeError, "max_iter"),
        (dict(max_cpu_time=0.0), ValueError, "max_cpu_time"),
        (dict(max_cpu_time=float("nan")), ValueError, "max_cpu_time"),
        (dict(warm_start_tol=float("inf")), ValueError, "warm_start_tol"),
        (dict(ipopt_options=[("tol", 1)]), TypeError, "ipopt_options must be a dict"),
    ],
)
def test_solver_settings_refused_before_building(kwargs, error, match):
    with pytest.raises(error, match=match):
        SolverSettings(**kwargs)


def test_documented_ipopt_options_are_accepted():
    SolverSettings(ipopt_options={"mu_strategy": "adaptive", "tol": 1, "sb": "yes"})
    SolverSettings(solver="sqpmethod", ipopt_options={"max_iter": 5, "qpsol": "qrqp"})


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_a_solve_over_its_time_limit_stops_as_a_failure(solver):
    """No solve runs away: past ``max_cpu_time`` it stops with a failure status (sqpmethod
    has no time option, so an iteration callback stops it)."""
    problem = OCPProblem(start=(0.0, 0.0), target=(2.0, 1.0), horizon=8, strategy="greedy", **BOX)
    model = linear_gaussian_model(boundary_offset=2.0)
    free = TrajectoryOptimizer(model, problem, SolverSettings(solver=solver)).solve()
    assert free.success and free.iterations > 1
    limited = SolverSettings(solver=solver, max_cpu_time=1e-9, warm_start_tol=None)
    res = TrajectoryOptimizer(model, problem, limited).solve()
    assert res.status == "Maximum_CpuTime_Exceeded" and not res.success
    assert res.iterations < free.iterations
    # one deadline for the whole solve(): the §5.1 warm-start solves stop at it too
    constrained = problem.with_(strategy="greedy_constrained", target=(2.5, 1.0))
    model = linear_gaussian_model(boundary_offset=1.0)
    res = TrajectoryOptimizer(model, constrained, limited.with_(warm_start_tol=1e-2)).solve()
    assert res.status == "Maximum_CpuTime_Exceeded"
    assert res.stats["fake_target_iterations"] <= res.stats["fake_target_solves"]


@pytest.fixture(scope="module")
def optimizer():
    problem = OCPProblem(start=(0.0, 0.0), target=(0.5, 0.0), horizon=5, strategy="greedy", **BOX)
    return TrajectoryOptimizer(linear_gaussian_model(boundary_offset=2.0), problem)


@pytest.mark.parametrize(
    "lam_g,match",
    [
        (np.full(10, np.nan), "lam_g must be finite"),
        (np.full(10, np.inf), "lam_g must be finite"),
        (np.zeros(3), r"lam_g must have one multiplier per constraint row \(10\); got 3"),
        (np.zeros(11), "got 11"),
    ],
)
def test_lam_g_checked(optimizer, lam_g, match):
    assert optimizer.opti.ng == 10
    with pytest.raises(ValueError, match=match):
        optimizer.solve(lam_g=lam_g)


# ---------------------------------------------------------- 5. nonsense values
@pytest.mark.parametrize(
    "changes,match",
    [
        (dict(target=(1e300, 0.0)), r"target \[1e\+300, 0.0\] lies outside the domain"),
        (dict(start=(5.0, 0.0)), "start .* outside the domain"),
        (dict(target=(0.0, np.nan)), "target must be finite"),
        (dict(horizon=1000), "horizon must be <= 200"),
        (dict(horizon=float("nan")), "horizon must be an integer"),
        (dict(beta=np.inf), "beta must be a finite"),
        (dict(delta=np.nan), "delta"),
        (dict(state_margin=np.nan), "state_margin"),
        (dict(desired_mode=np.nan), "desired_mode"),
        (dict(start=(1e300, 0.0), state_low=None, state_high=None), "overflows float64"),
        (dict(Q=1e200), r"OCPProblem.Q entries must be at most 1e\+12 in magnitude"),
        (dict(H=(1.0, -1e15)), r"OCPProblem.H entries must be at most 1e\+12"),
    ],
)
def test_problem_fields_refused(changes, match):
    base = dict(start=(0.0, 0.0), target=(1.0, 0.0), state_low=(-3, -3), state_high=(3, 3))
    with pytest.raises((ValueError, TypeError), match=match):
        OCPProblem(**{**base, **BOX, **changes})


def test_start_and_target_of_solve_must_lie_in_the_domain():
    problem = OCPProblem(
        start=(0.0, 0.0), target=(1.0, 0.0), horizon=4, strategy="greedy",
        state_low=(-3, -3), state_high=(3, 3), **BOX,
    )  # fmt: skip
    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=2.0), problem)
    with pytest.raises(ValueError, match="target .* outside the domain"):
        opt.solve(target=(0.0, 1e300))
    with pytest.raises(ValueError, match="start .* outside the domain"):
        opt.solve(start=(-4.0, 0.0))


@pytest.mark.parametrize("target", [(1e300, 0.0), (0.0, -1e200), (1e170, 1e170)])
def test_a_non_finite_objective_is_never_a_success(target):
    """A problem whose cost overflows is refused when it is made; a solve-time target that
    makes it overflow gives a failure status, never a success."""
    with pytest.raises(ValueError, match="overflows float64"):
        OCPProblem(start=(0.0, 0.0), target=target, horizon=3, strategy="greedy", **BOX)
    problem = OCPProblem(start=(0.0, 0.0), target=(1.0, 0.0), horizon=3, strategy="greedy", **BOX)
    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=2.0), problem)
    result = opt.solve(target=target)
    assert not np.isfinite(result.objective)
    assert result.success is False and result.status != "Solve_Succeeded"


# ------------------------------------------------------ 6. the env after termination
@pytest.mark.parametrize("how", ["truncated", "terminated"])
def test_env_step_after_the_episode_ended_raises_until_reset(how):
    from gymnasium.error import ResetNeeded

    from moderl_ocp.envs import QuadcopterNavigation

    env = QuadcopterNavigation()
    env.reset(seed=0)
    hold = -np.array(env.scenario.noise_mean[0]) / env.scenario.dt  # cancels the mode-0 drift
    action = hold if how == "truncated" else np.array([7.0, 7.0])
    for _ in range(env.scenario.horizon):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert truncated if how == "truncated" else terminated
    state = env.state
    for _ in range(2):
        with pytest.raises(ResetNeeded, match="call reset"):
            env.step(np.zeros(2))
    np.testing.assert_array_equal(env.state, state)  # nothing integrated
    env.reset()
    env.step(np.zeros(2))


# ------------------------------------------------------ 3. and 4. run directories
TINY = dict(
    strategy="greedy", episodes=1, max_epochs=20, num_inducing_experts=10,
    num_inducing_gating=10, num_initial_trajectories=10, solved_consecutive=0, progress=False,
)  # fmt: skip


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A real run directory after one (tiny, greedy) episode."""
    from moderl_ocp.agent.loop import ModeRLRun

    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    run = ModeRLRun.start(AgentSettings.from_preset("paper", **TINY), run_dir)
    run.run()
    run.close()
    return run_dir


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _edit_state(run: Path, fn) -> None:
    path = run / "checkpoint" / "state.json"
    raw = json.loads(path.read_text())
    fn(raw)
    path.write_text(json.dumps(raw))


DAMAGE = [
    ("checkpoint/data.npz", _truncate, r"checkpoint/data.npz is damaged \(truncated"),
    ("checkpoint/optimizer.npz", _truncate, r"checkpoint/optimizer.npz is damaged"),
    ("checkpoint/state.json", _truncate, r"checkpoint/state.json is damaged \(truncated"),
    ("checkpoint/model/config.json", _truncate, r"model/config.json is damaged"),
    ("checkpoint/model/params.npz", _truncate, r"params.npz does not match"),
    ("settings.json", _truncate, r"settings.json is damaged"),
    ("checkpoint/state.json", Path.unlink, r"incomplete checkpoint: .*state.json is missing"),
    ("checkpoint/data.npz", Path.unlink, r"incomplete checkpoint: data.npz missing"),
    ("checkpoint", shutil.rmtree, r"state.json is missing while .*metrics.jsonl records"),
    ("d0.npz", "d0", r"d0.npz is damaged"),
    (
        "state:type",
        lambda r: r.update(completed_episodes="one"),
        r"'completed_episodes' must be int",
    ),
    ("state:missing", lambda r: r.pop("env_rng"), r"missing fields \['env_rng'\]"),
    ("state:count", lambda r: r.update(completed_episodes=5), r"'metrics' has 1 entries"),
    ("state:list", lambda r: r.update(metrics={}), r"'metrics' must be list"),
]


@pytest.mark.parametrize(
    "target,damage,match", DAMAGE, ids=[f"{d[0]}-{i}" for i, d in enumerate(DAMAGE)]
)
def test_a_damaged_run_directory_is_refused_naming_the_file(
    tiny_run, tmp_path, target, damage, match
):
    from moderl_ocp.agent.loop import ModeRLRun

    run = _copy(tiny_run, tmp_path / "run")
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    if target.startswith("state:"):
        _edit_state(run, damage)
    elif damage == "d0":  # killed before episode 0 completed, then d0.npz damaged
        shutil.rmtree(run / "checkpoint")
        (run / "metrics.jsonl").write_text("")
        _truncate(run / "d0.npz")
    else:
        damage(run / target)
    damaged = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match=match):
        ModeRLRun.resume(run, episodes=3)
    after = {p: p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != ".lock"}
    assert after == {p: b for p, b in damaged.items() if p.name != ".lock"}  # nothing written
    assert before  # (the copy was real)


def test_cli_resume_of_a_damaged_run_is_one_line_without_traceback(tiny_run, tmp_path):
    run = _copy(tiny_run, tmp_path / "run")
    _truncate(run / "checkpoint" / "data.npz")
    done = subprocess.run(
        CLI + ["run", "--resume", str(run)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert "Traceback" not in done.stderr
    assert "checkpoint/data.npz is damaged" in last and last.startswith("moderl-ocp run: error")


def test_a_second_process_on_a_locked_run_is_refused(tiny_run, tmp_path):
    from moderl_ocp.agent.rundir import RunLock

    run = _copy(tiny_run, tmp_path / "run")
    lock = RunLock(run)
    try:
        done = subprocess.run(
            CLI + ["run", "--resume", str(run), "--episodes", "2"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert f"run {run} is in use by pid {os.getpid()}" in done.stderr
        assert len(json.loads((run / "checkpoint" / "state.json").read_text())["metrics"]) == 1
    finally:
        lock.release()


def test_a_lock_is_exclusive_in_process_and_a_dead_owner_is_taken_over(tmp_path):
    from moderl_ocp.agent.rundir import RunInUseError, RunLock

    first = RunLock(tmp_path)
    with pytest.raises(RunInUseError, match=f"in use by pid {os.getpid()}"):
        RunLock(tmp_path)
    first.release()
    # a lock file left by a process that died (its flock went with it) is taken over
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".lock").write_text(f"{dead.pid}\n")
    second = RunLock(tmp_path)
    assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())
    second.release()


def test_out_must_be_a_new_empty_or_run_directory(tmp_path, capsys):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "settings.json").write_text('{"my": "own file"}')
    (user / "notes.txt").write_text("keep me")
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    for out, match in [
        (user, "is a non-empty directory that is not a run directory"),
        (afile, "is a file, not a directory"),
        (afile / "sub", "cannot create the directory"),
    ]:
        assert main(["run", "--episodes", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err
    assert (user / "settings.json").read_text() == '{"my": "own file"}'
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt", "settings.json"]
    assert afile.read_text() == "x"


def test_a_failed_start_leaves_no_directory_behind(tmp_path, monkeypatch):
    from moderl_ocp.agent import loop

    def boom(*args, **kwargs):
        raise ValueError("D0 collection failed")

    monkeypatch.setattr(loop, "collect_initial_dataset", boom)
    out = tmp_path / "new" / "run"
    with pytest.raises(ValueError, match="D0 collection failed"):
        loop.ModeRLRun.start(AgentSettings.from_preset("paper", **TINY), out)
    assert not (tmp_path / "new").exists()
    existing = tmp_path / "empty"
    existing.mkdir()
    with pytest.raises(ValueError, match="D0 collection failed"):
        loop.ModeRLRun.start(AgentSettings.from_preset("paper", **TINY), existing)
    assert existing.is_dir()  # the user's directory stays; only what the start made goes


def test_start_refuses_a_directory_that_holds_a_run(tiny_run, tmp_path):
    from moderl_ocp.agent.loop import ModeRLRun

    run = _copy(tiny_run, tmp_path / "run")
    before = (run / "settings.json").read_bytes()
    with pytest.raises(ValueError, match="already holds a run"):
        ModeRLRun.start(AgentSettings.from_preset("paper", **TINY), run)
    assert (run / "settings.json").read_bytes() == before


def test_a_sweep_grid_whose_cells_share_a_directory_is_refused(tmp_path):
    from moderl_ocp.agent.sweep import run_sweep

    for kw in (dict(seeds=[1, 1], deltas=[0.3]), dict(seeds=[1], deltas=[0.1234567, 0.1234568])):
        # the default base is the safe preset, which runs MPC: the cells end in -mpc
        with pytest.raises(ValueError, match="share the run directory 'moderl-d0.123457-s1-mpc'|"
                           "share the run directory 'moderl-d0.3-s1-mpc'"):  # fmt: skip
            run_sweep(**kw, out=tmp_path / "sweep")
    with pytest.raises(ValueError, match="num_cpus must be None or an integer >= 1; got 0"):
        run_sweep([1], [0.3], out=tmp_path / "sweep", num_cpus=0)
    assert not (tmp_path / "sweep").exists()  # refused before anything was written


def test_a_resume_cannot_shorten_a_run_or_change_its_scenario(tiny_run, tmp_path):
    from moderl_ocp.agent.loop import ModeRLRun

    run = _copy(tiny_run, tmp_path / "run")
    again = ModeRLRun.resume(run, episodes=2)
    again.run()  # now 2 episodes are done
    again.close()
    before = (run / "settings.json").read_bytes()
    with pytest.raises(ValueError, match="--episodes 1 is fewer than the 2 episodes"):
        ModeRLRun.resume(run, episodes=1)
    with pytest.raises(ValueError, match="scenario='tip' cannot be set on resume"):
        ModeRLRun.resume(run, overrides=["scenario=tip"])
    assert (run / "settings.json").read_bytes() == before  # nothing rewritten


def test_export_force_never_replaces_a_run_directory(tiny_run, tmp_path):
    from moderl_ocp.export.cli import run_export

    run = _copy(tiny_run, tmp_path / "run")
    files = sorted(p.relative_to(run) for p in run.rglob("*"))
    for out in (run, run / "snapshots"):
        with pytest.raises(ValueError, match="holds a ModeRL run or the model being exported"):
            run_export(str(run / "snapshots" / "ep_000"), str(out), force=True)
    model = run / "checkpoint" / "model"  # a dynamics save exported onto itself
    with pytest.raises(ValueError, match="holds a ModeRL run or the model being exported"):
        run_export(str(model), str(model), force=True)
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == files


def test_a_malformed_legacy_region_is_named():
    from moderl_ocp.envs import World

    noise = dict(noise_mean=((0.0, 0.0), (0.0, 0.0)), noise_var=((1e-3, 1e-3), (1e-3, 1e-3)))
    for regions in ([[]], [[1.0]], [[1, 5]]):
        with pytest.raises(ValueError, match=r"World.regions\[0\] must be a region table or"):
            World(dt=0.2, regions=regions, **noise)
    with pytest.raises(ValueError, match=r"World.regions\[0\]: ModeRegion"):
        World(dt=0.2, regions=[[1, [[0, 0], [1, 1]]]], **noise)  # two vertices only
    tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    assert World(dt=0.2, regions=[[1.0, tri]], **noise).regions[0].mode == 1  # as before


def test_a_sweep_checks_its_settings_at_the_grid_delta_and_reads_old_cells(tmp_path, capsys):
    """The sweep's shared settings are checked at the grid's δ (not the default 0.3), and a
    cell written before a field existed is compared with that field's default."""
    import json

    from moderl_ocp.agent.sweep import _check_existing_cells, cell_name

    argv = ["sweep", "--delta", "0.6", "--set", "delta_min=0.5", "--seeds", "1", "1"]
    assert main(argv + ["--out", str(tmp_path / "s")]) == 2
    assert "share the run directory" in capsys.readouterr().err  # past the δ checks
    cell = AgentSettings.from_preset("paper", delta=0.3, seed=1, progress=False)
    old = {"format_version": 2, **cell.flat()}  # flat, and without two fields of today
    for name in ("mode_pessimism", "explore_target", "gating_kernel_rule"):
        del old[name]
    (tmp_path / "o" / cell_name(cell)).mkdir(parents=True)
    (tmp_path / "o" / cell_name(cell) / "settings.json").write_text(json.dumps(old))
    _check_existing_cells(tmp_path / "o", [cell])  # the same settings: accepted
    with pytest.raises(ValueError, match=r"other settings \(probe_steps, terminal_probe\)"):
        _check_existing_cells(tmp_path / "o", [cell.replace(terminal_probe=True, probe_steps=2)])


# ------------------------------------------------ every CLI error has one form, exit 2
def _snapshot_copy(tmp_path: Path, scenario) -> Path:
    """models/paper_d0's snapshot (json + npz) with its scenario record replaced."""
    d = tmp_path / "model"
    d.mkdir()
    shutil.copy(ROOT / "models" / "paper_d0" / "snapshot.npz", d / "snapshot.npz")
    meta = json.loads((ROOT / "models" / "paper_d0" / "snapshot.json").read_text())
    meta["scenario"] = scenario
    (d / "snapshot.json").write_text(json.dumps(meta))
    return d


def _one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"moderl-ocp {command}: error: "), err
    assert "Traceback" not in err and " ERROR " not in err  # no log line, no timestamp
    return err


@pytest.mark.parametrize(
    "scenario,match",
    [
        ("paper", r"scenario must be a dict \(a Scenario or Task record\) or None; got 'paper'"),
        ([1, 2], r"scenario must be a dict .* got \[1, 2\] \(list\)"),
        (7, r"scenario must be a dict .* got 7 \(int\)"),
        ({"regions": 5}, r"snapshot.json: the snapshot's scenario record is neither a Scenario"),
        ({"name": "paper", "start": [0.0, 0.0]}, r"neither a Scenario .* nor a Task .*missing"),
    ],
)
def test_solve_names_a_malformed_scenario_in_the_snapshot(scenario, match, capsys, tmp_path):
    model = _snapshot_copy(tmp_path, scenario)
    assert main(["solve", "--model", str(model)]) == 2
    assert __import__("re").search(match, _one_error_line(capsys, "solve"))


def test_a_whole_task_record_in_the_snapshot_is_the_problem_solved(tmp_path, capsys):
    """A Task record (what a run on a user system writes) is read as that task."""
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.ocp import load_model

    task = paper_scenario().task
    moved = {**task.to_dict(), "target": [-1.0, 2.0]}
    model = load_model(_snapshot_copy(tmp_path, moved))
    assert model.scenario.target == (-1.0, 2.0) and model.scenario.horizon == task.horizon


def test_export_errors_have_the_cli_form(tmp_path, capsys):
    missing = tmp_path / "missing"
    assert main(["export", str(missing), "--out", str(tmp_path / "o1")]) == 2
    assert f"model directory {missing} does not exist" in _one_error_line(capsys, "export")
    model = _snapshot_copy(tmp_path, "paper")
    assert main(["export", str(model), "--out", str(tmp_path / "o2")]) == 2
    err = _one_error_line(capsys, "export")
    assert f"export of {model} failed: " in err and "scenario must be a dict" in err
    assert not (tmp_path / "o2").exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "mine.txt").write_text("x")
    assert main(["export", str(MODEL), "--out", str(busy)]) == 2
    assert "already exists; pass --force to replace it" in _one_error_line(capsys, "export")
    assert [p.name for p in busy.iterdir()] == ["mine.txt"]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"scheme": "sqp"}, r"MPCSettings.scheme must be one of \['rti', 'ipopt'\]; got 'sqp'"),
        ({"horizon_mode": "fixed"}, r"MPCSettings.horizon_mode must be one of"),
        ({"fill": "mean"}, r"MPCSettings.fill must be one of \['repeat', 'zero'\]"),
        (
            {"episode_length": 0},
            r"MPCSettings.episode_length must be None or an integer >= 1; got 0",
        ),
        ({"min_horizon": 2.5}, r"MPCSettings.min_horizon must be an integer"),
        ({"recovery_steps": True}, r"MPCSettings.recovery_steps must be None or an integer"),
        (
            {"recovery_margin": 1.0},
            r"MPCSettings.recovery_margin must be a finite number in \[0, 1\)",
        ),
        (
            {"min_risk_budget": 0.0},
            r"MPCSettings.min_risk_budget must be a finite number in \(0, 1\)",
        ),
        ({"min_risk_budget": float("nan")}, r"MPCSettings.min_risk_budget must be a finite number"),
    ],
)
def test_mpc_settings_name_the_field_the_value_and_what_is_accepted(changes, message):
    from moderl_ocp.ocp import MPCSettings

    with pytest.raises(ValueError, match=message):
        MPCSettings(**changes)
    assert MPCSettings(episode_length=20.0, recovery_steps=3).episode_length == 20  # as before
