"""The run directory's format has one home: the writers of ``agent/rundir_write.py`` put each
file where the layout of ``moderl_ocp.runfiles`` says, under the names a run has always had,
and the verified reads read them back."""

from __future__ import annotations

import json

import numpy as np

from moderl_ocp import runfiles
from moderl_ocp.agent import rundir_write as write
from moderl_ocp.envs import Transitions, paper_scenario, point_mass_task


def test_the_writers_keep_the_run_directory_names_and_the_reads_read_them(tmp_path):
    run = tmp_path / "run"
    rng = np.random.default_rng(0)
    d0 = Transitions(rng.normal(size=(5, 2)), rng.normal(size=(5, 2)), rng.normal(size=(5, 2)))
    write.write_settings(run, {"strategy": "moderl", "delta": np.float64(0.3)})
    write.write_task(run, point_mass_task().to_dict())
    write.write_d0(run, d0, {"state": {"key": np.arange(2)}})
    write.write_episode(run, 7, actions=np.ones((3, 2)), states=np.zeros((4, 2)))
    metrics = [{"episode": 0, "return": -1.0}, {"episode": 1, "return": -0.5}]
    write.write_metrics(run, metrics)
    names = sorted(p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file())
    assert names == [
        "d0.npz", "d0_rng.json", "episodes/ep_007.npz", "metrics.jsonl", "settings.json",
        "task.json",
    ]  # fmt: skip
    assert runfiles.read_json(run / "settings.json") == {"strategy": "moderl", "delta": 0.3}
    assert runfiles.saved_task(run) == point_mass_task()
    np.testing.assert_array_equal(runfiles.read_transitions(run / "d0.npz").states, d0.states)
    assert json.loads((run / "d0_rng.json").read_text()) == {"state": {"key": [0, 1]}}
    ep = runfiles.read_npz(runfiles.episode_file(run, 7), required=("actions", "states"))
    np.testing.assert_array_equal(ep["actions"], np.ones((3, 2)))
    assert runfiles.read_metrics(run) == metrics
    write.write_metrics(run, metrics[:1])  # rewritten whole, not appended
    assert runfiles.read_metrics(run) == metrics[:1]


def test_a_snapshot_and_a_scenario_are_written_where_the_reads_look(tmp_path):
    from moderl_ocp.envs import ScenarioSpec
    from moderl_ocp.testing.models import synthetic_snapshot

    run = tmp_path / "run"
    snap = synthetic_snapshot(num_inducing=5, num_gating_inducing=6)
    write.write_snapshot(run, 2, snap)
    assert runfiles.snapshot_dir(run, 2) == run / "snapshots" / "ep_002"
    back = runfiles.read_snapshot(run / "snapshots" / "ep_002")
    np.testing.assert_array_equal(back.gating.Z, snap.gating.Z)
    spec = ScenarioSpec.from_scenario(paper_scenario())
    write.write_scenario(run, spec.to_dict())
    assert (run / "scenario.json").is_file() and runfiles.saved_spec(run) == spec
