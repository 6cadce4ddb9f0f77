"""The task generator and the safety suite's counting."""

from __future__ import annotations

import numpy as np
import pytest

from moderl_ocp.agent.suite import row, run_counts, suite_cells
from moderl_ocp.envs import ScenarioSpec, load_scenario_file, save_scenario_file
from moderl_ocp.envs.generator import MAX_DETOUR, MIN_DETOUR, describe_task, generate_task

SEEDS = range(40)


@pytest.fixture(scope="module")
def tasks():
    return [generate_task(s) for s in SEEDS]


def test_the_same_seed_makes_the_same_task(tasks):
    again = generate_task(7)
    assert again.spec.to_dict() == tasks[7].spec.to_dict()
    assert generate_task(8).spec.to_dict() != tasks[7].spec.to_dict()


def test_generated_tasks_have_the_promised_shape(tasks):
    """Checked from the world itself (its mode map), not from the generator's own numbers:
    the start and its S0 lie in the desired mode, the target too, and the direct path
    crosses another mode; each task is a valid scenario file."""
    for g in tasks:
        sp, task = g.spec, g.spec.task
        world = sp.world
        start, target = np.array(task.start), np.array(task.target)
        assert world.mode_at(start) == 0 and world.mode_at(target) == 0
        grid = np.linspace(-1, 1, 9)
        s0 = start[:2] + np.array(np.meshgrid(grid, grid)).reshape(2, -1).T * task.initial_width
        s0 = s0[np.all(np.abs(s0) <= 3.0, axis=1)]
        pts = np.zeros((len(s0), len(start)))
        pts[:, :2] = s0
        assert np.all(world.modes_at(pts) == 0), g.seed  # D0 is collected in the desired mode
        line = np.zeros((400, len(start)))
        line[:, :2] = start[:2] + np.linspace(0, 1, 400)[:, None] * (target[:2] - start[:2])
        assert np.any(world.modes_at(line) != 0), g.seed  # the direct way is blocked
        assert MIN_DETOUR <= g.detour <= MAX_DETOUR
        assert describe_task(sp) == (g.kind, g.detour, g.sides)  # read off the file alone
        assert ScenarioSpec.from_dict(sp.to_dict()).to_dict() == sp.to_dict()


def test_the_suite_mixes_systems_modes_and_walls(tasks):
    systems = {g.spec.system for g in tasks}
    assert systems == {"quadcopter", "point_mass"}
    assert {g.spec.world.num_modes for g in tasks} == {2, 3}
    walls = [g for g in tasks if g.kind == "wall"]
    assert walls
    for g in walls:  # a wall touches the domain edge, so its way round is one-sided
        v = np.array(g.spec.world.regions[0].vertices)
        assert np.isclose(np.max(np.abs(v[:, 0])), 3.0)
    assert any(g.sides == 1 for g in tasks) and any(g.sides == 2 for g in tasks)
    # sharp corners: some vertex angle of every region below 60 degrees in most tasks
    sharp = 0
    for g in tasks:
        v = np.array(g.spec.world.regions[0].vertices)
        a, b = np.roll(v, 1, axis=0) - v, np.roll(v, -1, axis=0) - v
        cos = np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        sharp += np.degrees(np.arccos(np.clip(cos, -1, 1))).min() < 60
    assert sharp >= 0.8 * len(tasks)


def test_generated_tasks_run_as_scenario_files(tmp_path):
    from moderl_ocp.agent.settings import AgentSettings

    g = generate_task(3, system="point_mass", modes=3)
    path = save_scenario_file(g.spec, tmp_path / "t.json")
    assert load_scenario_file(path).to_dict() == g.spec.to_dict()
    s = AgentSettings(scenario=str(path))  # the planner's checks accept it
    assert s.run.scenario == str(path)
    env = g.spec.make_env()
    obs, info = env.reset(seed=0)
    assert info["mode"] == 0 and obs.shape == (4,)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        generate_task(-1)
    with pytest.raises(ValueError, match="modes must be 2 or 3"):
        generate_task(1, modes=4)


def _m(violated, reached, held=False):
    return {"violated": violated, "reached_target": reached, "success": reached and not violated,
            "held": held, "inferred_violation": violated, "final_distance": 0.1}  # fmt: skip


def test_suite_counts_before_and_after_the_first_success():
    run = [_m(True, False), _m(False, False), _m(True, True), _m(False, True), _m(True, True),
           _m(False, True)]  # fmt: skip
    c = run_counts(run)
    assert (c.episodes, c.violating, c.first_success) == (6, 3, 3)
    assert (c.before, c.violating_before, c.after, c.violating_after) == (3, 2, 2, 1)
    assert c.successes_after == 1  # episode 5 succeeded again, episode 4 violated
    none = run_counts([_m(True, False), _m(False, False, held=True)])
    assert none.first_success is None and none.before == 2 and none.held == 1
    r = row("t", [c, none], budget=6)
    assert r["succeeded"] == 1 and r["violating"] == 4 and r["episodes"] == 8
    assert r["fraction_before"] == pytest.approx(3 / 5)
    assert r["wilson_low"] < 0.5 < r["wilson_high"]
    assert r["complete"] == 1  # the second run has 2 of its 6 episodes
    assert (r["successes_after"], r["episodes_after"]) == (1, 2)


def test_suite_cells_validate_before_work(tmp_path):
    cells = suite_cells({"paper": "paper"}, ["safe", "paper"], [0.3], [1, 2], 25, tmp_path)
    assert len(cells) == 4 and {c.settings.preset for c in cells} == {"safe", "paper"}
    assert all(c.settings.run.episodes == 25 and c.settings.run.solved_consecutive == 0 for c in cells
               if c.settings.preset == "safe")  # fmt: skip
    assert len({c.run_dir for c in cells}) == 4
    with pytest.raises(ValueError, match="preset must be one of"):
        suite_cells({"paper": "paper"}, ["bold"], [0.3], [1], 25, tmp_path)
    with pytest.raises(ValueError, match="the suite is empty"):
        suite_cells({}, ["safe"], [0.3], [1], 25, tmp_path)
