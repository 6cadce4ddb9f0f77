"""Violation marks: the clearance factor against Monte Carlo, the marked mode probability
in the solver, and the agent's bookkeeping of marks."""

from __future__ import annotations

import numpy as np
import pytest

from moderl_ocp.ocp import OCPProblem, TrajectoryOptimizer
from moderl_ocp.ocp.marks import (
    check_marks,
    clearance_factor,
    marked_mode_probability,
    merge_marks,
)
from moderl_ocp.testing.models import linear_gaussian_model


def _monte_carlo(mean, cov, marks, length, n=400_000, seed=0):
    s = np.random.default_rng(seed).multivariate_normal(mean, cov, size=n)
    out = np.ones(n)
    for c in marks:
        out *= 1.0 - np.exp(-0.5 * np.sum((s - c) ** 2, axis=1) / length**2)
    return float(out.mean()), float(out.std() / np.sqrt(n))


@pytest.mark.parametrize("length", [0.15, 0.4])
def test_clearance_factor_matches_monte_carlo_for_one_mark(length):
    mean, cov = np.array([0.1, -0.2]), np.array([[0.04, 0.01], [0.01, 0.02]])
    mark = np.array([[0.2, -0.1]])
    want, se = _monte_carlo(mean, cov, mark, length)
    assert abs(clearance_factor(mean, cov, mark, length) - want) < 5 * se + 1e-4


def test_clearance_factor_matches_monte_carlo_in_four_dimensions():
    """The 4-state point mass: a full covariance, the mark off the mean in every entry."""
    mean = np.array([0.1, -0.2, 0.3, 0.0])
    A = np.array([[0.2, 0.0, 0.0, 0.0], [0.05, 0.15, 0.0, 0.0], [0.0, 0.1, 0.3, 0.0],
                  [0.02, 0.0, 0.05, 0.1]])  # fmt: skip
    cov, mark = A @ A.T, np.array([[0.2, -0.1, 0.2, 0.1]])
    want, se = _monte_carlo(mean, cov, mark, 0.3)
    assert abs(clearance_factor(mean, cov, mark, 0.3) - want) < 5 * se + 1e-4


def test_symbolic_factor_matches_numpy_and_is_zero_at_a_mark():
    fns = linear_gaussian_model(boundary_offset=5.0)  # Pr ≈ 1 near the origin
    marks = np.array([[0.0, 0.0], [0.3, 0.1], [-0.5, 0.4]])
    prob = marked_mode_probability(fns.mode_probability, marks, 0.2)
    for mean, cov in [((0.1, 0.05), 0.01 * np.eye(2)), ((1.0, -1.0), np.diag([0.02, 0.05]))]:
        base = float(fns.mode_probability(np.array(mean), cov))
        got = float(prob(np.array(mean), cov))
        assert got == pytest.approx(base * clearance_factor(mean, cov, marks, 0.2), rel=1e-10)
    assert float(prob(np.zeros(2), np.zeros((2, 2)))) == pytest.approx(0.0, abs=1e-12)
    far = np.array([4.0, 4.0])
    assert float(prob(far, np.zeros((2, 2)))) == pytest.approx(
        float(fns.mode_probability(far, np.zeros((2, 2)))), rel=1e-9
    )


def test_with_marks_survives_a_variant_and_propagation_switch_and_leaves_no_marks_alone():
    """A snapshot's functions marked under the ``paper`` variant keep the exact factor
    after switching to ``integrated`` (what TrajectoryOptimizer does for a problem) and to
    another propagation."""
    from moderl_ocp.ocp import ModelFunctions
    from moderl_ocp.testing.models import synthetic_snapshot

    fns = ModelFunctions.from_snapshot(synthetic_snapshot(), mode_probability="paper")
    assert fns.with_marks(np.zeros((0, 2)), 0.2) is fns
    marks = np.array([[0.5, 0.25], [-1.0, 1.0]])
    marked = fns.with_marks(marks, 0.2).with_mode_probability("integrated")
    marked = marked.with_propagation("linearized")
    plain = fns.with_mode_probability("integrated")
    assert marked.mode_probability_variant == "integrated"
    for mean, cov in [((0.5, 0.3), 0.01 * np.eye(2)), ((1.5, -1.0), np.diag([0.02, 0.05]))]:
        base = float(plain.mode_probability(np.array(mean), cov))
        assert float(marked.mode_probability(np.array(mean), cov)) == pytest.approx(
            base * clearance_factor(mean, cov, marks, 0.2), rel=1e-10
        )
    assert float(marked.mode_probability(marks[0], np.zeros((2, 2)))) < 1e-12
    assert float(plain.mode_probability(marks[0], np.zeros((2, 2)))) > 1e-3


