"""The symbolic pieces every transcription of an :class:`~moderl_ocp.ocp.problem.OCPProblem`
shares: the stage and terminal costs, the mode probabilities and the entropy of a rolled-out
trajectory, the numeric evaluator of an action sequence, the constraint rows after the
action box, and the objective scaling."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.problem import OCPProblem
from moderl_ocp.ocp.solver_settings import SolverSettings


def diagonals(covs: ca.MX, ds: int, T: int) -> ca.MX:
    """(Ds, T) diagonals of T horizontally stacked (Ds, Ds) covariances."""
    return ca.vertcat(*[covs[i, i : ds * T : ds] for i in range(ds)])


@dataclass(frozen=True)
class NLPParts:
    """What a transcription builds its NLP from.

    Attributes:
        trajectory: ``(s0, target, A, means_next, covs_next, margin) -> (means, covs, cost,
            entropy, probs)`` on symbols: the means (Ds, T+1) and covariances (Ds, Ds(T+1))
            from s_0, the cost, the strategy's entropy, and Pr(α_t = k*) for t = 1..T (1, T)
            under the state distributions widened by the mode margin.
        rollout: the model's step accumulated over T (``Function.mapaccum``).
        evaluate: ``(s0, target, actions (Du, T), margin) -> (means, covs, probs (1, T+1),
            cost, entropy)``, numeric.
        start_probability: ``(s0, margin) -> Pr(α_0 = k*)``.
    """

    trajectory: Callable[..., tuple]
    rollout: ca.Function
    evaluate: ca.Function
    start_probability: ca.Function


@dataclass(frozen=True)
class NLPHandles:
    """The handles of one NLP a transcription poses its objective and constraints on (the
    optimizer owns the ``Opti``; the transcription gets these, nothing else).

    Attributes:
        problem: the problem.
        model: the model's functions (with the problem's probability and propagation).
        parts: the shared symbolic pieces (:func:`build_parts`).
        objective_scale: the factor the objective is multiplied by.
        actions: the decision variable of the actions (Du, T).
        start, target: the parameters s_0 and the target (Ds,).
        beta: the parameter β.
        level: the parameter of the per-step bounds 1 − δ_t (1, T).
        budget: the parameter of the summed-risk bound (``risk="episode"``).
        margin: the parameter of the mode margin r.
    """

    problem: OCPProblem
    model: ModelFunctions
    parts: NLPParts
    objective_scale: float
    actions: ca.MX
    start: ca.MX
    target: ca.MX
    beta: ca.MX
    level: ca.MX
    budget: ca.MX
    margin: ca.MX


def build_parts(problem: OCPProblem, model: ModelFunctions) -> NLPParts:
    """The shared symbolic pieces of ``problem`` under ``model``."""
    T, ds, du = problem.horizon, problem.state_dim, problem.action_dim
    Q, R, H = problem.Q_matrix, problem.R_matrix, problem.H_matrix
    mu, target = ca.MX.sym("mean", ds), ca.MX.sym("target", ds)
    cov, act = ca.MX.sym("cov", ds, ds), ca.MX.sym("action", du)
    e = mu - target
    stage = ca.Function(
        "stage_cost",
        [mu, cov, act, target],
        [ca.bilin(Q, e, e) + ca.trace(ca.mtimes(Q, cov)) + ca.bilin(R, act, act)],
    )
    terminal = ca.Function(
        "terminal_cost", [mu, cov, target], [ca.bilin(H, e, e) + ca.trace(ca.mtimes(H, cov))]
    )
    roll = model.step.mapaccum("rollout", T, 2, {})
    stage_map = stage.map(T)
    prob_map = model.mode_probability.map(T)
    kind = problem.entropy_kind
    entropy_fn = model.entropy_function(kind, T + 1) if kind is not None else None
    eye_T = ca.DM(np.tile(np.eye(ds), (1, T)))

    def trajectory(
        s0: ca.MX, tgt: ca.MX, A: ca.MX, means_next: ca.MX, covs_next: ca.MX, margin: ca.MX
    ) -> tuple:
        means = ca.horzcat(s0, means_next)  # (ds, T+1)
        covs = ca.horzcat(ca.MX.zeros(ds, ds), covs_next)  # (ds, ds (T+1))
        cost = ca.sum2(stage_map(means[:, :T], covs[:, : ds * T], A, tgt)) + terminal(
            means[:, T], covs[:, ds * T :], tgt
        )
        # the mode margin r widens the state distribution the probability integrates over
        probs = prob_map(means_next, covs_next + margin**2 * eye_T)  # (1, T)
        ent = entropy_fn(means) if entropy_fn is not None else ca.MX(0)
        return means, covs, cost, ent, probs

    s0s, tgs, As = ca.MX.sym("s0", ds), ca.MX.sym("target", ds), ca.MX.sym("A", du, T)
    mn, cn = roll(s0s, ca.MX.zeros(ds, ds), As)
    rs = ca.MX.sym("margin")
    means, covs, cost, ent, probs = trajectory(s0s, tgs, As, mn, cn, rs)
    p0 = model.mode_probability(s0s, rs**2 * ca.DM.eye(ds))
    evaluate = ca.Function(
        "evaluate",
        [s0s, tgs, As, rs],
        [means, covs, ca.horzcat(p0, probs), cost, ent],
        ["s0", "target", "actions", "margin"],
        ["means", "covs", "probs", "cost", "entropy"],
    )
    start_probability = ca.Function("start_prob", [s0s, rs], [p0])
    return NLPParts(trajectory, roll, evaluate, start_probability)


def objective_scale(problem: OCPProblem, settings: SolverSettings) -> float:
    """``settings.objective_scale``, or 1 / max(1, cost of standing still at the start)."""
    if settings.objective_scale is not None:
        return float(settings.objective_scale)
    Q, H, T = problem.Q_matrix, problem.H_matrix, problem.horizon
    e0 = np.array(problem.start) - np.array(problem.target)
    return 1.0 / max(1.0, T * float(e0 @ Q @ e0) + float(e0 @ H @ e0))


def constraint_rows(
    problem: OCPProblem, means_next: ca.MX, covs_next: ca.MX, probs: ca.MX, level: Any, budget: Any
) -> list[tuple[str, ca.MX, Any, Any]]:
    """The constraints after the action box, in the order of :func:`constraint_blocks`:
    (kind, expression, lower, upper) with kind ``bounded`` (lower ≤ expr ≤ upper) or
    ``positive`` (expr ≥ 0)."""
    T, ds = problem.horizon, problem.state_dim
    out: list[tuple[str, ca.MX, Any, Any]] = []
    if problem.state_low is not None:
        m = problem.state_margin
        slo = np.repeat(np.array(problem.state_low)[:, None] + m, T, axis=1)
        shi = np.repeat(np.array(problem.state_high)[:, None] - m, T, axis=1)
        if problem.state_backoff > 0:
            # σ_t = sqrt(diag Σ_t) of every step; Σ_t ≥ the expert's noise, so sqrt is smooth
            spread = problem.state_backoff * ca.sqrt(diagonals(covs_next, ds, T))
            # vec(): Opti reads an inequality between (Ds, T) matrices as a matrix one
            out.append(("positive", ca.vec(means_next - spread - ca.DM(slo)), None, None))
            out.append(("positive", ca.vec(ca.DM(shi) - means_next - spread), None, None))
        else:
            out.append(("bounded", means_next, slo, shi))
    if problem.constrained:
        out.append(("positive", probs - level, None, None))
    if problem.constrained and problem.risk == "episode":
        # one union bound; the optimiser allocates the risk over the steps
        out.append(("positive", budget - ca.sum2(1.0 - probs), None, None))
    return out


def constraint_blocks(problem: OCPProblem) -> list[int]:
    """Rows per step of each constraint block, in the order they are posed: the action box
    (Du), the state bounds (Ds once, or twice with a back-off), the mode constraint (one row
    per step), and (0) the single summed-risk row of ``risk="episode"``."""
    blocks = [problem.action_dim]
    if problem.state_low is not None:
        blocks += [problem.state_dim] * (2 if problem.state_backoff > 0 else 1)
    if problem.constrained:
        blocks.append(1)
    if problem.constrained and problem.risk == "episode":
        blocks.append(0)
    return blocks


def plan_violation(
    problem: OCPProblem, ev: dict, actions: np.ndarray, level: Any, budget: float
) -> float:
    """The largest violation (≥ 0) of any constraint by an evaluated plan ``ev`` (see
    ``TrajectoryOptimizer.evaluate``): mode levels, the summed-risk budget, the action box
    and the state bounds with their margin and back-off."""
    viol = 0.0
    probs = np.asarray(ev["mode_probs"])[1:]
    if problem.constrained:
        viol = max(viol, float(np.max(level - probs)))
    if problem.constrained and problem.risk == "episode":
        viol = max(viol, float(np.sum(1.0 - probs)) - budget)
    lo, hi = np.array(problem.action_low), np.array(problem.action_high)
    viol = max(viol, float(np.max(lo - actions)), float(np.max(actions - hi)))
    if problem.state_low is not None:
        means = np.asarray(ev["means"])[1:]
        covs = np.asarray(ev["covariances"])[1:]
        spread = problem.state_margin + problem.state_backoff * np.sqrt(
            np.maximum(np.diagonal(covs, axis1=1, axis2=2), 0.0)
        )
        viol = max(
            viol,
            float(np.max(np.array(problem.state_low) - (means - spread))),
            float(np.max((means + spread) - np.array(problem.state_high))),
        )
    return max(viol, 0.0)
