"""OCPProblem / SolverSettings validation and the bad-input errors of the solver."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from moderl_ocp.envs import paper_scenario
from moderl_ocp.ocp import OCPProblem, SolverSettings, TrajectoryOptimizer
from moderl_ocp.testing.models import linear_gaussian_model

BOX = dict(action_low=(-5, -5), action_high=(5, 5))


def _problem(**kw):
    base = dict(start=(-1.0, -1.0), target=(2.0, 2.0), **BOX)
    base.update(kw)
    return OCPProblem(**base)


@pytest.mark.parametrize("delta", [0.0, 1.0, -0.1, 1.5])
def test_delta_outside_unit_interval(delta):
    with pytest.raises(ValueError, match="delta"):
        _problem(delta=delta)


def test_negative_beta_and_bad_horizon():
    with pytest.raises(ValueError, match="beta"):
        _problem(beta=-1.0)
    with pytest.raises(ValueError, match="horizon"):
        _problem(horizon=0)
    with pytest.raises(ValueError, match="horizon"):
        _problem(horizon=2.5)


def test_bounds_lower_above_upper():
    with pytest.raises(ValueError, match="action_low"):
        _problem(action_low=(1.0, -1.0), action_high=(0.0, 1.0))


def test_strategy_risk_variant_and_weights():
    with pytest.raises(ValueError, match="strategy"):
        _problem(strategy="pilco")
    with pytest.raises(ValueError, match="risk"):
        _problem(risk="sometimes")
    with pytest.raises(ValueError, match="mode_probability"):
        _problem(mode_probability="exact")
    with pytest.raises(ValueError, match="R"):
        _problem(R=0.0)
    with pytest.raises(ValueError, match="target"):
        _problem(target=(1.0, 2.0, 3.0))


def test_frozen_round_trip_and_levels():
    p = _problem(delta=0.3, horizon=15, risk="joint")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.delta = 0.1  # type: ignore[misc]
    q = OCPProblem.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q == p
    assert p.probability_level == pytest.approx(1 - 0.3 / 15)
    assert p.with_(risk="per_step").probability_level == pytest.approx(0.7)
    assert np.allclose(p.H_matrix, 100 * np.eye(2)) and np.allclose(p.Q_matrix, np.eye(2))


def test_from_task_uses_paper_table1():
    p = OCPProblem.from_task(paper_scenario(), strategy="moderl", beta=10.0)
    assert p.start == (2.0, -2.5) and p.target == (1.2, 3.0) and p.horizon == 15
    assert p.delta == 0.3 and p.constrained and p.entropy_kind == "joint"


def test_from_scenario_is_the_old_name_of_from_task():
    """Both names give equal problems, from a quadcopter Scenario and from a plain Task,
    overrides included; the task's own fields reach the problem."""
    from moderl_ocp.envs import point_mass_task

    task = point_mass_task()
    for source in (paper_scenario(), task):
        kw = dict(strategy="greedy_constrained", delta=0.2, state_margin=0.05)
        assert OCPProblem.from_scenario(source, **kw) == OCPProblem.from_task(source, **kw)
    p = OCPProblem.from_task(task, delta=0.2)
    assert p.start == tuple(task.start) and p.horizon == task.horizon and p.delta == 0.2
    assert p.state_low == tuple(task.domain_low) and p.initial_width == task.initial_width


def test_recovery_levels():
    """Below the level: max(p0 − margin, 0) on the first ``steps`` steps, the level after;
    at or above it: no recovery."""
    from moderl_ocp.ocp.problem import RECOVERY_MARGIN, recovery_levels

    assert recovery_levels(0.9, 0.9, 5) is None and recovery_levels(0.9, 0.95, 5) is None
    np.testing.assert_array_equal(recovery_levels(0.9, 0.5, 4), np.full(4, 0.5 - RECOVERY_MARGIN))
    np.testing.assert_array_equal(
        recovery_levels(0.9, 0.5, 4, margin=0.1, steps=2), [0.4, 0.4, 0.9, 0.9]
    )
    np.testing.assert_array_equal(recovery_levels(0.9, 0.01, 3, margin=0.1), np.zeros(3))


def test_settings_validation():
    with pytest.raises(ValueError, match="transcription"):
        SolverSettings(transcription="collocation")
    with pytest.raises(ValueError, match="hessian"):
        SolverSettings(hessian="bfgs")
    with pytest.raises(ValueError, match="fake_target_fraction"):
        SolverSettings(fake_target_fraction=(2.0,))
    opts = SolverSettings(ipopt_options={"mu_strategy": "adaptive"}).ipopt_dict()
    assert opts["mu_strategy"] == "adaptive" and opts["print_level"] == 0