def test_a_marked_plan_keeps_clear_of_the_mark():
    """The direct way from (-1, 0.1) to (1, 0.1) passes 0.1 from the origin; a mark there
    must push the solved plan off it, by about the distance where the factor reaches the
    level, and the plan still reaches the target."""
    fns = linear_gaussian_model(boundary_offset=50.0)  # no boundary: only the mark
    problem = OCPProblem(
        start=(-1.0, 0.1), target=(1.0, 0.1), action_low=(-5, -5), action_high=(5, 5),
        horizon=10, strategy="greedy_constrained", delta=0.1,
    )  # fmt: skip
    straight = TrajectoryOptimizer(fns, problem).solve(initial_guess=np.full((10, 2), (1.0, 0.0)))
    assert straight.success
    assert np.min(np.linalg.norm(straight.means, axis=1)) < 0.15
    length = 0.2
    marked = TrajectoryOptimizer(fns.with_marks([[0.0, 0.0]], length), problem)
    r = marked.solve(initial_guess=np.full((10, 2), (1.0, 0.0)))
    assert r.success and r.max_violation < 1e-6
    closest = float(np.min(np.linalg.norm(r.means[1:], axis=1)))
    # exp(−d²/(2ℓ²)) ≤ 0.1 at the level 0.9 (Σ small): d ≥ ℓ √(2 ln 10)
    assert closest >= 0.95 * length * np.sqrt(2 * np.log(10.0))
    assert np.linalg.norm(r.means[-1] - np.array([1.0, 0.1])) < 0.2


