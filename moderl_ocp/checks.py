"""Argument checks shared by settings, the CLI and the solver (no heavy imports).

Every check raises a ``TypeError`` (wrong kind of value) or ``ValueError`` (right kind,
wrong value) with a one-line message that names the argument, the value and what is
accepted. The size limits below are where the cost of a setting stops being reasonable
on a workstation; each message says why.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: Largest trajectory horizon T. The NLP's memory and derivative cost grow with T (single
#: shooting as T²); T = 1000 ran out of memory after 74 s. The paper uses T = 15.
MAX_HORIZON = 200
#: Largest number of inducing points per GP (experts and gating). Training costs O(M³) per
#: epoch and every planning step O(M²); the paper uses 50 and 90.
MAX_INDUCING = 1000
#: Largest exploration weight β (past it the objective overflows: β = 1e308 ended in
#: Invalid_Number_Detected; the paper uses 10).
MAX_BETA = 1e6
#: Largest number of random D0 trajectories (the paper: 50).
MAX_INITIAL_TRAJECTORIES = 10_000
#: Seeds must fit numpy's and TensorFlow's seed types after the per-episode offsets.
MAX_SEED = 2**31 - 1


def is_number(value: Any) -> bool:
    """True for a real number (int, float or numpy scalar), False for bools and the rest."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def finite_number(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite float within the given bounds, else an error naming ``name``."""
    accepted = _interval(low, high, low_open, high_open)
    if not is_number(value):
        raise TypeError(f"{name} must be a finite number{accepted}; got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number{accepted}; got {value!r}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be a finite number{accepted}; got {value!r}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be a finite number{accepted}; got {value!r}")
    return v


def integer(
    name: str, value: Any, *, low: int | None = None, high: int | None = None, why: str = ""
) -> int:
    """``value`` as an int in [low, high], else an error naming ``name`` (and ``why``)."""
    accepted = _interval(low, high, False, False)
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an integer{accepted}; got {value!r}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        reason = f" ({why})" if why else ""
        raise ValueError(f"{name} must be an integer{accepted}{reason}; got {value!r}")
    return v


def choice(name: str, value: Any, accepted: tuple[str, ...]) -> str:
    """``value`` if it is one of ``accepted`` strings, else an error naming ``name``."""
    if not isinstance(value, str) or value not in accepted:
        raise ValueError(f"{name} must be one of {list(accepted)}; got {value!r}")
    return value


def finite_vector(
    name: str, value: Any, size: int | None = None, *, nonempty: bool = False
) -> np.ndarray:
    """``value`` as a finite float64 vector (of ``size`` entries; not empty if
    ``nonempty``), else a TypeError (not numbers) or ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a vector of numbers; got {_short(value)}") from err
    if size is not None and arr.size != size:
        raise ValueError(f"{name} must have {size} entries; got {arr.size}: {_short(value)}")
    if nonempty and arr.size == 0:
        raise ValueError(f"{name} must not be empty; got {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite; got {_short(value)}")
    return arr


def symmetric_psd(
    name: str,
    value: Any,
    size: int,
    *,
    tol: float = 1e-9,
    definite: bool = False,
    diagonal_ok: bool = False,
    scalar_ok: bool = False,
    max_abs: float | None = None,
) -> np.ndarray:
    """``value`` as a symmetric positive semi-definite (``definite``: positive definite)
    float64 (size, size) array, symmetrised; a diagonal (``diagonal_ok``) or a scalar times
    I (``scalar_ok``) is expanded first. Symmetry is checked to ``tol`` relative to the
    largest entry, and the smallest eigenvalue must be ≥ −tol · max(1, largest eigenvalue).
    ``max_abs`` bounds the entries' magnitude. Errors name ``name``."""
    forms = [f"a ({size}, {size}) matrix"]
    if diagonal_ok:
        forms.append(f"a diagonal of {size} entries")
    if scalar_ok:
        forms.append("a scalar")
    forms = ", ".join(forms[:-1]) + " or " + forms[-1] if len(forms) > 1 else forms[0]
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be {forms}; got {_short(value)}") from err
    if scalar_ok and arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif diagonal_ok and arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (size, size):
        if diagonal_ok or scalar_ok:
            raise ValueError(f"{name} must be {forms}; got shape {arr.shape}")
        raise ValueError(f"{name} must have shape ({size}, {size}); got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite; got {_short(arr.tolist())}")
    scale = max(1.0, float(np.abs(arr).max(initial=0.0)))
    if np.abs(arr - arr.T).max(initial=0.0) > tol * scale:
        raise ValueError(f"{name} must be symmetric; got {_short(arr.tolist())}")
    if max_abs is not None and np.abs(arr).max(initial=0.0) > max_abs:
        raise ValueError(
            f"{name} entries must be at most {max_abs:g} in magnitude (larger weights overflow "
            f"the cost); got {np.abs(arr).max():g}"
        )
    arr = 0.5 * (arr + arr.T)
    eig = np.linalg.eigvalsh(arr) if size else np.zeros(1)
    if definite and eig.min() <= 0:
        raise ValueError(f"{name} must be positive definite; smallest eigenvalue {eig.min():.3g}")
    if eig.min() < -tol * max(1.0, eig.max()):
        raise ValueError(
            f"{name} must be positive semi-definite; smallest eigenvalue {eig.min():.3g}"
        )
    return arr


