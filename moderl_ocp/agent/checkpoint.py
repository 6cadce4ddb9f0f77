"""Crash-safe files of a run: atomic JSON/npz writes and checkpoint-directory swaps."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from moderl_ocp.atomic import atomic_write_text


def atomic_write_json(path: Path, data: Any) -> None:
    """JSON version of :func:`atomic_write_text`."""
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