def test_merge_marks_keeps_distinct_states_only():
    old = np.array([[0.0, 0.0]])
    new = np.array([[0.05, 0.0], [1.0, 0.0], [1.02, 0.0], [0.0, 2.0]])
    merged = merge_marks(old, new, 0.2)
    np.testing.assert_array_equal(merged, [[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])


def test_bad_marks_are_refused_by_name():
    with pytest.raises(ValueError, match=r"marks must be an \(N, 2\) array"):
        check_marks(np.zeros((3, 4)), 2, 0.2)
    with pytest.raises(ValueError, match="finite"):
        check_marks([[np.nan, 0.0]], 2, 0.2)
    with pytest.raises((TypeError, ValueError), match="marks length"):
        check_marks([[0.0, 0.0]], 2, 0.0)


def _constant_probability(ds: int):
    import casadi as ca

    mu, cov = ca.MX.sym("mean", ds, 1), ca.MX.sym("cov", ds, ds)
    return ca.Function("one", [mu, cov], [1.0 + 0.0 * mu[0]], ["mean", "cov"], ["prob"])


def test_clearance_factor_on_mode_axes_matches_monte_carlo_over_those_coordinates():
    """``Task.mode_axes`` = (0, 1) on a 4-state system: the factor is the expectation of the
    clearance on the position only, whatever the velocity entries of the mean, the mark and
    the covariance."""
    mean = np.array([0.1, -0.2, 0.3, 0.0])
    A = np.array([[0.2, 0.0, 0.0, 0.0], [0.05, 0.15, 0.0, 0.0], [0.0, 0.1, 0.3, 0.0],
                  [0.02, 0.0, 0.05, 0.1]])  # fmt: skip
    cov, mark = A @ A.T, np.array([[0.2, -0.1, 2.0, -1.5]])
    want, se = _monte_carlo(mean[:2], cov[:2, :2], mark[:, :2], 0.3)
    assert abs(clearance_factor(mean, cov, mark, 0.3, axes=(0, 1)) - want) < 5 * se + 1e-4
    other = mean + np.array([0.0, 0.0, -1.0, 2.0])
    assert clearance_factor(other, cov, mark, 0.3, axes=(0, 1)) == pytest.approx(
        clearance_factor(mean, cov, mark, 0.3, axes=(0, 1)), rel=1e-12
    )


def test_symbolic_factor_on_mode_axes_matches_numpy_and_marks_every_velocity():
    """At a mark's position the factor on (x, y) is 0 at any velocity; over the whole state
    the same mark hardly counts for a state moving at another velocity."""
    prob = _constant_probability(4)
    marks = np.array([[0.5, -0.5, 1.0, 0.0], [-0.3, 0.2, 0.0, 0.0]])
    on_plane = marked_mode_probability(prob, marks, 0.15, axes=(0, 1))
    everywhere = marked_mode_probability(prob, marks, 0.15)
    rng = np.random.default_rng(3)
    for _ in range(3):
        mean, B = rng.normal(size=4) * 0.5, rng.normal(size=(4, 4)) * 0.1
        cov = B @ B.T + 1e-3 * np.eye(4)
        assert float(on_plane(mean, cov)) == pytest.approx(
            clearance_factor(mean, cov, marks, 0.15, axes=(0, 1)), rel=1e-10
        )
    moving = np.array([0.5, -0.5, -1.0, 1.0])  # the first mark's position, other velocity
    assert float(on_plane(moving, np.zeros((4, 4)))) == pytest.approx(0.0, abs=1e-12)
    assert float(everywhere(moving, np.zeros((4, 4)))) > 0.99


def test_a_planner_for_the_point_mass_marks_positions_only():
    """The agent's planner hands the task's ``mode_axes`` to the marks: on a point mass
    with mode_axes (0, 1) the marked mode probability is 0 at a mark's position at any
    velocity, under a 4-state snapshot."""
    import dataclasses

    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import point_mass_task
    from moderl_ocp.testing.models import point_mass_snapshot

    assert point_mass_task().mode_axes is None  # the shipped task leaves it off
    task = dataclasses.replace(point_mass_task(), mode_axes=(0, 1))
    planner = Planner(task, AgentSettings())
    mark = np.array([0.8, -1.0, 0.5, 0.5])
    planner.marks = mark[None, :]
    opt = planner._optimizer(point_mass_snapshot(2), beta=0.0, delta=0.3)
    elsewhere = np.array([0.8, -1.0, -1.0, 0.0])
    assert float(opt.model.mode_probability(elsewhere, np.zeros((4, 4)))) < 1e-12
    planner.marks = None
    plain = planner._optimizer(point_mass_snapshot(2), beta=0.0, delta=0.3)
    assert float(plain.model.mode_probability(elsewhere, np.zeros((4, 4)))) > 1e-3


def test_merge_marks_and_the_start_clearance_on_mode_axes():
    """States at one position with other velocities merge into one mark on (x, y), and a
    state near the start's position is not marked however fast it moves."""
    from moderl_ocp.agent.runstate import RunState, remember_marks

    new = np.array([[1.0, 1.0, 0.0, 0.0], [1.02, 1.0, 2.0, -2.0], [0.0, -2.0, 2.5, 2.5]])
    np.testing.assert_array_equal(merge_marks(np.zeros((0, 4)), new, 0.2, axes=(0, 1)), new[[0, 2]])
    assert len(merge_marks(np.zeros((0, 4)), new, 0.2)) == 3
    start = np.array([0.0, -2.0, 0.0, 0.0])
    for axes, want in [((0, 1), 1), (None, 3)]:
        state = RunState(
            completed_episodes=0, metrics=[], last_actions=None, env_rng={},
            consecutive_solved=0, desired_mode=0,
        )  # fmt: skip
        remember_marks(state, new, start, 0.2, axes)
        assert len(state.marks) == want


def test_bad_mode_axes_are_refused_by_name():
    import dataclasses

    from moderl_ocp.envs import Task, point_mass_task
    from moderl_ocp.ocp.marks import mark_axes

    with pytest.raises(ValueError, match=r"mark axes must be distinct state indices in 0\.\.3"):
        mark_axes((0, 4), 4)
    for bad in [(0, 0), (5,), (), ("x",), 1, (True,)]:
        with pytest.raises(ValueError, match=r"Task\.mode_axes must be distinct state indices"):
            dataclasses.replace(point_mass_task(), mode_axes=bad)
    task = dataclasses.replace(point_mass_task(), mode_axes=[1, 0])
    assert task.mode_axes == (0, 1)
    assert Task.from_dict(task.to_dict()).mode_axes == (0, 1)
