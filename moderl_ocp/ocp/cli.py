"""``moderl-ocp solve``: solve one trajectory problem on an exported model and print it."""

from __future__ import annotations

import sys
from typing import Any

from moderl_ocp.ocp.model import load_model
from moderl_ocp.ocp.problem import STRATEGIES, OCPProblem
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.transcription import TrajectoryOptimizer


def run_solve(
    model: str,
    start: Any,
    target: Any,
    delta: float,
    beta: float,
    strategy: str,
    as_json: bool,
    **extra: Any,
) -> int:
    """Solve one problem and print the result (JSON record with ``as_json``).

    Args:
        model: an exported model directory (e.g. ``models/paper_d0``).
        start: (2,) start state, or None for the model's scenario start.
        target: (2,) target state, or None for the scenario target.
        delta: constraint level δ ∈ (0, 1).
        beta: exploration weight β ≥ 0.
        strategy: one of :data:`~moderl_ocp.ocp.problem.STRATEGIES`.
        as_json: print the JSON record (actions, means, mode_probs, status, iterations,
            solve_time_s, max_violation) instead of a summary.
        **extra: ``horizon`` (None → the scenario's), ``risk``, ``mode_probability``,
            and ``solver`` (a :class:`SolverSettings`).

    Returns:
        0 when the solver succeeded and the constraint holds, 1 otherwise.

    Raises:
        ValueError: bad arguments (the CLI turns them into exit code 2).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}; got {strategy!r}")
    fns = load_model(model, mode_probability=extra.get("mode_probability") or "paper")
    scenario = fns.scenario
    if scenario is None:
        from moderl_ocp.envs import paper_scenario

        scenario = paper_scenario()
    overrides: dict[str, Any] = {"strategy": strategy, "delta": delta, "beta": beta}
    if start is not None:
        overrides["start"] = start
    if target is not None:
        overrides["target"] = target
    for key in ("horizon", "risk", "mode_probability"):
        if extra.get(key) is not None:
            overrides[key] = extra[key]
    problem = OCPProblem.from_task(scenario, desired_mode=fns.desired_mode, **overrides)
    settings = extra.get("solver") or SolverSettings()
    result = TrajectoryOptimizer(fns, problem, settings).solve()
    out = result.to_json() if as_json else result.summary()
    sys.stdout.write(out + "\n")
    return 0 if (result.success and result.feasible) else 1
