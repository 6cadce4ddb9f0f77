"""Run directories: which directories may become one, a lock per run, verified reads
(the layout is :mod:`moderl_ocp.runfiles`'s, the writes :mod:`moderl_ocp.agent.rundir_write`'s).

* :func:`claim_new_run_dir` refuses a file, and a non-empty directory that is not a run
  directory (no ``settings.json`` of ours), before anything is written; a run start that
  fails removes the directory it created.
* :class:`RunLock` is an ``fcntl.flock`` on ``DIR/.lock``: a second process on the same
  run gets "run DIR is in use by pid N". The kernel drops the lock when its process
  exits, so the lock file of a dead process is simply taken over.
* ``read_*`` verify every file of a run directory as they read it (JSON syntax, npz
  integrity and keys: :mod:`moderl_ocp.runfiles`; here the checkpoint's ``state.json``
  fields and types) and name the file and what is wrong in a ``ValueError``; :func:`verified_checkpoint` refuses a run whose
  checkpoint is incomplete instead of silently restarting it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from moderl_ocp.runfiles import (  # the layout and the verified reads, re-exported
    CHECKPOINT,
    D0_FILE,
    D0_RNG_FILE,
    DATA_FILE,
    LOCK_FILE,
    METRICS_FILE,
    MODEL_DIR,
    SETTINGS_FILE,
    STATE_FILE,
    TASK_FILE,
    DamagedRunError,
    load_verified,
    read_json,
    read_metrics,
    read_metrics_file,
    read_npz,
    read_snapshot,
    read_transitions,
)

#: Files a complete checkpoint holds (``optimizer.npz`` is optional: older runs lack it).
CHECKPOINT_FILES = (STATE_FILE, DATA_FILE, f"{MODEL_DIR}/config.json", f"{MODEL_DIR}/params.npz")


log = logging.getLogger(__name__)

__all__ = [
    "CHECKPOINT",
    "D0_FILE",
    "D0_RNG_FILE",
    "DATA_FILE",
    "LOCK_FILE",
    "METRICS_FILE",
    "MODEL_DIR",
    "SETTINGS_FILE",
    "STATE_FILE",
    "TASK_FILE",
    "DamagedRunError",
    "RunInUseError",
    "RunLock",
    "checkpoint_dir",
    "read_json",
    "read_metrics",
    "read_metrics_file",
    "read_npz",
    "read_snapshot",
    "read_transitions",
]


class RunInUseError(ValueError):
    """Another live process holds the run directory's lock."""


# ----------------------------------------------------------------------------- lock
class RunLock:
    """An exclusive, non-blocking ``flock`` on ``run_dir/.lock``, held until :meth:`release`
    (or until the process exits).

    Raises:
        RunInUseError: another process (or another open lock here) holds it.
    """

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self._fd: int | None = None
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise RunInUseError(
                f"run {self.run_dir} is in use by pid {_lock_owner(self.path)}; wait for it to "
                "finish (or stop it) before starting or resuming this run"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    @property
    def held(self) -> bool:
        """Whether this object still holds the lock."""
        return self._fd is not None

    def release(self) -> None:
        """Drop the lock (idempotent)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __del__(self) -> None:
        self.release()


def default_run_dir(settings: Any) -> Path:
    """``runs/<scenario>-<strategy>-d<δ>-s<seed>[-mpc]`` (a scenario file by its stem)."""
    mpc = "-mpc" if settings.plan.use_mpc else ""
    name = Path(settings.run.scenario).stem
    return (
        Path("runs")
        / f"{name}-{settings.run.strategy}-d{settings.schedule.delta:g}-s{settings.run.seed}{mpc}"
    )


def _lock_owner(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        return "?"
    return text if text.isdigit() else "?"


# ------------------------------------------------------------------- directories
def is_run_dir(path: Path) -> bool:
    """True when ``path`` holds a ``settings.json`` written by a run (a JSON object whose
    keys are those of a settings.json of some version)."""
    from moderl_ocp.agent.settings import settings_keys

    settings = Path(path) / SETTINGS_FILE
    if not settings.is_file():
        return False
    try:
        data = json.loads(settings.read_text())
    except (OSError, ValueError):
        return True  # ours but damaged: resume reports it; never overwrite it
    return isinstance(data, dict) and bool(data) and set(data) <= settings_keys()


@contextlib.contextmanager
def claim_new_run_dir(run_dir: str | os.PathLike) -> Iterator[RunLock]:
    """Create (or reuse) ``run_dir`` for a new run and lock it; on an error in the block,
    remove the directory again if this call created it.

    Raises:
        ValueError: ``run_dir`` is a file, or a non-empty directory that is not a run
            directory (nothing is written into it).
        RunInUseError: another process holds the run.
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"--out {run_dir} is a file, not a directory; choose a directory path")
    if run_dir.is_dir() and any(run_dir.iterdir()) and not is_run_dir(run_dir):
        raise ValueError(
            f"--out {run_dir} is a non-empty directory that is not a run directory (no "
            f"{SETTINGS_FILE} written by moderl-ocp run); refusing to write into it: choose a "
            "new or empty directory"
        )
    created: list[Path] = []
    p = run_dir
    while not p.exists():
        created.append(p)
        p = p.parent
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"--out {run_dir}: cannot create the directory ({err.strerror})") from None
    try:
        lock = RunLock(run_dir)
    except BaseException:
        _remove_created(created)
        raise
    try:
        yield lock
    except BaseException:
        lock.release()
        _remove_created(created)
        raise


