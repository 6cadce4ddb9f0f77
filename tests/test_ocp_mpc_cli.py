"""MPC mechanics on the linear model, and the ``solve`` CLI entry."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, TrajectoryOptimizer
from moderl_ocp.ocp.testing import linear_gaussian_model

PROB = OCPProblem(start=(-1.0, -1.0), target=(2.0, 2.0), action_low=(-5, -5),
                  action_high=(5, 5), horizon=6, strategy="greedy_constrained", delta=0.3)  # fmt: skip


def _simulate(mpc, steps, seed=0):
    A, B, c = np.eye(2), 0.2 * np.eye(2), np.zeros(2)
    rng = np.random.default_rng(seed)
    s = np.array(PROB.start)
    mpc.reset()
    for _ in range(steps):
        s = A @ s + B @ mpc(s) + c + 0.03 * rng.standard_normal(2)
    return s


def test_receding_mpc_shifts_and_records():
    mpc = MPC(PROB, linear_gaussian_model(boundary_offset=1.0))
    s = _simulate(mpc, 8)
    assert len(mpc.steps) == 8 and (mpc.solve_times > 0).all()
    assert all(st.horizon == 6 for st in mpc.steps)
    assert mpc.steps[0].result.warm_start == "fake_target"
    assert all(st.result.warm_start == "given" for st in mpc.steps[1:])
    assert s[0] < 1.0 + 0.1  # stays in the desired half-plane x < 1
    assert s[1] > 1.0  # and moves towards the target's y = 2


def test_shrinking_mpc_and_recovery():
    settings = MPCSettings(horizon_mode="shrinking", episode_length=6, min_horizon=2)
    mpc = MPC(PROB, linear_gaussian_model(boundary_offset=1.0), settings)
    _simulate(mpc, 6)
    assert [st.horizon for st in mpc.steps] == [6, 5, 4, 3, 2, 2]
    # a measured state beyond the boundary: the level is lowered instead of raising
    a = mpc(np.array([1.05, 0.0]))
    assert mpc.steps[-1].recovered and a.shape == (2,)
    with pytest.raises(ValueError, match="state"):
        mpc(np.array([np.nan, 0.0]))
    strict = MPC(PROB, linear_gaussian_model(boundary_offset=1.0), MPCSettings(recovery=False))
    with pytest.raises(ValueError, match="already violates"):
        strict(np.array([3.0, 0.0]))


def test_solver_failure_is_a_status_not_an_exception():
    from moderl_ocp.ocp import SolverSettings

    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=1.0), PROB,
                              SolverSettings(max_iter=1))  # fmt: skip
    res = opt.solve()
    assert res.status == "Maximum_Iterations_Exceeded" and not res.success
    assert res.actions.shape == (6, 2) and np.isfinite(res.actions).all()
    assert res.means.shape == (7, 2) and res.covariances.shape == (7, 2, 2)


@pytest.mark.parametrize("on_failure", ["previous_plan", "best_iterate"])
def test_failed_infeasible_step_falls_back_to_the_shifted_plan(on_failure):
    """A step whose solve fails with an iterate that crosses the boundary applies the
    previous plan's next action instead (``previous_plan``), or the iterate (``best_iterate``)."""
    from dataclasses import replace

    settings = MPCSettings(horizon_mode="receding", fill="zero", on_failure=on_failure)
    mpc = MPC(PROB, linear_gaussian_model(boundary_offset=1.0), settings)
    mpc.reset()
    s0 = np.array(PROB.start)
    first = mpc(s0)
    opt = mpc.optimizer(PROB.horizon)
    good_plan = mpc.steps[0].result.actions
    s1 = s0 + 0.2 * first  # the model's exact next state
    shifted = np.vstack([good_plan[1:], np.zeros((1, 2))])
    assert opt.max_violation(shifted, start=s1) <= 1e-6  # the fallback is feasible
    bad = np.tile([5.0, 0.0], (PROB.horizon, 1))  # full speed across x = 1
    bad_violation = opt.max_violation(bad, start=s1)
    assert bad_violation > 0.1
    real_solve = opt.solve

    def failing_solve(*args, **kwargs):
        res = real_solve(*args, **kwargs)
        return replace(res, actions=bad, success=False, status="Restoration_Failed",
                       max_violation=bad_violation)  # fmt: skip

    opt.solve = failing_solve
    action = mpc(s1)
    step = mpc.steps[-1]
    if on_failure == "previous_plan":
        assert step.fallback and step.applied_violation <= 1e-6
        np.testing.assert_allclose(action, shifted[0])
    else:
        assert not step.fallback and step.applied_violation == pytest.approx(bad_violation)
        np.testing.assert_allclose(action, bad[0])


D0 = Path(__file__).resolve().parents[1] / "models" / "paper_d0"


@pytest.mark.skipif(not (D0 / "snapshot.npz").exists(), reason="models/paper_d0 missing")
def test_cli_run_solve_json(capsys):
    from moderl_ocp.ocp.cli import run_solve

    code = run_solve(str(D0), [2.0, -2.5], [1.2, 3.0], 0.3, 0.0, "greedy_constrained", True)
    record = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(record) == {"actions", "means", "mode_probs", "status", "iterations",
                           "solve_time_s", "max_violation"}  # fmt: skip
    assert np.array(record["actions"]).shape == (15, 2)
    assert np.array(record["means"]).shape == (16, 2)
    assert min(record["mode_probs"][1:]) >= 0.7 - 1e-6 and record["max_violation"] <= 1e-6
    with pytest.raises(ValueError, match="strategy"):
        run_solve(str(D0), None, None, 0.3, 0.0, "pilco", False)


def test_ocp_does_not_import_tensorflow():
    import subprocess
    import sys

    code = (
        "import sys, moderl_ocp.ocp as o; from moderl_ocp.ocp import testing; "
        "testing.linear_gaussian_model(); print('tensorflow' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("strategy", ["moderl", "myopic", "aleatoric"])
def test_exploring_strategies_report_their_entropy(strategy):
    model = linear_gaussian_model(boundary_offset=1.0)
    prob = PROB.with_(strategy=strategy, beta=0.5)
    res = TrajectoryOptimizer(model, prob).solve()
    ref = float(model.entropy_function(prob.entropy_kind, prob.horizon + 1)(res.means.T))
    assert res.entropy_kind == prob.entropy_kind and res.entropy == pytest.approx(ref)
    assert res.objective == pytest.approx(res.cost - 0.5 * res.entropy)
    assert res.max_violation <= 1e-6
