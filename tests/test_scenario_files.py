"""Task/world split, N-D mode regions, scenario files (JSON/TOML round trip, schema, errors)
and the 4-state point mass environment."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from moderl_ocp.envs import (
    POINT_MASS_ID,
    SCENARIOS,
    BallRegion,
    BoxRegion,
    ModeRegion,
    PointMassNavigation,
    PredicateRegion,
    Scenario,
    ScenarioSpec,
    Task,
    World,
    load_scenario_file,
    paper_scenario,
    point_mass_task,
    point_mass_world,
    resolve_scenario,
    save_scenario_file,
)

SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "scenario_schema.json"


def _nd_spec() -> ScenarioSpec:
    """A 3-D quadcopter-type system with one region of each serialisable kind."""
    task = Task(
        name="cube", horizon=8, start=(0.0, 0.0, -2.0), target=(0.0, 0.0, 2.0),
        action_low=(-1.0,) * 3, action_high=(1.0,) * 3, domain_low=(-3.0,) * 3,
        domain_high=(3.0,) * 3, Q=(1.0, 1.0, 2.0), state_names=("x", "y", "z"), plot_axes=(0, 2),
    )  # fmt: skip
    world = World(
        dt=0.1,
        regions=(
            BoxRegion(1, (-1.0, -1.0, -0.5), (1.0, 1.0, 0.5)),
            BallRegion(2, (2.0, 2.0), 0.5, axes=(0, 1)),
            ModeRegion(1, ((-3, 2), (-2, 2), (-2, 3)), axes=(1, 2)),
        ),
        noise_mean=((0.0,) * 3, (0.1, 0.0, 0.0), (0.0, -0.1, 0.0)),
        noise_var=((1e-4,) * 3, (0.01,) * 3, (0.02,) * 3),
    )
    return ScenarioSpec("quadcopter", task, world)


def test_scenario_is_a_task_plus_a_world():
    for factory in SCENARIOS.values():
        sc = factory()
        assert Scenario.from_parts(sc.task, sc.world) == sc
        assert sc.task.start == sc.start and sc.world.regions == sc.regions
        pts = np.random.default_rng(0).uniform(-3, 3, size=(500, 2))
        np.testing.assert_array_equal(sc.world.modes_at(pts), sc.modes_at(pts))
    # the JSON form of the shipped scenarios is unchanged (snapshots written before read it)
    d = paper_scenario().to_dict()
    assert set(d["regions"][0]) == {"mode", "vertices"}
    assert Scenario.from_dict(d) == paper_scenario()


def test_regions_in_n_d_against_closed_forms():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, size=(4000, 4))
    box = BoxRegion(1, (-1.0, 0.0), (1.0, 2.0), axes=(1, 3))
    expect = (np.abs(pts[:, 1]) <= 1) & (pts[:, 3] >= 0) & (pts[:, 3] <= 2)
    np.testing.assert_array_equal(box.contains(pts), expect)
    ball = BallRegion(1, (0.5, -0.5, 0.0, 1.0), 1.5)
    expect = ((pts - [0.5, -0.5, 0.0, 1.0]) ** 2).sum(1) <= 2.25
    np.testing.assert_array_equal(ball.contains(pts), expect)
    tri = ModeRegion(1, ((0, 0), (2, 0), (0, 2)), axes=(2, 0))  # u = s2, v = s0
    u, v = pts[:, 2], pts[:, 0]
    np.testing.assert_array_equal(tri.contains(pts), (u > 0) & (v > 0) & (u + v < 2))
    pred = PredicateRegion(2, lambda s: s[:, 0] * s[:, 1] > 1.0, name="hyperbola")
    world = World(0.1, (box, pred), ((0.0,) * 4,) * 3, ((1.0,) * 4,) * 3)
    modes = world.modes_at(pts)
    np.testing.assert_array_equal(modes == 2, pts[:, 0] * pts[:, 1] > 1.0)  # later wins
    np.testing.assert_array_equal(modes == 1, box.contains(pts) & ~(pts[:, 0] * pts[:, 1] > 1))
    with pytest.raises(TypeError, match="cannot be written to JSON"):
        world.to_dict()


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_scenario_file_round_trip(tmp_path, suffix):
    import jsonschema

    schema = json.loads(SCHEMA.read_text())
    specs = [resolve_scenario(n) for n in ("paper", "tip", "point_mass")] + [_nd_spec()]
    for spec in specs:
        path = save_scenario_file(spec, tmp_path / f"{spec.name}{suffix}")
        back = load_scenario_file(path)
        assert back == spec
        raw = json.loads(path.read_text()) if suffix == ".json" else tomllib.loads(path.read_text())
        jsonschema.validate(raw, schema)
        assert resolve_scenario(str(path)) == spec
        pts = np.random.default_rng(2).uniform(-3, 3, size=(300, spec.task.state_dim))
        np.testing.assert_array_equal(back.world.modes_at(pts), spec.world.modes_at(pts))


def _write(tmp_path, data: dict, name="bad.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["task"].update(start=[0.0, 0.0]), r"Task.target must have 2 entries|start"),
        (lambda d: d["task"].update(horizon=2.5), r"Task.horizon must be an integer >= 1; got 2.5"),
        (lambda d: d["task"].update(colour="red"), r"task has unknown fields \['colour'\]"),
        (lambda d: d.update(system="rocket"), r"system must be one of .*quadcopter.*got 'rocket'"),
        (lambda d: d["world"]["regions"][0].update(type="cone"),
         r"World.regions\[0\].type must be one of \['polygon', 'box', 'ball'\]; got 'cone'"),
        (lambda d: d["world"]["noise_var"][1].__setitem__(0, -1.0),
         r"World.noise_var\[1\] must be positive"),
        (lambda d: d["world"]["regions"][0].update(radius=0),
         r"BallRegion.radius must be a finite number > 0; got 0"),
        (lambda d: d["task"].update(start=[0.0, 0.0, 0.0, 0.0]),
         r"start .* lies in mode 1, not the operable/desired mode 0"),
    ],
)  # fmt: skip
def test_scenario_file_errors_name_the_field(tmp_path, edit, match):
    data = resolve_scenario("point_mass").to_dict()
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ValueError, match=match) as err:
        load_scenario_file(path)
    assert str(path) in str(err.value)


def test_cli_rejects_a_bad_scenario_file_before_any_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('system = "quadcopter"\n[task]\nname = "x"\n')
    done = subprocess.run(
        [sys.executable, "-m", "moderl_ocp.cli", "run", "--scenario", str(bad), "--out",
         str(tmp_path / "run")], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    assert "missing the top-level tables ['world']" in done.stderr
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"one of \['obstacle', 'paper', 'point_mass', 'tip'\]"):
        resolve_scenario("moon")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_scenario(str(tmp_path / "missing.toml"))


def test_point_mass_env_dynamics_and_noise_per_mode():
    env = gym.make(POINT_MASS_ID)
    assert isinstance(env.unwrapped, PointMassNavigation)
    check_env(env.unwrapped, skip_render_check=True)
    world, dt = point_mass_world(), point_mass_world().dt
    base = env.unwrapped
    a = np.array([0.5, -1.0])
    for state, k in (((2.0, -2.0, 0.3, 0.1), 0), ((0.1, 0.2, 0.3, 0.1), 1)):
        assert world.mode_at(np.array(state)) == k
        res = []
        base.reset(seed=k)
        for _ in range(4000):
            base.reset(options={"state": state})
            nxt, *_ = base.step(a)
            s = np.array(state)
            mean = np.concatenate([s[:2] + s[2:] * dt, s[2:] + a * dt])
            res.append(nxt - mean)
        res = np.array(res)
        var = np.array(world.noise_var[k])
        # sample mean within 5 standard errors, sample variance within 10 %
        assert np.all(np.abs(res.mean(0) - world.noise_mean[k]) < 5 * np.sqrt(var / len(res)))
        np.testing.assert_allclose(res.var(0), var, rtol=0.1)
    with pytest.raises(ValueError, match="4 states and 2 actions"):
        PointMassNavigation(task=paper_scenario().task)
    assert point_mass_task().state_names == ("x", "y", "vx", "vy")
