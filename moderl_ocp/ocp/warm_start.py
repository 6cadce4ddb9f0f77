"""The §5.1 warm start of the paper: unconstrained solves towards fake targets inside S0
(the initial region of half-width ``OCPProblem.initial_width`` around the start), the
first feasible one kept as the initial guess of the constrained solve.

Functions of what they are handed (:class:`GuessContext`): the problem, the settings and
three callables of the optimizer; they never see the optimizer itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from moderl_ocp.ocp.problem import OCPProblem
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.solver_settings import SolverSettings

__all__ = ["GuessContext", "fake_target_guess", "initial_guess_for"]


@dataclass(frozen=True)
class GuessContext:
    """What the warm start needs of one optimizer.

    Attributes:
        problem: the problem (horizon, action box, S0, whether it is constrained).
        settings: the solver settings (``initial_width``, ``fake_target_fraction``,
            ``feasibility_tol``).
        clip: actions (T, Du) → actions clipped into the action box.
        violation: ``(actions, s0, target, level) -> float``, the plan's constraint
            violation under the per-step levels (T,).
        greedy_solve: ``(s0, fake_target, guess) -> (actions, stats)``, one solve of the
            unconstrained (greedy, β = 0) problem towards ``fake_target``.
    """

    problem: OCPProblem
    settings: SolverSettings
    clip: Callable[[np.ndarray], np.ndarray]
    violation: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], float]
    greedy_solve: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, dict]]


def fake_target_guess(
    ctx: GuessContext,
    s0: np.ndarray,
    target: np.ndarray,
    level: np.ndarray,
    timings: list[float],
) -> tuple[np.ndarray, dict]:
    """(guess (T, Du), stats): solves towards s0 + f·clip(target − s0, ±width) for each
    fraction f of ``SolverSettings.fake_target_fraction`` until one is feasible under
    ``level``; the least infeasible is kept otherwise. Appends each solve's time to
    ``timings``."""
    prob, st = ctx.problem, ctx.settings
    width = st.initial_width if st.initial_width is not None else prob.initial_width
    step = np.clip(target - s0, -width, width)
    zeros = ctx.clip(np.zeros((prob.horizon, prob.action_dim)))
    best, best_viol = zeros, np.inf
    iterations = 0
    for frac in st.fake_target_fraction:
        t0 = time.perf_counter()
        actions, wstats = ctx.greedy_solve(s0, s0 + frac * step, zeros)
        timings.append(time.perf_counter() - t0)
        iterations += int(wstats.get("iter_count", 0))
        actions = ctx.clip(actions)
        viol = ctx.violation(actions, s0, target, level)
        if viol < best_viol:
            best, best_viol = actions, viol
        if viol <= st.feasibility_tol:
            break
    return best, {
        "fake_target_solves": len(timings),
        "fake_target_iterations": iterations,
        "fake_target_violation": best_viol,
    }


def initial_guess_for(
    ctx: GuessContext,
    s0: np.ndarray,
    tg: np.ndarray,
    level: np.ndarray,
    initial_guess: Any,
    lam_g: Any,
    previous: tuple[OCPResult, Any] | None,
    repair_guess: bool,
    timings: list[float],
) -> tuple[np.ndarray, str, Any, dict]:
    """(guess (T, Du), where it came from, the multipliers to start from, warm-start
    stats): the given guess, else the ``previous`` solution (its result and multipliers),
    else the §5.1 warm start (or zeros without a constraint); a guess that violates the
    constraint is repaired by the §5.1 warm start when ``repair_guess``."""
    prob = ctx.problem
    T, du = prob.horizon, prob.action_dim
    source = "given"
    if initial_guess is None and previous is not None:
        initial_guess, source = previous[0], "previous"
        if lam_g is None:
            lam_g = previous[1]
    if isinstance(initial_guess, OCPResult):
        initial_guess = initial_guess.actions
    guess = None
    if initial_guess is not None:
        guess = np.asarray(initial_guess, dtype=np.float64)
        if guess.shape != (T, du) or not np.isfinite(guess).all():
            raise ValueError(
                f"initial_guess must be finite actions of shape ({T}, {du}); got {guess.shape}"
            )
        guess = ctx.clip(guess)
    extra: dict[str, Any] = {}
    if guess is None:
        if prob.constrained:
            guess, extra = fake_target_guess(ctx, s0, tg, level, timings)
            source, lam_g = "fake_target", None
        else:
            guess, source = ctx.clip(np.zeros((T, du))), "zeros"
    elif prob.constrained and repair_guess:
        if ctx.violation(guess, s0, tg, level) > ctx.settings.feasibility_tol:
            guess, extra = fake_target_guess(ctx, s0, tg, level, timings)
            source, lam_g = f"fake_target (infeasible {source} guess)", None
    return guess, source, lam_g, extra
