"""MPC mechanics on the linear model, and the ``solve`` CLI entry."""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, TrajectoryOptimizer
from moderl_ocp.testing.models import linear_gaussian_model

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


@pytest.mark.parametrize("scheme, later", [("rti", "shifted"), ("ipopt", "given")])
def test_receding_mpc_shifts_and_records(scheme, later):
    mpc = MPC(PROB, linear_gaussian_model(boundary_offset=1.0), MPCSettings(scheme=scheme))
    s = _simulate(mpc, 8)
    assert len(mpc.steps) == 8 and (mpc.solve_times > 0).all()
    assert all(st.horizon == 6 for st in mpc.steps)
    assert mpc.steps[0].result.warm_start == "fake_target"
    assert all(st.result.warm_start == later for st in mpc.steps[1:])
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
        "import sys, moderl_ocp.ocp as o; from moderl_ocp.testing import models as testing; "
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


def test_recovery_lowers_the_level_only_for_the_first_steps():
    """From a state beyond the boundary, recovery_steps=1 must bring the plan back to 1 − δ
    from its second state on; recovery_steps=None (the default) asks for p(s) − margin only."""
    outside = np.array([1.05, 0.0])
    probs = {}
    for steps in (1, None):
        mpc = MPC(PROB, linear_gaussian_model(boundary_offset=1.0),
                  MPCSettings(recovery_steps=steps))  # fmt: skip
        mpc.reset()
        mpc(outside)
        step = mpc.steps[-1]
        assert step.recovered and step.result.success
        p0 = mpc.optimizer(PROB.horizon).start_probability(outside)
        assert p0 < PROB.probability_level
        probs[steps] = step.result.mode_probs
        assert step.result.probability_level == pytest.approx(p0 - 1e-3)
    assert probs[1][1] >= probs[1][0] - 1e-3 - 1e-6
    assert np.all(probs[1][2:] >= PROB.probability_level - 1e-6)
    assert np.all(probs[None][1:] >= probs[None][0] - 1e-3 - 1e-6)
    assert probs[None][2:].max() < PROB.probability_level  # it settles outside instead
    with pytest.raises(ValueError, match="recovery_steps"):
        MPCSettings(recovery_steps=0)
    assert MPCSettings(recovery_steps=2.0).recovery_steps == 2


def test_per_step_probability_levels():
    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=1.0), PROB)
    levels = np.array([0.5, 0.5, 0.9, 0.9, 0.95, 0.95])
    res = opt.solve(probability_level=levels)
    assert res.success and res.max_violation <= 1e-6
    assert np.all(res.mode_probs[1:] >= levels - 1e-6)
    assert res.probability_level == 0.5
    with pytest.raises(ValueError, match="probability_level"):
        opt.solve(probability_level=[0.5, 0.9])
    with pytest.raises(ValueError, match="probability_level"):
        opt.solve(probability_level=1.0)


@pytest.mark.parametrize("backoff", [0.0, 2.0])
def test_shifted_multipliers_cover_the_state_bounds(backoff):
    """With state bounds every constraint block (actions, state bounds, mode) is shifted by
    one step; before, any state bound made the multiplier warm start silently unavailable."""
    prob = PROB.with_(state_low=(-3.0, -3.0), state_high=(3.0, 3.0), state_margin=0.1,
                      state_backoff=backoff)  # fmt: skip
    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=1.0), prob)
    opt.solve()
    lam = opt._previous_lam_g
    T, blocks = prob.horizon, [2, 2] + ([2] if backoff else []) + [1]
    assert lam.size == opt.opti.ng == T * sum(blocks)
    shifted = opt.shifted_multipliers(T)
    assert shifted is not None and shifted.size == lam.size
    offset = 0
    for rows in blocks:
        old = lam[offset : offset + rows * T].reshape(T, rows)
        new = shifted[offset : offset + rows * T].reshape(T, rows)
        np.testing.assert_array_equal(new[:-1], old[1:])
        np.testing.assert_array_equal(new[-1], old[-1])
        offset += rows * T
    assert opt.shifted_multipliers(T - 2).size == (T - 2) * sum(blocks)


def test_multiple_shooting_shifts_its_defect_multipliers():
    """Sparse multiple shooting poses its defects (Ds + Ds(Ds+1)/2 rows per step) before the
    other blocks; the layout is checked by value at the solution (defects ≈ 0, the action
    box's rows are the actions step by step) and every block, defects included, shifts."""
    from moderl_ocp.ocp import SolverSettings

    prob = PROB.with_(state_low=(-3.0, -3.0), state_high=(3.0, 3.0), state_margin=0.1,
                      state_backoff=2.0)  # fmt: skip
    opt = TrajectoryOptimizer(
        linear_gaussian_model(boundary_offset=1.0), prob, SolverSettings(transcription="multiple")
    )
    result = opt.solve()
    T, blocks = prob.horizon, [5, 2, 2, 2, 1]
    assert opt._constraint_blocks() == blocks
    lam = opt._previous_lam_g
    assert lam.size == opt.opti.ng == T * sum(blocks)
    g = np.array(opt.opti.debug.value(opt.opti.g)).reshape(-1)
    np.testing.assert_allclose(g[: 5 * T], 0.0, atol=1e-6)
    np.testing.assert_allclose(g[5 * T : 7 * T].reshape(T, 2), result.actions, atol=1e-9)
    assert np.abs(lam[: 5 * T]).max() > 0
    # the defects are step-major: moving the variables of step 2 (x = [vec A; vec Z]) moves
    # the defect rows of steps 2 and 3 only
    g_of = ca.Function("g", [opt.opti.x, opt.opti.p], [opt.opti.g])
    x = np.array(opt.opti.debug.value(opt.opti.x)).reshape(-1)
    p = np.array(opt.opti.debug.value(opt.opti.p)).reshape(-1)
    moved = x.copy()
    moved[2 * T + 5 * 2 : 2 * T + 5 * 3] += 0.1
    changed = np.flatnonzero(np.abs(np.array(g_of(moved, p) - g_of(x, p)).reshape(-1)[: 5 * T]) > 0)
    assert changed.size and changed.min() >= 5 * 2 and changed.max() < 5 * 4
    shifted = opt.shifted_multipliers(T)
    offset = 0
    for rows in blocks:
        old = lam[offset : offset + rows * T].reshape(T, rows)
        new = shifted[offset : offset + rows * T].reshape(T, rows)
        np.testing.assert_array_equal(new[:-1], old[1:])
        offset += rows * T


def test_shrinking_mpc_keeps_one_transcription_across_the_auto_threshold():
    """``transcription="auto"`` is resolved once for an MPC at its full horizon, so a
    shrinking horizon that falls below ``multiple_min_horizon`` keeps multiple shooting and
    its shifted multipliers fit every re-plan (before, the step from T = 6 to 5 handed a
    single-shooting NLP the multiple-shooting multipliers and failed)."""
    from moderl_ocp.ocp import SolverSettings

    prob = PROB.with_(horizon=6)
    mpc = MPC(prob, linear_gaussian_model(boundary_offset=1.0),
              MPCSettings(horizon_mode="shrinking"), SolverSettings(multiple_min_horizon=6))  # fmt: skip
    assert mpc.solver.transcription == "multiple"
    _simulate(mpc, 6)
    assert {type(o.transcription).__name__ for o in mpc._optimizers.values()} == {
        "StagewiseMultipleShooting"
    }
    assert len(mpc._optimizers) == 6 and all(s.result.success for s in mpc.steps)
