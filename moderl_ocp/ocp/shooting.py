"""The transcriptions of a :class:`~moderl_ocp.ocp.transcription.TrajectoryOptimizer`'s NLP,
one class each, chosen by :func:`transcription_for` from ``SolverSettings.transcription``
and ``SolverSettings.derivatives``:

* :class:`StagewiseShooting` — single shooting through one node whose Jacobian is built
  from per-stage derivatives (the default; cost linear in T);
* :class:`CachedShooting` — single shooting through a cached rollout callback whose
  Jacobian is forward mode through the whole chain (∝ T²);
* :class:`PlainShooting` — single shooting on CasADi's own expression graph (exact
  Hessians, JIT);
* :class:`StagewiseMultipleShooting` — multiple shooting on z_t = [μ_t; tril L_t],
  z_{t+1} = F(z_t, a_t), per-stage Jacobians only (``transcription="multiple"``);
* :class:`MultipleShooting` — the same variables with plain CasADi AD and defects on
  the covariances (``transcription="multiple", derivatives="casadi"``).

Each is handed the NLP's handles (:class:`~moderl_ocp.ocp.nlp_parts.NLPHandles`: the
problem, the model, the action variable and the parameters start, target, β, levels,
budget and margin) and poses the objective and every constraint on the ``Opti`` it is
given; it never sees the optimizer itself.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.ocp.nlp_parts import (
    NLPHandles,
    NLPParts,
    build_parts,
    constraint_blocks,
    constraint_rows,
)
from moderl_ocp.ocp.rollout_callback import CachedRollout
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.stage_functions import (
    cholesky_columns,
    cholesky_step,
    cholesky_to_cov,
    with_stage_jacobian,
)
from moderl_ocp.ocp.stagewise import StagewiseNLP


def _pose_action_box(nlp: NLPHandles, opti: ca.Opti) -> None:
    prob, T = nlp.problem, nlp.problem.horizon
    lo = np.repeat(np.array(prob.action_low)[:, None], T, axis=1)
    hi = np.repeat(np.array(prob.action_high)[:, None], T, axis=1)
    opti.subject_to(opti.bounded(lo, nlp.actions, hi))


def _pose_rows(opti: ca.Opti, rows: list[tuple[str, ca.MX, Any, Any]]) -> None:
    for kind, expr, lo, hi in rows:
        if kind == "bounded":
            opti.subject_to(opti.bounded(lo, expr, hi))
        else:
            opti.subject_to(expr >= 0)


def _pose_trajectory(
    nlp: NLPHandles, opti: ca.Opti, parts: NLPParts, means_next: Any, covs_next: Any
) -> None:
    """The scaled objective, the action box and the constraint rows on the predicted
    means and covariances of s_1..s_T."""
    _, _, cost, ent, probs = parts.trajectory(
        nlp.start, nlp.target, nlp.actions, means_next, covs_next, nlp.margin
    )
    opti.minimize(nlp.objective_scale * (cost - nlp.beta * ent))
    _pose_action_box(nlp, opti)
    rows = constraint_rows(nlp.problem, means_next, covs_next, probs, nlp.level, nlp.budget)
    _pose_rows(opti, rows)


class SingleShooting:
    """Single shooting on a rollout expression (the base of the cached and plain ones)."""

    #: whether the MPC can shift this NLP's multipliers to the next step
    shifts_multipliers = True
    #: IPOPT ``constr_viol_tol`` of the separate §5.1 warm-start optimizer (None: the
    #: settings' own)
    warm_start_constr_viol_tol: float | None = None

    def __init__(self, nlp: NLPHandles) -> None:
        self.handles = nlp

    def rollout(self, opti: ca.Opti, parts: NLPParts) -> tuple[ca.MX, ca.MX]:
        """(means (Ds, T), stacked covariances (Ds, Ds T)) of s_1..s_T."""
        h = self.handles
        ds = h.problem.state_dim
        return parts.rollout(h.start, ca.MX.zeros(ds, ds), h.actions)

    def build(self, opti: ca.Opti, parts: NLPParts) -> None:
        """Pose the objective and the constraints on ``opti``."""
        means_next, covs_next = self.rollout(opti, parts)
        _pose_trajectory(self.handles, opti, parts, means_next, covs_next)

    def set_initial(self, opti: ca.Opti, s0: np.ndarray, actions: np.ndarray) -> None:
        """Start the next solve from ``actions`` (T, Du) (and, where the transcription has
        state variables, their rollout from ``s0``)."""
        opti.set_initial(self.handles.actions, actions.T)

    def multiplier_blocks(self) -> list[int]:
        """Rows per step of each constraint block in the order this NLP poses them
        (:func:`.nlp_parts.constraint_blocks`), for the MPC's multiplier shift."""
        return constraint_blocks(self.handles.problem)


