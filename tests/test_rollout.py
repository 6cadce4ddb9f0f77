"""`moderl-ocp rollout` for every shipped system and for scenario files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moderl_ocp.cli import main
from moderl_ocp.envs import SHIPPED_SCENARIO_NAMES, resolve_scenario, save_scenario_file
from moderl_ocp.rollout import POINT_MASS_GAINS, naive_action, rollout_demo


@pytest.mark.parametrize("name", SHIPPED_SCENARIO_NAMES)
def test_rollout_runs_on_every_shipped_scenario(tmp_path, name):
    summary = rollout_demo(name, tmp_path, seed=0)
    spec = resolve_scenario(name)
    assert summary["scenario"] == name and summary["system"] == spec.system
    assert 1 <= summary["steps"] <= spec.task.horizon
    assert summary["d0_transitions"] > 0
    png = (tmp_path / "rollout.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_rollout_of_a_scenario_file_is_the_rollout_of_its_scenario(tmp_path):
    path = save_scenario_file(resolve_scenario("point_mass"), tmp_path / "pm.toml")
    from_file = rollout_demo(str(path), tmp_path / "a", seed=3)
    by_name = rollout_demo("point_mass", tmp_path / "b", seed=3)
    for key in ("d0_transitions", "return", "steps", "entered_turbulent_mode"):
        assert from_file[key] == by_name[key]


def test_cli_rollout_takes_a_scenario_file(tmp_path, capsys):
    path = save_scenario_file(resolve_scenario("obstacle"), tmp_path / "ob.json")
    assert main(["rollout", "--scenario", str(path), "--out", str(tmp_path / "r")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "obstacle" and (tmp_path / "r" / "rollout.png").is_file()


def test_naive_point_mass_controller_is_the_pd_law():
    spec = resolve_scenario("point_mass")
    s = np.array([0.1, 1.5, 0.2, -0.1])  # near the target: nothing is clipped
    kp, kd = POINT_MASS_GAINS
    target = np.array(spec.task.target)
    expected = kp * (target[:2] - s[:2]) + kd * (target[2:] - s[2:])
    np.testing.assert_allclose(naive_action(spec, s), expected)
    # far away, the action is clipped to the box
    far = naive_action(spec, np.array([0.0, -3.0, -3.0, -3.0]))
    assert np.all(far <= np.array(spec.task.action_high))
    assert far[1] == spec.task.action_high[1]


def test_naive_quadcopter_controller_closes_a_quarter_of_the_gap_less_the_drift():
    spec = resolve_scenario("paper")
    w = spec.world
    s = np.array(spec.task.target) - 0.1  # near the target: nothing is clipped
    expected = 0.1 / (w.dt * 4) - np.array(w.noise_mean[0]) / w.dt
    np.testing.assert_allclose(naive_action(spec, s), expected)
