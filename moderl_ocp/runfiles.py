"""Verified reads of a run directory's files (JSON, npz, metrics.jsonl, transitions, model
snapshots): each file is checked as it is read (JSON syntax, npz integrity and keys) and a
damaged one raises a :class:`DamagedRunError` that names it and says what is wrong.

The agent (:mod:`moderl_ocp.agent.rundir`) writes these files; the figures
(:mod:`moderl_ocp.plotting`) read them through this module without importing the agent.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

METRICS_FILE = "metrics.jsonl"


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
#: the resolved scenario (system, task, world) of a run from a name or a file
SCENARIO_FILE = "scenario.json"
#: the task of a run on a user env
TASK_FILE = "task.json"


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
