"""The §5.1 warm start of the paper: unconstrained solves towards fake targets inside S0
(the initial region of half-width ``OCPProblem.initial_width`` around the start), the
first feasible one kept as the initial guess of the constrained solve."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # for types only: transcription.py imports this module
    from moderl_ocp.ocp.transcription import TrajectoryOptimizer


def warm_start_optimizer(opt: TrajectoryOptimizer) -> TrajectoryOptimizer:
    """The unconstrained (greedy) problem of ``opt`` with the warm-start tolerances, built
    once per optimizer (``opt`` itself when ``warm_start_tol`` is None)."""
    st = opt.settings
    if st.warm_start_tol is None:
        return opt
    if opt._warm is None:
        opt._warm = type(opt)(
            opt.model,
            opt.problem.with_(strategy="greedy", beta=0.0),
            st.with_(tol=st.warm_start_tol, max_iter=st.warm_start_max_iter, acceptable_iter=0),
        )
    return opt._warm


def fake_target_guess(
    opt: TrajectoryOptimizer,
    s0: np.ndarray,
    target: np.ndarray,
    level: np.ndarray,
    timings: list[float],
) -> tuple[np.ndarray, dict]:
    """(guess (T, Du), stats): solves towards s0 + f·clip(target − s0, ±width) for each
    fraction f of ``SolverSettings.fake_target_fraction`` until one is feasible under
    ``level``; the least infeasible is kept otherwise. Appends each solve's time to
    ``timings``."""
    width = opt.settings.initial_width
    if width is None:
        width = opt.problem.initial_width
    step = np.clip(target - s0, -width, width)
    zeros = opt._clip(np.zeros((opt.problem.horizon, opt.problem.action_dim)))
    best, best_viol = zeros, np.inf
    iterations = 0
    for frac in opt.settings.fake_target_fraction:
        fake = s0 + frac * step
        t0 = time.perf_counter()
        warm = warm_start_optimizer(opt)
        actions, wstats, _ = warm._run(s0, fake, 0.0, 0.0, zeros, deadline=opt._deadline)
        timings.append(time.perf_counter() - t0)
        iterations += int(wstats.get("iter_count", 0))
        actions = opt._clip(actions)
        ev = opt.evaluate(actions, s0, target)
        viol = opt._violation(ev, actions, level)
        if viol < best_viol:
            best, best_viol = actions, viol
        if viol <= opt.settings.feasibility_tol:
            break
    return best, {
        "fake_target_solves": len(timings),
        "fake_target_iterations": iterations,
        "fake_target_violation": best_viol,
    }