def test_solve_errors_name_the_argument():
    model = linear_gaussian_model(boundary_offset=1.0)
    opt = TrajectoryOptimizer(model, _problem(strategy="greedy_constrained"))
    with pytest.raises(ValueError, match="already violates the mode constraint"):
        opt.solve(start=(3.0, 0.0))  # w·s = 3 > b = 1: deep in the other mode
    with pytest.raises(ValueError, match="delta"):
        opt.solve(delta=1.0)
    with pytest.raises(ValueError, match="beta"):
        opt.solve(beta=-0.5)
    with pytest.raises(ValueError, match="start"):
        opt.solve(start=(0.0, np.nan))
    with pytest.raises(ValueError, match="initial_guess"):
        opt.solve(initial_guess=np.zeros((3, 2)))


def test_model_problem_mismatch():
    model = linear_gaussian_model()
    with pytest.raises(ValueError, match="desired_mode"):
        TrajectoryOptimizer(model, _problem(desired_mode=1))
    with pytest.raises(ValueError, match="state_dim"):
        TrajectoryOptimizer(model, OCPProblem(start=(0, 0, 0), target=(1, 1, 1), **BOX))


def test_a_scenarios_initial_region_is_the_one_the_warm_start_uses():
    """OCPProblem.from_task carries S0's half-width, and the §5.1 fake targets lie in
    s0 ± that width (SolverSettings.initial_width overrides it when set)."""
    scenario = dataclasses.replace(paper_scenario(), initial_width=0.3)
    problem = OCPProblem.from_task(scenario, strategy="greedy_constrained", horizon=4)
    assert problem.initial_width == 0.3
    assert OCPProblem.from_dict(problem.to_dict()).initial_width == 0.3
    model = linear_gaussian_model(boundary_offset=10.0)
    s0, target = np.array(problem.start), np.array(problem.target)
    for settings, width in ((SolverSettings(), 0.3), (SolverSettings(initial_width=0.7), 0.7)):
        opt = TrajectoryOptimizer(model, problem, settings.with_(warm_start_tol=None))
        fakes = []
        run = opt._run

        def spy(s, tg, *args, _run=run, _fakes=fakes, **kwargs):
            _fakes.append(np.array(tg))
            return _run(s, tg, *args, **kwargs)

        opt._run = spy
        opt.solve()
        step = np.clip(target - s0, -width, width)
        expected = [s0 + f * step for f in settings.fake_target_fraction]
        np.testing.assert_allclose(fakes[0], expected[0])  # the first fake target
        assert np.all(np.abs(np.array(fakes[:-1]) - s0) <= width + 1e-12)
    with pytest.raises(ValueError, match="initial_width"):
        problem.with_(initial_width=0.0)


def test_the_mpc_and_the_planner_take_the_recovery_levels_from_one_function(monkeypatch):
    """Both recoveries are :func:`recovery_levels`'s: with it replaced, both return its
    levels."""
    import types

    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.ocp import MPC, MPCSettings
    from moderl_ocp.ocp import mpc as mpc_module
    from moderl_ocp.ocp import problem as problem_module

    calls = []

    def fake(level, p0, horizon, margin=1e-3, steps=None):
        calls.append((level, p0, horizon))
        return np.full(horizon, -1.0)

    monkeypatch.setattr(problem_module, "recovery_levels", fake)
    monkeypatch.setattr(mpc_module, "recovery_levels", fake)
    prob = _problem(strategy="greedy_constrained", delta=0.3, horizon=4)
    opt = types.SimpleNamespace(problem=prob, start_probability=lambda s: 0.5)
    np.testing.assert_array_equal(Planner._recovery_level(opt, 0.3), np.full(4, -1.0))
    mpc = types.SimpleNamespace(
        problem=prob, settings=MPCSettings(), _full_level=lambda: 0.7, _episode_budget=None,
        _spent=0.0,
    )  # fmt: skip
    level, budget, recovered = MPC._risk_for_step(mpc, opt, np.zeros(2), 3)
    np.testing.assert_array_equal(level, np.full(3, -1.0))
    assert recovered and budget is None
    assert calls == [(pytest.approx(0.7), 0.5, 4), (0.7, 0.5, 3)]


def test_the_problem_field_types_are_the_vocabulary():
    """The Literal types of OCPProblem's word fields list exactly the words of
    ``moderl_ocp.words`` (one definition, so a word added there is accepted here)."""
    from typing import get_args, get_type_hints

    from moderl_ocp import words
    from moderl_ocp.ocp import OCPProblem

    hints = get_type_hints(OCPProblem)
    assert get_args(hints["strategy"]) == words.STRATEGIES
    assert get_args(hints["risk"]) == words.RISKS
    assert get_args(hints["mode_probability"]) == words.MODE_PROBABILITY_VARIANTS