class PlainShooting(SingleShooting):
    """Single shooting on CasADi's own expression graph (``derivatives="casadi"``)."""


class CachedShooting(SingleShooting):
    """Single shooting through a cached rollout callback (``derivatives="cached"``)."""

    def rollout(self, opti: ca.Opti, parts: NLPParts) -> tuple[ca.MX, ca.MX]:
        h = self.handles
        self.cached = CachedRollout(h.model.step, h.problem.horizon, jacobian="chain")
        return self.cached.split(self.cached(h.actions, h.start))


class StagewiseShooting(SingleShooting):
    """Single shooting through one :class:`StagewiseNLP` node (``derivatives="stagewise"``)."""

    def build(self, opti: ca.Opti, parts: NLPParts) -> None:
        h = self.handles
        prob, fns = h.problem, h.model
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        params = ca.vertcat(h.start, h.target, h.beta, ca.vec(h.level), h.budget, h.margin)
        p = ca.MX.sym("p", params.numel())
        s0, tgt, beta = p[:ds], p[ds : 2 * ds], p[2 * ds]
        level = p[2 * ds + 1 : 2 * ds + 1 + T].T
        budget = p[2 * ds + 1 + T]
        margin = p[2 * ds + 2 + T]
        rollout = CachedRollout(fns.step, T)
        y = ca.MX.sym("y", rollout.n_out)
        A = ca.MX.sym("A", du, T)
        means_next, covs_next = rollout.split(y)
        _, _, cost, ent, probs = parts.trajectory(s0, tgt, A, means_next, covs_next, margin)
        rows = constraint_rows(prob, means_next, covs_next, probs, level, budget)
        g = [ca.vec(e) for _, e, _, _ in rows]
        outputs = ca.Function(
            "nlp_outputs",
            [y, A, p],
            [h.objective_scale * (cost - beta * ent), ca.vertcat(ca.MX(0, 1), *g)],
        )
        self.nlp = StagewiseNLP(fns.step, T, outputs, ca.Function("start", [p], [s0]))
        out = self.nlp(h.actions, params)
        opti.minimize(out[0])
        _pose_action_box(h, opti)
        offset = 1
        for kind, e, lo_b, hi_b in rows:
            n = int(e.numel())
            row = out[offset : offset + n]
            offset += n
            if kind == "bounded":
                opti.subject_to(opti.bounded(ca.vec(ca.DM(lo_b)), row, ca.vec(ca.DM(hi_b))))
            else:
                opti.subject_to(row >= 0)


