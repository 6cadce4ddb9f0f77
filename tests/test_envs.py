"""Tests of the quadcopter environment, scenarios, transitions and D0 collection."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import moderl_ocp  # noqa: F401  (registers the environment)
from moderl_ocp.envs import (
    ENV_ID,
    ModeRegion,
    QuadcopterNavigation,
    Scenario,
    Transitions,
    collect_initial_dataset,
    obstacle_scenario,
    paper_scenario,
)
from moderl_ocp.envs.geometry import points_in_polygon


def test_import_does_not_load_tensorflow():
    code = (
        "import sys, importlib, moderl_ocp; "
        "[importlib.import_module(m) for m in ('moderl_ocp.envs', 'moderl_ocp.export', "
        "'moderl_ocp.ocp', 'moderl_ocp.agent.loop', 'moderl_ocp.agent.sweep', "
        "'moderl_ocp.plotting', 'moderl_ocp.cli')]; "
        "assert 'tensorflow' not in sys.modules, 'tensorflow imported'; "
        "import os; assert os.environ['TF_USE_LEGACY_KERAS'] == '1'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_paper_scenario_matches_issue():
    sc = paper_scenario()
    assert sc.start == (2.0, -2.5) and sc.target == (1.2, 3.0)
    assert sc.horizon == 15 and sc.dt == 0.2
    assert sc.action_low == (-7.0, -5.5) and sc.action_high == (7.0, 5.5)
    assert len(sc.regions[0].vertices) == 21
    np.testing.assert_array_equal(sc.H_matrix, 100 * np.eye(2))


def test_polygon_membership_against_hand_cases():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    pts = np.array([[1, 1], [3, 1], [-0.1, 0.5], [1.9, 1.9], [1, 2.5]])
    np.testing.assert_array_equal(points_in_polygon(pts, square), [True, False, False, True, False])
    # concave "L" shape: the notch is outside
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    np.testing.assert_array_equal(
        points_in_polygon(np.array([[0.5, 1.5], [1.5, 1.5], [1.5, 0.5]]), ell), [True, False, True]
    )


def test_paper_modes_at_known_points():
    sc = paper_scenario()
    assert sc.mode_at([2.0, -2.5]) == 0  # start
    assert sc.mode_at([1.2, 3.0]) == 0  # target, above the fan region
    assert sc.mode_at([1.5, 0.5]) == 1  # in front of the fan
    assert sc.mode_at([2.9, 1.7]) == 1
    assert sc.mode_at([-1.0, 0.5]) == 0
    assert sc.mode_at([2.0, -0.5]) == 0  # just below the region's lower edge


def _noise_samples(state, n=4000, seed=0):
    env = QuadcopterNavigation()
    a = np.zeros(2)
    eps = np.empty((n, 2))
    env.reset(seed=seed)
    for i in range(n):
        env.reset(options={"state": state})
        s1, *_ = env.step(a)
        eps[i] = s1 - np.asarray(state)
    return eps


@pytest.mark.parametrize("state,mode", [((2.0, -2.5), 0), ((1.5, 0.5), 1)])
def test_noise_statistics_per_mode(state, mode):
    sc = paper_scenario()
    eps = _noise_samples(state)
    n = len(eps)
    mu, var = np.array(sc.noise_mean[mode]), np.array(sc.noise_var[mode])
    # mean within 4 standard errors; variance within 4 standard errors of a chi² estimate
    assert np.all(np.abs(eps.mean(0) - mu) < 4 * np.sqrt(var / n))
    assert np.all(np.abs(eps.var(0, ddof=1) - var) < 4 * var * np.sqrt(2 / (n - 1)))


def test_transition_deterministic_part_and_clipping():
    env = QuadcopterNavigation()
    env.reset(seed=1)
    env.reset(options={"state": [0.0, -2.0]})
    s1, _, _, _, info = env.step(np.array([100.0, -100.0]))
    np.testing.assert_array_equal(info["clipped_action"], [7.0, -5.5])
    expected = np.array([0.0, -2.0]) + np.array([7.0, -5.5]) * 0.2 + np.array([0.02, -0.4])
    assert np.all(np.abs(s1 - expected) < 6 * np.sqrt([0.0002, 0.0001]))


def test_reward_against_hand_computation():
    env = QuadcopterNavigation()
    s0, _ = env.reset(seed=3)
    a = np.array([1.0, 2.0])
    _, r, _, _, _ = env.step(a)
    # −((2−1.2)² + (−2.5−3)²) − (1 + 4)
    assert r == pytest.approx(-(0.8**2 + 5.5**2) - 5.0, abs=1e-12)


def test_truncation_after_horizon_with_terminal_reward():
    env = QuadcopterNavigation()
    s, _ = env.reset(seed=0)
    total = 0.0
    for t in range(15):
        a = np.array([0.0, 2.0])  # cancels the -0.4 drift: stays put
        s_prev = s
        s, r, terminated, truncated, _ = env.step(a)
        total += r
        assert not terminated
        assert truncated == (t == 14)
    stage = -np.sum((s_prev - np.array([1.2, 3.0])) ** 2) - 4.0
    terminal = -100 * np.sum((s - np.array([1.2, 3.0])) ** 2)
    assert r == pytest.approx(stage + terminal, rel=1e-12)


def test_termination_on_leaving_domain():
    env = QuadcopterNavigation()
    env.reset(seed=0)
    _, r, terminated, truncated, info = env.step(np.array([0.0, -5.5]))  # y: -2.5 -1.1 -0.4
    assert terminated and not truncated
    assert info["t"] == 1


def test_seeding_reproducible():
    def run(seed):
        env = gym.make(ENV_ID)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(10):
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            out.append(obs)
            if terminated or truncated:  # stepping on would raise ResetNeeded
                break
        return np.array(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


def test_check_env_and_registration():
    check_env(QuadcopterNavigation(), skip_render_check=True)
    env = gym.make(ENV_ID, scenario=obstacle_scenario())
    assert env.unwrapped.scenario.name == "obstacle"
    check_env(env.unwrapped, skip_render_check=True)


def test_render_rgb_array():
    env = QuadcopterNavigation(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([1.0, 1.0]))
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.std() > 0


def _paper_kwargs(**over):
    sc = paper_scenario()
    kw = dict(
        name="t", domain_low=sc.domain_low, domain_high=sc.domain_high, action_low=sc.action_low,
        action_high=sc.action_high, dt=sc.dt, horizon=sc.horizon, start=sc.start, target=sc.target,
        regions=sc.regions, noise_mean=sc.noise_mean, noise_var=sc.noise_var,
    )  # fmt: skip
    kw.update(over)
    return kw


@pytest.mark.parametrize(
    "over,match",
    [
        ({"start": (5.0, 0.0)}, "outside the domain"),
        ({"start": (1.5, 0.5)}, "lies in mode 1"),
        ({"noise_var": ((0.1, 0.1), (0.0, 0.1))}, "noise_var\\[1\\] must be positive"),
        ({"action_low": (8.0, -5.5)}, "action_low"),
        ({"dt": -0.1}, "dt must be a positive"),
        ({"horizon": 0}, "horizon must be an integer"),
    ],
)
def test_scenario_validation_errors(over, match):
    with pytest.raises(ValueError, match=match):
        Scenario(**_paper_kwargs(**over))


def test_degenerate_and_self_intersecting_polygons_rejected():
    with pytest.raises(ValueError, match="degenerate"):
        ModeRegion(1, ((0, 0), (1, 1), (2, 2)))
    with pytest.raises(ValueError, match="self-intersecting"):
        ModeRegion(1, ((0, 0), (3, 0), (0, 1), (1, 1)))


def test_scenario_dict_round_trip():
    sc = paper_scenario()
    assert Scenario.from_dict(sc.to_dict()) == sc


def test_initial_dataset_properties(tmp_path):
    env = QuadcopterNavigation()
    d0 = collect_initial_dataset(env, num_trajectories=50, width=1.0, seed=0)
    sc = env.scenario
    assert 50 <= len(d0) <= 50 * 15
    assert np.all(sc.in_initial_region(d0.states))
    assert np.all(sc.modes_at(d0.states) == 0) and np.all(d0.modes == 0)
    np.testing.assert_allclose(d0.deltas, d0.next_states - d0.states)
    # the deterministic part of every transition is explained by the action (mode 0 noise)
    resid = d0.deltas - d0.actions * sc.dt - np.array(sc.noise_mean[0])
    assert np.all(np.abs(resid) < 6 * np.sqrt(sc.noise_var[0]))
    again = collect_initial_dataset(QuadcopterNavigation(), num_trajectories=50, seed=0)
    np.testing.assert_array_equal(again.states, d0.states)
    path = d0.save(tmp_path / "d0.npz")
    back = Transitions.load(path)
    np.testing.assert_array_equal(back.next_states, d0.next_states)
    both = d0 + back
    assert len(both) == 2 * len(d0) and both.modes.shape == (2 * len(d0),)


def test_transitions_validation():
    with pytest.raises(ValueError, match="same number of rows"):
        Transitions(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="2-D"):
        Transitions(np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="num_trajectories"):
        collect_initial_dataset(QuadcopterNavigation(), num_trajectories=0)
    with pytest.raises(TypeError, match="has no moderl_ocp Task"):
        collect_initial_dataset(gym.make("CartPole-v1"))


def test_initial_dataset_min_transitions_and_action_scale():
    env = QuadcopterNavigation()
    d0 = collect_initial_dataset(env, num_trajectories=5, seed=1, min_transitions=95)
    assert len(d0) >= 95
    sc = env.scenario
    assert np.all(np.abs(d0.actions) <= 0.5 * np.array(sc.action_high) + 1e-12)
    with pytest.raises(ValueError, match="action_scale must be in"):
        collect_initial_dataset(env, action_scale=0.0)


def test_tip_scenario_blocks_the_direct_path_with_a_sharp_tip():
    from moderl_ocp.envs import get_scenario, tip_scenario

    sc = tip_scenario()
    assert get_scenario("tip") == sc
    line = np.linspace(sc.start, sc.target, 200)
    assert sc.modes_at(line).any()  # the straight way crosses the turbulent wedge
    around = np.array([[1.0, y] for y in np.linspace(-2.5, 2.5, 50)])
    assert not sc.modes_at(around).any()  # a way round the tip stays in mode 0
    # the wedge's sharpest interior angle, from the scenario's own polygon: its tip
    (wedge,) = sc.regions
    v = np.array(wedge.vertices)
    angles = []
    for i in range(len(v)):
        a, b = v[i - 1] - v[i], v[(i + 1) % len(v)] - v[i]
        angles.append(np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))
    tip = v[int(np.argmin(angles))]
    assert min(angles) < 25  # sharp: far below the ~90° corners of the other scenarios
    assert sum(angles) == pytest.approx(180.0)  # a triangle: the angles are interior ones
    assert tip[0] > max(sc.start[0], sc.target[0])  # the tip lies right of the direct path
    assert sc.modes_at(tip[None, :] - [0.05, 0.0]).all()  # just inside the tip: turbulent
