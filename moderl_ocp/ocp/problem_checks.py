"""The checks of an :class:`~moderl_ocp.ocp.problem.OCPProblem`, run when it is made: every
field normalised (tuples of floats, ints) or refused with an error that names it, its value
and what is accepted."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from moderl_ocp.checks import MAX_HORIZON, finite_number, finite_vector, in_box, is_number
from moderl_ocp.words import MODE_PROBABILITY_VARIANTS, RISKS, STRATEGIES


def _vector(name: str, value: Any, size: int | None = None) -> tuple[float, ...]:
    return tuple(float(v) for v in finite_vector(f"OCPProblem.{name}", value, size))


#: Largest magnitude of a weight-matrix entry: beyond it, T·eᵀQe overflows float64 for
#: states of ordinary size and the objective scaling degenerates.
MAX_WEIGHT = 1e12


def _matrix(name: str, value: Any, size: int, definite: bool) -> tuple[tuple[float, ...], ...]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(
            f"OCPProblem.{name} must be a scalar, a diagonal of {size} or ({size},{size}); "
            f"got shape {arr.shape}"
        )
    if not np.isfinite(arr).all() or not np.allclose(arr, arr.T):
        raise ValueError(f"OCPProblem.{name} must be finite and symmetric; got {arr.tolist()}")
    if np.abs(arr).max() > MAX_WEIGHT:
        raise ValueError(
            f"OCPProblem.{name} entries must be at most {MAX_WEIGHT:g} in magnitude (larger "
            f"weights overflow the cost); got {np.abs(arr).max():g}"
        )
    eig = np.linalg.eigvalsh(arr).min()
    if (definite and eig <= 0) or eig < -1e-12:
        kind = "positive definite" if definite else "positive semi-definite"
        raise ValueError(f"OCPProblem.{name} must be {kind}; got {arr.tolist()}")
    return tuple(tuple(float(v) for v in row) for row in arr)


def check_horizon(horizon: int) -> None:
    """ValueError when the horizon exceeds :data:`moderl_ocp.checks.MAX_HORIZON`."""
    if horizon > MAX_HORIZON:
        raise ValueError(
            f"OCPProblem.horizon must be <= {MAX_HORIZON}; got {horizon}: the NLP's memory and "
            "derivative cost grow with T (single shooting as T², T = 1000 ran out of memory); "
            "the paper uses 15"
        )


def validate_delta(delta: Any) -> float:
    """δ as a float, or a ValueError unless 0 < δ < 1."""
    try:
        d = float(delta)
    except (TypeError, ValueError) as err:
        raise TypeError(f"delta must be a number in (0, 1); got {delta!r}") from err
    if not (0.0 < d < 1.0):
        raise ValueError(f"delta must lie in the open interval (0, 1); got {delta!r}")
    return d


def validate_beta(beta: Any) -> float:
    """β as a float, or a ValueError unless β ≥ 0 and finite."""
    try:
        b = float(beta)
    except (TypeError, ValueError) as err:
        raise TypeError(f"beta must be a number >= 0; got {beta!r}") from err
    if not (math.isfinite(b) and b >= 0.0):
        raise ValueError(f"beta must be a finite number >= 0; got {beta!r}")
    return b


def check_problem(p: Any) -> None:
    """Normalise and check every field of the OCPProblem ``p`` (frozen: set in place)."""
    _check_vectors_and_weights(p)
    _check_scalars_and_words(p)
    _check_domain_and_margins(p)


def _check_vectors_and_weights(p: Any) -> None:
    set_ = object.__setattr__
    set_(p, "start", _vector("start", p.start))
    ds = len(p.start)
    set_(p, "target", _vector("target", p.target, ds))
    set_(p, "action_low", _vector("action_low", p.action_low))
    du = len(p.action_low)
    set_(p, "action_high", _vector("action_high", p.action_high, du))
    lo, hi = np.array(p.action_low), np.array(p.action_high)
    if np.any(lo > hi):
        raise ValueError(
            f"OCPProblem.action_low {p.action_low} must be <= action_high "
            f"{p.action_high} element-wise"
        )
    if (
        not is_number(p.horizon)
        or not math.isfinite(p.horizon)
        or int(p.horizon) != p.horizon
        or p.horizon < 1
    ):
        raise ValueError(f"OCPProblem.horizon must be an integer >= 1; got {p.horizon!r}")
    check_horizon(p.horizon)
    set_(p, "horizon", int(p.horizon))
    set_(p, "Q", _matrix("Q", 1.0 if p.Q is None else p.Q, ds, definite=False))
    set_(p, "R", _matrix("R", 1.0 if p.R is None else p.R, du, definite=True))
    set_(p, "H", _matrix("H", 100.0 if p.H is None else p.H, ds, definite=False))


def _check_scalars_and_words(p: Any) -> None:
    set_ = object.__setattr__
    validate_delta(p.delta)
    if p.terminal_delta is not None:
        set_(p, "terminal_delta", validate_delta(p.terminal_delta))
    validate_beta(p.beta)
    set_(p, "delta", float(p.delta))
    set_(p, "beta", float(p.beta))
    if p.strategy not in STRATEGIES:
        raise ValueError(f"OCPProblem.strategy must be one of {STRATEGIES}; got {p.strategy!r}")
    if p.risk not in RISKS:
        raise ValueError(f"OCPProblem.risk must be one of {RISKS}; got {p.risk!r}")
    if p.mode_probability not in MODE_PROBABILITY_VARIANTS:
        raise ValueError(
            f"OCPProblem.mode_probability must be one of {MODE_PROBABILITY_VARIANTS}; "
            f"got {p.mode_probability!r}"
        )
    if (
        not is_number(p.desired_mode)
        or not math.isfinite(p.desired_mode)
        or int(p.desired_mode) != p.desired_mode
        or p.desired_mode < 0
    ):
        raise ValueError(f"OCPProblem.desired_mode must be an integer >= 0; got {p.desired_mode!r}")
    set_(p, "desired_mode", int(p.desired_mode))


def _check_domain_and_margins(p: Any) -> None:
    set_ = object.__setattr__
    ds = len(p.start)
    if (p.state_low is None) != (p.state_high is None):
        raise ValueError("OCPProblem.state_low and state_high must be given together or not at all")
    if p.state_low is not None:
        set_(p, "state_low", _vector("state_low", p.state_low, ds))
        set_(p, "state_high", _vector("state_high", p.state_high, ds))
        if np.any(np.array(p.state_low) >= np.array(p.state_high)):
            raise ValueError(
                f"OCPProblem.state_low {p.state_low} must be < state_high {p.state_high}"
            )
    if p.state_low is not None:  # a start or target outside the domain is a mistake
        in_box("OCPProblem.start", p.start, p.state_low, p.state_high)
        in_box("OCPProblem.target", p.target, p.state_low, p.state_high)
    finite_number("OCPProblem.initial_width", p.initial_width, low=0, low_open=True)
    set_(p, "initial_width", float(p.initial_width))
    e0 = np.array(p.start) - np.array(p.target)
    with np.errstate(over="ignore", invalid="ignore"):
        cost0 = p.horizon * float(e0 @ np.array(p.Q) @ e0) + float(e0 @ np.array(p.H) @ e0)
    if not math.isfinite(cost0):
        raise ValueError(
            "OCPProblem: the cost of standing still, T·eᵀQe + eᵀHe with e = start − target, "
            f"overflows float64 (start {list(p.start)}, target {list(p.target)}); "
            "rescale the states or the weights"
        )
    for name in ("state_margin", "state_backoff", "mode_margin"):
        value = getattr(p, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TypeError(f"OCPProblem.{name} must be a number >= 0; got {value!r}")
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"OCPProblem.{name} must be a finite number >= 0; got {value!r}")
        set_(p, name, float(value))
    if p.mode_margin > 0 and p.mode_probability != "integrated":
        raise ValueError(
            f"OCPProblem.mode_margin={p.mode_margin} needs mode_probability='integrated' "
            f"(the 'paper' variant ignores the state distribution); got {p.mode_probability!r}"
        )
    if p.state_low is not None:
        width = np.array(p.state_high) - np.array(p.state_low)
        if np.any(2 * p.state_margin >= width):
            raise ValueError(
                f"OCPProblem.state_margin {p.state_margin} leaves no room between "
                f"state_low {p.state_low} and state_high {p.state_high}; it must be "
                f"< {float(width.min()) / 2}"
            )
