"""The run directory's format: its layout (every file name, here and nowhere else) and the
verified reads of its files (JSON, npz, metrics.jsonl, transitions, model snapshots): each
file is checked as it is read (JSON syntax, npz integrity and keys) and a damaged one raises
a :class:`DamagedRunError` that names it and says what is wrong.

The agent writes these files through :mod:`moderl_ocp.agent.rundir_write` and locks and
checks a run through :mod:`moderl_ocp.agent.rundir`; the figures (:mod:`moderl_ocp.plotting`)
read them through this module without importing the agent.

Run directory layout::

    settings.json        the AgentSettings of the run
    scenario.json        the run's system, task and world (a shipped name or a scenario
                         file, resolved); or task.json, the task of a user env
    d0.npz, d0_rng.json  D0 and the env's RNG state after collecting it (a run killed
                         before its first checkpoint starts over from them)
    metrics.jsonl        one JSON object per completed episode
    checkpoint/          state.json (episode counter, schedules, RNG states, last plan,
                         metrics), data.npz (D_{0:i}), model/ (dynamics parameters),
                         optimizer.npz (Adam's state); swapped in atomically after every
                         episode
    episodes/ep_000.npz  the plan (actions, predicted means/covariances, mode probabilities)
                         and the executed trajectory (states, true modes)
    snapshots/ep_000/    the exported model used to plan that episode (numpy, no TF)
    figures/             PNG and PDF figures (``moderl-ocp plot DIR``)
    .lock                the lock of the process that runs it
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

# ------------------------------------------------------------------ the layout
SETTINGS_FILE = "settings.json"
#: the resolved scenario (system, task, world) of a run from a name or a file
SCENARIO_FILE = "scenario.json"
#: the task of a run on a user env
TASK_FILE = "task.json"
D0_FILE = "d0.npz"
D0_RNG_FILE = "d0_rng.json"
METRICS_FILE = "metrics.jsonl"
LOCK_FILE = ".lock"
CHECKPOINT = "checkpoint"
#: inside a checkpoint: the loop state, D_{0:i}, the model's directory and Adam's state
STATE_FILE = "state.json"
DATA_FILE = "data.npz"
MODEL_DIR = "model"
OPTIMIZER_FILE = "optimizer.npz"
EPISODES_DIR = "episodes"
SNAPSHOTS_DIR = "snapshots"
FIGURES_DIR = "figures"


def episode_file(run_dir: str | os.PathLike, episode: int) -> Path:
    """``episodes/ep_<episode>.npz``: the plan and the executed trajectory of an episode."""
    return Path(run_dir) / EPISODES_DIR / f"ep_{episode:03d}.npz"


def snapshot_dir(run_dir: str | os.PathLike, episode: int) -> Path:
    """``snapshots/ep_<episode>/``: the exported model an episode was planned with."""
    return Path(run_dir) / SNAPSHOTS_DIR / f"ep_{episode:03d}"


class DamagedRunError(ValueError):
    """A file of a run directory is missing, truncated or malformed."""


def read_json(path: str | os.PathLike, kind: type = dict) -> Any:
    """The JSON content of ``path`` (an object by default), or a DamagedRunError naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} is missing") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DamagedRunError(f"{path} cannot be read: {err}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise DamagedRunError(
            f"{path} is damaged (truncated or not JSON: {err.msg}, line {err.lineno} "
            f"column {err.colno})"
        ) from None
    if not isinstance(data, kind):
        raise DamagedRunError(
            f"{path} must hold a JSON {'object' if kind is dict else kind.__name__}; "
            f"got {type(data).__name__}"
        )
    return data


def setting(settings: dict, group: str, name: str, default: Any = None) -> Any:
    """Field ``name`` of ``group`` in a run's ``settings.json`` of any version: nested
    (version 3, ``settings[group][name]``) or flat (versions 1 and 2, ``settings[name]``)."""
    nested = settings.get(group)
    if isinstance(nested, dict):
        return nested.get(name, default)
    return settings.get(name, default)


