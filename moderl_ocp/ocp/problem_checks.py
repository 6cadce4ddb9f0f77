"""The checks of an :class:`~moderl_ocp.ocp.problem.OCPProblem`, run when it is made: every
field normalised (tuples of floats, ints) or refused with an error that names it, its value
and what is accepted."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from moderl_ocp.checks import (
    MAX_BETA,
    MAX_HORIZON,
    finite_number,
    finite_vector,
    in_box,
    is_number,
    symmetric_psd,
)
from moderl_ocp.words import MODE_PROBABILITY_VARIANTS, RISKS, STRATEGIES


def _vector(name: str, value: Any, size: int | None = None) -> tuple[float, ...]:
    return tuple(float(v) for v in finite_vector(f"OCPProblem.{name}", value, size))


#: Largest magnitude of a weight-matrix entry: beyond it, T·eᵀQe overflows float64 for
#: states of ordinary size and the objective scaling degenerates.
MAX_WEIGHT = 1e12


def _matrix(name: str, value: Any, size: int, definite: bool) -> tuple[tuple[float, ...], ...]:
    arr = symmetric_psd(
        f"OCPProblem.{name}", value, size, tol=1e-8, definite=definite, diagonal_ok=True,
        scalar_ok=True, max_abs=MAX_WEIGHT,
    )  # fmt: skip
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
    """β as a float, or a ValueError unless 0 ≤ β ≤ ``MAX_BETA``."""
    try:
        b = float(beta)
    except (TypeError, ValueError) as err:
        raise TypeError(f"beta must be a number in [0, {MAX_BETA:g}]; got {beta!r}") from err
    if not (math.isfinite(b) and 0.0 <= b <= MAX_BETA):
        raise ValueError(f"beta must be a finite number in [0, {MAX_BETA:g}]; got {beta!r}")
    return b


def _integer_field(p: Any, name: str, low: int) -> None:
    """Set ``p.name`` to its value as an int, or a ValueError unless it is a whole number ≥ low."""
    value = getattr(p, name)
    if not is_number(value) or not math.isfinite(value) or int(value) != value or value < low:
        raise ValueError(f"OCPProblem.{name} must be an integer >= {low}; got {value!r}")
    object.__setattr__(p, name, int(value))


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
    _integer_field(p, "horizon", low=1)
    check_horizon(p.horizon)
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
    for name, words in (
        ("strategy", STRATEGIES),
        ("risk", RISKS),
        ("mode_probability", MODE_PROBABILITY_VARIANTS),
    ):
        if getattr(p, name) not in words:
            raise ValueError(f"OCPProblem.{name} must be one of {words}; got {getattr(p, name)!r}")
    _integer_field(p, "desired_mode", low=0)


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