class MultipleShooting(SingleShooting):
    """Means and Cholesky factors of the covariances as variables, with defects on the
    covariances (``derivatives="casadi"``: plain CasADi AD; the earlier form)."""

    shifts_multipliers = False

    def rollout(self, opti: ca.Opti, parts: NLPParts) -> tuple[ca.MX, ca.MX]:
        h = self.handles
        T, ds = h.problem.horizon, h.problem.state_dim
        rows, cols = np.tril_indices(ds)
        to_cov = cholesky_to_cov(ds).map(T)
        S = ca.MX.sym("S", ds, ds)
        tril = ca.Function(
            "tril", [S], [ca.vertcat(*[S[int(i), int(j)] for i, j in zip(rows, cols, strict=True)])]
        )
        tril_map = tril.map(T)
        X = opti.variable(ds, T)
        Lv = opti.variable(rows.size, T)
        covs = to_cov(Lv)  # (ds, ds T)
        prev_means = ca.horzcat(h.start, X[:, : T - 1])
        prev_covs = ca.horzcat(ca.MX.zeros(ds, ds), covs[:, : ds * (T - 1)])
        mn, cn = h.model.step.map(T)(prev_means, prev_covs, h.actions)
        opti.subject_to(X - mn == 0)
        opti.subject_to(tril_map(covs) - tril_map(cn) == 0)
        diag = [k for k, (i, j) in enumerate(zip(rows, cols, strict=True)) if i == j]
        opti.subject_to(ca.vec(Lv[diag, :]) >= 1e-9)
        self._X, self._L = X, Lv
        return X, covs

    def _rollout_guess(self, s0: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        """(means (Ds, T), Cholesky columns (n, T), covariances (Ds, Ds T)) of s_1..s_T
        rolled out under ``actions`` (T, Du)."""
        h = self.handles
        ds = h.problem.state_dim
        # the means and covariances do not depend on the target or the mode margin
        out = h.parts.evaluate(s0, np.zeros_like(s0), actions.T, 0.0)
        means, covs = np.array(out[0])[:, 1:], np.array(out[1])[:, ds:]
        return means, cholesky_columns(covs, ds), covs

    def set_initial(self, opti: ca.Opti, s0: np.ndarray, actions: np.ndarray) -> None:
        """The actions, and the means and Cholesky factors of their rollout."""
        opti.set_initial(self.handles.actions, actions.T)
        means, lv, _ = self._rollout_guess(s0, actions)
        opti.set_initial(self._X, means)
        opti.set_initial(self._L, lv)


class StagewiseMultipleShooting(MultipleShooting):
    """Multiple shooting on z_t = [μ_t; tril L_t] (Σ_t = L_t L_tᵀ): z_{t+1} = F(z_t, a_t)
    (``derivatives="stagewise"``), F = :func:`.stage_functions.cholesky_step`.

    F and the mode probability hand CasADi their whole per-stage Jacobian
    (:func:`.stage_functions.with_stage_jacobian`), so ∂g is block-banded and costs T
    stage Jacobians, and IPOPT's sparse KKT stays banded (plus the joint entropy's dense
    gradient row in the objective).
    """

    #: the warm start's defects need not close to 1e-8: only its actions are kept, and
    #: the next solve starts from their rollout (paper_d0, T = 60: 17 → 14 iterations;
    #: 1e-4 saved more but moderl at T = 120 then ran into the iteration limit)
    warm_start_constr_viol_tol = 1e-6
    #: the defects z_{t+1} − F(z_t, a_t) are one block of Ds + Ds(Ds+1)/2 rows per step,
    #: posed before the others, so their multipliers shift by a step like the rest
    shifts_multipliers = True

    def multiplier_blocks(self) -> list[int]:
        """The defect block (Ds + Ds(Ds+1)/2 rows per step), then the constraint blocks."""
        ds = self.handles.problem.state_dim
        return [ds + ds * (ds + 1) // 2, *constraint_blocks(self.handles.problem)]

    def build(self, opti: ca.Opti, parts: NLPParts) -> None:
        h = self.handles
        fns, prob = h.model, h.problem
        T, ds = prob.horizon, prob.state_dim
        n = ds * (ds + 1) // 2
        step = with_stage_jacobian(fns.step)
        stage = with_stage_jacobian(cholesky_step(step, ds, fns.action_dim), "stage")
        prob_fn = with_stage_jacobian(fns.mode_probability)
        parts = build_parts(prob, fns._replaced(mode_probability=prob_fn))
        Z = opti.variable(ds + n, T)
        prev = ca.horzcat(ca.vertcat(h.start, ca.MX.zeros(n)), Z[:, : T - 1])
        opti.subject_to(ca.vec(Z - stage.map(T)(prev, h.actions)) == 0)
        self._Z = Z
        means_next, covs_next = Z[:ds, :], cholesky_to_cov(ds).map(T)(Z[ds:, :])
        _pose_trajectory(h, opti, parts, means_next, covs_next)

    def set_initial(self, opti: ca.Opti, s0: np.ndarray, actions: np.ndarray) -> None:
        """The actions, and the rollout's Cholesky factors and means, the means clipped
        into the state bounds (with their margin and back-off): a rollout that leaves the
        domain (zero actions over a long horizon) would start IPOPT far from feasible."""
        prob = self.handles.problem
        opti.set_initial(self.handles.actions, actions.T)
        means, lv, covs = self._rollout_guess(s0, actions)
        if prob.state_low is not None:
            ds = prob.state_dim
            var = np.diagonal(covs.reshape(ds, -1, ds), axis1=0, axis2=2).T  # (Ds, T)
            pad = prob.state_margin + prob.state_backoff * np.sqrt(np.maximum(var, 0.0))
            lo = np.array(prob.state_low)[:, None] + pad
            hi = np.maximum(np.array(prob.state_high)[:, None] - pad, lo)
            means = np.clip(means, lo, hi)
        opti.set_initial(self._Z, np.vstack([means, lv]))


def transcription_for(settings: SolverSettings) -> type[SingleShooting]:
    """The transcription class ``settings`` choose."""
    if settings.transcription == "multiple":
        if settings.derivatives == "stagewise":
            return StagewiseMultipleShooting
        return MultipleShooting
    return {"stagewise": StagewiseShooting, "cached": CachedShooting}.get(
        settings.derivatives, PlainShooting
    )