def read_npz(path: str | os.PathLike, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file (read in full, so a truncated file is detected), or a
    DamagedRunError naming the file and what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.array(data[k]) for k in data.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as err:
        raise DamagedRunError(
            f"{path} is damaged (truncated or not an .npz file: {type(err).__name__}: {err})"
        ) from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise DamagedRunError(f"{path} lacks the arrays {missing}; it holds {sorted(arrays)}")
    return arrays


def read_metrics_file(path: str | os.PathLike) -> list[dict]:
    """The lines of a ``metrics.jsonl`` (one object per line), each verified."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            item = json.loads(line)
        except json.JSONDecodeError as err:
            raise DamagedRunError(f"{path} line {i} is damaged ({err.msg})") from None
        if not isinstance(item, dict):
            raise DamagedRunError(f"{path} line {i} must be a JSON object")
        out.append(item)
    return out


def read_transitions(path: str | os.PathLike):
    """A :class:`~moderl_ocp.envs.Transitions` file, verified (see :func:`read_npz`)."""
    from moderl_ocp.envs import Transitions

    arrays = read_npz(path, required=("states", "actions", "next_states"))
    try:
        return Transitions(
            arrays["states"], arrays["actions"], arrays["next_states"], arrays.get("modes")
        )
    except (TypeError, ValueError) as err:
        raise DamagedRunError(f"{path} does not hold valid transitions: {err}") from None


def read_snapshot(directory: str | os.PathLike):
    """A run's per-episode model snapshot (:func:`moderl_ocp.export.load_snapshot`), with a
    damaged file reported as a DamagedRunError naming the directory."""
    from moderl_ocp.export import load_snapshot

    directory = Path(directory)
    read_json(directory / "snapshot.json")
    read_npz(directory / "snapshot.npz")
    return load_verified(directory, load_snapshot)


def load_verified(directory: str | os.PathLike, loader: Any) -> Any:
    """``loader(directory)``, with what a damaged file raises (ValueError, KeyError,
    TypeError, BadZipFile, OSError) reported as a DamagedRunError naming the directory;
    a missing file stays a FileNotFoundError."""
    try:
        return loader(Path(directory))
    except FileNotFoundError:
        raise
    except (ValueError, KeyError, TypeError, zipfile.BadZipFile, OSError) as err:
        raise DamagedRunError(f"{directory}: {err}") from None


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
    """The metrics of a run directory (one dict per completed episode)."""
    return read_metrics_file(Path(run_dir) / METRICS_FILE)


# ------------------------------------------------------------ the run's system
#: ``AgentSettings.run.scenario`` of a run whose env and task were passed in Python
CUSTOM_SCENARIO = "custom"


def saved_spec(run_dir: str | os.PathLike):
    """The run's ``scenario.json`` as a ScenarioSpec, or None (a user env, or an older run)."""
    from moderl_ocp.envs import ScenarioSpec

    path = Path(run_dir) / SCENARIO_FILE
    if not path.exists():
        return None
    try:
        return ScenarioSpec.from_dict(read_json(path), where=str(path))
    except ValueError as err:
        raise DamagedRunError(str(err)) from None


def saved_task(run_dir: str | os.PathLike):
    """The run's ``task.json`` (a user env's Task), or None."""
    from moderl_ocp.envs import Task

    path = Path(run_dir) / TASK_FILE
    if not path.exists():
        return None
    try:
        return Task.from_dict(read_json(path))
    except (TypeError, ValueError) as err:
        raise DamagedRunError(f"{path}: {err}") from None


def run_task(run_dir: str | os.PathLike, scenario: str) -> tuple[Any, Any]:
    """(task, spec) of a run directory, for figures: scenario.json, task.json, or the
    shipped name of an older run. The task is the quadcopter Scenario when it is one; spec
    is None for a user env."""
    from moderl_ocp.envs import resolve_scenario

    spec = saved_spec(run_dir)
    if spec is None and scenario != CUSTOM_SCENARIO:
        spec = resolve_scenario(scenario)
    if spec is not None:
        return (spec.scenario if spec.system == "quadcopter" else spec.task), spec
    task = saved_task(run_dir)
    if task is None:
        raise FileNotFoundError(f"{run_dir} has neither {SCENARIO_FILE} nor {TASK_FILE}")
    return task, None