def state_indices(name: str, axes: Any, dim: int | None = None) -> tuple[int, ...] | None:
    """``axes`` as a tuple of distinct state indices ≥ 0 (and < ``dim`` when given), or
    None for None (all coordinates); ValueError naming ``name``, the value and what is
    accepted."""
    if axes is None:
        return None
    try:
        out = tuple(int(a) for a in axes)
        ok = all(int(a) == a and not isinstance(a, bool) for a in axes)
    except (TypeError, ValueError):
        ok = False
    if dim is not None:
        ok = ok and all(a < dim for a in out)
    if not ok or any(a < 0 for a in out) or len(set(out)) != len(out) or not out:
        where = ">= 0" if dim is None else f"in 0..{dim - 1}"
        raise ValueError(
            f"{name} must be distinct state indices {where} (or None: all); got {axes!r}"
        )
    return out


def in_box(name: str, point: Any, low: Any, high: Any) -> None:
    """ValueError unless ``low ≤ point ≤ high`` element-wise (the closed box)."""
    p, lo, hi = (np.asarray(v, dtype=np.float64) for v in (point, low, high))
    if np.any(p < lo) or np.any(p > hi):
        raise ValueError(
            f"{name} {p.tolist()} lies outside the domain [{lo.tolist()}, {hi.tolist()}]; "
            "it must lie inside the state bounds"
        )


def existing_path(
    what: str, path: Any, *, kind: str = "dir", error: type[Exception] = FileNotFoundError
) -> Path:
    """``path`` as a Path if it is an existing directory (``kind="dir"``), file
    (``"file"``) or either (``"any"``), else ``error``: "<what> '<path>' does not exist"."""
    p = Path(path)
    ok = {"dir": p.is_dir, "file": p.is_file, "any": p.exists}[kind]()
    if not ok:
        raise error(f"{what} {str(path)!r} does not exist")
    return p


def as_value_error(check: Any, *args: Any, **kwargs: Any) -> Any:
    """``check(*args, **kwargs)`` with its TypeError raised as a ValueError (same message),
    for callers that report every bad value as a ValueError."""
    try:
        return check(*args, **kwargs)
    except TypeError as err:
        raise ValueError(str(err)) from None


def _fmt(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is None and high is None:
        return ""
    if low is not None and high is not None:
        lb, rb = "(" if low_open else "[", ")" if high_open else "]"
        return f" in {lb}{_fmt(low)}, {_fmt(high)}{rb}"
    if low is not None:
        return f" {'>' if low_open else '>='} {_fmt(low)}"
    return f" {'<' if high_open else '<='} {_fmt(high)}"


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
