"""Every write of a run directory (its layout is :mod:`moderl_ocp.runfiles`'s): crash-safe
JSON and npz writes (a temporary file, then a rename) and the checkpoint's directory swap,
so that a reader (a resume, the figures) sees an old or a new file, never half of one.

No other agent module writes a file of a run directory or names one.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from moderl_ocp.atomic import atomic_write_text
from moderl_ocp.runfiles import (
    CHECKPOINT,
    D0_FILE,
    D0_RNG_FILE,
    DATA_FILE,
    METRICS_FILE,
    MODEL_DIR,
    OPTIMIZER_FILE,
    SCENARIO_FILE,
    SETTINGS_FILE,
    STATE_FILE,
    TASK_FILE,
    episode_file,
    snapshot_dir,
)


# ------------------------------------------------------------------ primitives
def atomic_write_json(path: Path, data: Any) -> None:
    """JSON version of :func:`~moderl_ocp.atomic.atomic_write_text` (numpy values as plain
    Python ones)."""
    atomic_write_text(path, json.dumps(data, indent=2, default=_json_default))


def atomic_write_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez`` to a temporary file, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def replace_directory(tmp_dir: Path, final_dir: Path) -> None:
    """Swap a fully written ``tmp_dir`` into place of ``final_dir``."""
    final_dir = Path(final_dir)
    old = final_dir.with_name(f".{final_dir.name}.old")
    if final_dir.exists():
        if old.exists():  # a stale copy: final_dir is complete
            shutil.rmtree(old)
        os.replace(final_dir, old)
    # if only ``old`` exists (an earlier swap was cut between its renames), it stays the
    # newest complete copy until the new one is in place
    os.replace(tmp_dir, final_dir)
    if old.exists():
        shutil.rmtree(old)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.floating | np.integer):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def to_jsonable(obj: Any) -> Any:
    """Round-trip through JSON so numpy scalars/arrays become plain Python."""
    return json.loads(json.dumps(obj, default=_json_default))


# ------------------------------------------------------------- the run's files
def write_settings(run_dir: Path, settings: dict) -> None:
    """``settings.json``: the run's settings (``AgentSettings.to_dict()``)."""
    atomic_write_json(Path(run_dir) / SETTINGS_FILE, settings)


def write_scenario(run_dir: Path, spec: dict) -> None:
    """``scenario.json``: the run's resolved scenario (``ScenarioSpec.to_dict()``)."""
    atomic_write_json(Path(run_dir) / SCENARIO_FILE, spec)


def write_task(run_dir: Path, task: dict) -> None:
    """``task.json``: the task of a run on a user env (``Task.to_dict()``)."""
    atomic_write_json(Path(run_dir) / TASK_FILE, task)


def write_d0(run_dir: Path, d0: Any, env_rng: dict) -> None:
    """``d0.npz`` (the initial transitions) and ``d0_rng.json`` (the env's RNG state after
    collecting them)."""
    d0.save(Path(run_dir) / D0_FILE)
    atomic_write_json(Path(run_dir) / D0_RNG_FILE, to_jsonable(env_rng))


def write_episode(run_dir: Path, episode: int, **arrays: np.ndarray) -> None:
    """``episodes/ep_<episode>.npz``: the plan and the executed trajectory."""
    atomic_write_npz(episode_file(run_dir, episode), **arrays)


def write_snapshot(run_dir: Path, episode: int, snap: Any) -> None:
    """``snapshots/ep_<episode>/``: the model snapshot the episode planned with."""
    from moderl_ocp.export import save_snapshot

    save_snapshot(snap, snapshot_dir(run_dir, episode))


def write_checkpoint(run_dir: Path, data: Any, model: Any, state: dict) -> None:
    """The run's checkpoint (data, model, Adam state, loop state), swapped in at once."""
    from moderl_ocp.dynamics import optimizer_state, save

    run_dir = Path(run_dir)
    tmp = run_dir / f".{CHECKPOINT}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    data.save(tmp / DATA_FILE)
    save(model, tmp / MODEL_DIR)
    np.savez(tmp / OPTIMIZER_FILE, **optimizer_state(model))
    atomic_write_json(tmp / STATE_FILE, state)
    replace_directory(tmp, run_dir / CHECKPOINT)


def write_metrics(run_dir: Path, metrics: list[dict]) -> None:
    """``metrics.jsonl``: one JSON object per completed episode, written atomically."""
    atomic_write_text(Path(run_dir) / METRICS_FILE, "".join(json.dumps(m) + "\n" for m in metrics))
