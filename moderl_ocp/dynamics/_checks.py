"""Argument checks shared by the dynamics modules (no TensorFlow work happens here)."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_matrix(name: str, value: Any, width: int | None = None) -> np.ndarray:
    """``value`` as a finite float64 (N, width) array, else a ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a numeric array; got {type(value).__name__}") from err
    if arr.ndim != 2:
        expected = f"(N, {width})" if width is not None else "(N, D)"
        raise ValueError(f"{name} must be a 2-D array of shape {expected}; got shape {arr.shape}")
    if width is not None and arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}); got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.size(arr) - np.isfinite(arr).sum())
        raise ValueError(f"{name} must be finite; it contains {bad} NaN/inf entries")
    return arr


def positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int ≥ ``minimum``, else a TypeError/ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def positive_float(name: str, value: Any) -> float:
    """``value`` as a finite float > 0, else a TypeError/ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a positive number; got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    return float(value)