def _remove_created(created: list[Path]) -> None:
    for d in created:  # innermost first; only directories this call made
        shutil.rmtree(d, ignore_errors=True)


def lock_existing_run(run_dir: str | os.PathLike) -> RunLock:
    """Lock an existing run directory for ``--resume``.

    Raises:
        FileNotFoundError: no such directory, or no ``settings.json`` in it.
        ValueError: ``run_dir`` is a file.
        RunInUseError: another process holds the run.
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"--resume {run_dir} is a file, not a run directory")
    if not (run_dir / SETTINGS_FILE).is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no {SETTINGS_FILE})")
    return RunLock(run_dir)


#: AgentSettings fields read only when the model is built (episode 0): a checkpoint's
#: model keeps the values it was built with.
MODEL_FIELDS = (
    "num_experts", "num_inducing_experts", "num_inducing_gating", "gating_lengthscale",
    "gating_prior_mean", "gating_variance",
)  # fmt: skip


def completed_episodes(checkpoint: Path) -> int:
    """The episodes a checkpoint has completed (its ``state.json``, checked first)."""
    path = checkpoint / STATE_FILE
    return check_state(read_json(path), path)["completed_episodes"]


def check_resume(saved: Any, settings: Any, checkpoint: Path | None) -> None:
    """Before a resume changes anything: ValueError when it asks for fewer episodes in total
    than the checkpoint has completed; a warning when it changes a field that only builds
    the model while a checkpoint's model exists (the resumed run continues with that
    model, built with the saved value; a resume before the first checkpoint uses the new
    one)."""
    if checkpoint is None:
        return
    completed = completed_episodes(checkpoint)  # a damaged state.json is refused first
    if settings.run.episodes < completed:
        raise ValueError(
            f"--episodes {settings.run.episodes} is fewer than the {completed} episodes the run "
            f"has completed; give a total of at least {completed} (a run is not shortened)"
        )
    was, now = saved.flat(), settings.flat()
    changed = [f for f in MODEL_FIELDS if was[f] != now[f]]
    if not changed:
        return
    new = ", ".join(f"{f}={now[f]!r}" for f in changed)
    old = ", ".join(f"{f}={was[f]!r}" for f in changed)
    log.warning(
        "resuming with %s: the checkpoint's model was built with %s and is kept, so the "
        "change takes effect in a new run only", new, old,
    )  # fmt: skip


def load_model(directory: str | os.PathLike):
    """The dynamics model of a checkpoint, with its files verified (config.json parsed
    first; params.npz is checked against its SHA-256 by :func:`moderl_ocp.dynamics.load`)."""
    from moderl_ocp.dynamics import load

    directory = Path(directory)
    read_json(directory / "config.json")
    return load_verified(directory, load)


#: The fields of a checkpoint's state.json and the JSON types each must have.
_STATE_FIELDS: dict[str, tuple[type, ...]] = {
    "completed_episodes": (int,),
    "metrics": (list,),
    "last_actions": (list, type(None)),
    "env_rng": (dict,),
    "consecutive_solved": (int,),
    "desired_mode": (int,),
}

#: Fields added later (safe exploration): a checkpoint written before them has none.
_OPTIONAL_STATE_FIELDS: dict[str, tuple[type, ...]] = {
    "risk_log_offset": (float, int),
    "agent_succeeded": (bool,),
    "first_success": (int, type(None)),
    "agent_success_episode": (int, type(None)),
    "agent_success_actions": (list, type(None)),
    "marks": (list,),
}


def check_state(raw: dict, path: str | os.PathLike) -> dict:
    """Verify a checkpoint's ``state.json`` content: exactly the known fields, each of
    its type, counts ≥ 0 and one metrics entry per completed episode."""
    expected = set(_STATE_FIELDS)
    known = expected | set(_OPTIONAL_STATE_FIELDS)
    missing, unknown = sorted(expected - set(raw)), sorted(set(raw) - known)
    if missing or unknown:
        raise DamagedRunError(
            f"{path} is damaged: missing fields {missing}, unknown fields {unknown}; "
            f"expected {sorted(expected)}"
        )
    for name, kinds in _STATE_FIELDS.items():
        value = raw[name]
        if isinstance(value, bool) or not isinstance(value, kinds):
            raise DamagedRunError(
                f"{path}: field {name!r} must be {' or '.join(k.__name__ for k in kinds)}; "
                f"got {value!r:.60}"
            )
    for name, kinds in _OPTIONAL_STATE_FIELDS.items():
        if name not in raw:
            continue
        value = raw[name]
        wrong_bool = isinstance(value, bool) and bool not in kinds
        if wrong_bool or not isinstance(value, kinds):
            raise DamagedRunError(
                f"{path}: field {name!r} must be {' or '.join(k.__name__ for k in kinds)}; "
                f"got {value!r:.60}"
            )
    for name in ("completed_episodes", "consecutive_solved", "desired_mode"):
        if raw[name] < 0:
            raise DamagedRunError(f"{path}: field {name!r} must be >= 0; got {raw[name]}")
    if len(raw["metrics"]) != raw["completed_episodes"]:
        raise DamagedRunError(
            f"{path}: field 'metrics' has {len(raw['metrics'])} entries but "
            f"'completed_episodes' is {raw['completed_episodes']}"
        )
    if not all(isinstance(m, dict) for m in raw["metrics"]):
        raise DamagedRunError(f"{path}: field 'metrics' must be a list of objects")
    return raw


def checkpoint_dir(run_dir: str | os.PathLike) -> Path | None:
    """The newest checkpoint with a state.json (also after a kill between the two renames
    of a checkpoint swap), without verifying it; None if there is none."""
    run_dir = Path(run_dir)
    for name in (CHECKPOINT, f".{CHECKPOINT}.old"):
        d = run_dir / name
        if (d / STATE_FILE).exists():
            return d
    return None


def verified_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The newest complete checkpoint of a run (None before episode 0 completed), after
    checking that it is complete.

    Raises:
        DamagedRunError: the run has progressed (a checkpoint directory, or completed
            episodes in ``metrics.jsonl``) but its checkpoint is incomplete; resuming from
            D0 would silently rerun every episode.
    """
    run_dir = Path(run_dir)
    main, old = run_dir / CHECKPOINT, run_dir / f".{CHECKPOINT}.old"
    for d in (main, old):
        if (d / STATE_FILE).exists():
            if d == old and main.exists():
                break  # checkpoint/ exists but lacks state.json: damaged, reported below
            absent = [f for f in CHECKPOINT_FILES if not (d / f).is_file()]
            if absent:
                raise DamagedRunError(
                    f"run {run_dir} has an incomplete checkpoint: {', '.join(absent)} missing "
                    f"in {d}; refusing to resume (restore the files or start a new run)"
                )
            return d
    evidence = []
    if main.exists():
        evidence.append(f"{main}/ exists")
    metrics = run_dir / METRICS_FILE
    if metrics.is_file() and metrics.read_text().strip():
        evidence.append(f"{metrics} records completed episodes")
    if evidence:
        raise DamagedRunError(
            f"run {run_dir} has an incomplete checkpoint: {main / STATE_FILE} is missing "
            f"while {' and '.join(evidence)}; refusing to restart from D0 (that would rerun "
            "every episode): restore the checkpoint or start a new run"
        )
    return None
