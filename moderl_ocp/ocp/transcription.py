"""Transcription of an :class:`~moderl_ocp.ocp.problem.OCPProblem` to ``casadi.Opti`` + IPOPT.

One :class:`TrajectoryOptimizer` builds its ``Opti`` object once. The start state,
target, β and the constraint level are ``opti.parameter``s, so re-solves (the next
episode, every MPC step, the §5.1 warm start) reuse the same NLP and solver.

The trajectory is built from a few small reused Functions: the model's one-step
moment matching, accumulated over the horizon with ``Function.mapaccum`` (single
shooting) or applied to all steps at once with ``Function.map`` (multiple shooting),
the mode probability mapped over t = 1..T, one stage-cost Function mapped over
t = 0..T-1, and the entropy Function over the T+1 means.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.ocp.cached import CachedRollout
from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.options import check_solve_inputs, checked_status
from moderl_ocp.ocp.problem import (
    OCPProblem,
    constraint_level,
    validate_beta,
    validate_delta,
)
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.stagewise import StagewiseNLP
from moderl_ocp.ocp.wallclock import WALL_TIME_STATUS, WallClock

_FAILED = "Solver_Exception"


def _diagonals(covs: ca.MX, ds: int, T: int) -> ca.MX:
    """(Ds, T) diagonals of T horizontally stacked (Ds, Ds) covariances."""
    return ca.vertcat(*[covs[i, i : ds * T : ds] for i in range(ds)])


def _levels(level: Any, horizon: int) -> np.ndarray:
    """(T,) per-step probability bounds from a number or a (T,) sequence, each in [0, 1)."""
    arr = np.asarray(level, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(horizon, float(arr))
    if arr.shape != (horizon,) or not np.all((arr >= 0.0) & (arr < 1.0)):
        raise ValueError(
            f"probability_level must be a number or {horizon} numbers in [0, 1); got {level!r}"
        )
    return arr


def _margin(value: Any, problem: OCPProblem) -> float:
    """A mode margin r ≥ 0 (state units), checked against the problem's variant."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ValueError(f"mode_margin must be a finite number >= 0; got {value!r}")
    if value < 0:
        raise ValueError(f"mode_margin must be >= 0; got {value!r}")
    if value > 0 and problem.mode_probability != "integrated":
        raise ValueError(
            f"mode_margin={value} needs mode_probability='integrated' (the 'paper' variant "
            "ignores the state distribution); got mode_probability="
            f"{problem.mode_probability!r}"
        )
    return float(value)


def _as_state(name: str, value: Any, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (dim,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be a finite ({dim},) vector; got {value!r}")
    return arr


class TrajectoryOptimizer:
    """Solves one :class:`OCPProblem` with IPOPT, repeatedly and cheaply.

    Args:
        model: the model's CasADi functions (:class:`ModelFunctions`); its
            mode-probability variant is switched to the problem's if needed.
        problem: the problem description (horizon, weights, bounds, δ, β, strategy).
        settings: transcription and solver settings (defaults: :class:`SolverSettings`).

    Raises:
        ValueError: when the model and problem disagree (dimensions, desired mode) or the
            strategy needs an entropy the model does not provide.
    """

    def __init__(
        self,
        model: ModelFunctions,
        problem: OCPProblem,
        settings: SolverSettings | None = None,
    ) -> None:
        if not isinstance(model, ModelFunctions):
            raise TypeError(f"model must be a ModelFunctions; got {type(model).__name__}")
        if not isinstance(problem, OCPProblem):
            raise TypeError(f"problem must be an OCPProblem; got {type(problem).__name__}")
        settings = SolverSettings() if settings is None else settings
        if not isinstance(settings, SolverSettings):
            raise TypeError(f"settings must be a SolverSettings; got {type(settings).__name__}")
        if (model.state_dim, model.action_dim) != (problem.state_dim, problem.action_dim):
            raise ValueError(
                f"model has (state_dim, action_dim) = ({model.state_dim}, {model.action_dim}) "
                f"but the problem has ({problem.state_dim}, {problem.action_dim})"
            )
        if model.desired_mode != problem.desired_mode:
            raise ValueError(
                f"problem.desired_mode={problem.desired_mode} but the model's mode probability "
                f"is for mode {model.desired_mode}"
            )
        self.model = model.with_mode_probability(problem.mode_probability).with_propagation(
            settings.propagation
        )
        self.problem = problem
        self.settings = settings.resolved(problem.horizon, problem.state_dim)
        self._previous: OCPResult | None = None
        self._previous_lam_g: np.ndarray | None = None
        t0 = time.perf_counter()
        self._build()
        self.build_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        prob, fns, st = self.problem, self.model, self.settings
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        Q, R, H = prob.Q_matrix, prob.R_matrix, prob.H_matrix

        # Small reusable pieces -------------------------------------------------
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
        roll = fns.step.mapaccum("rollout", T, 2, {})
        stage_map = stage.map(T)
        prob_map = fns.mode_probability.map(T)
        kind = prob.entropy_kind
        entropy_fn = fns.entropy_function(kind, T + 1) if kind is not None else None
        self._entropy_fn = entropy_fn

        eye_T = ca.DM(np.tile(np.eye(ds), (1, T)))

        def parts(
            s0: ca.MX, tgt: ca.MX, A: ca.MX, means_next: ca.MX, covs_next: ca.MX, margin: ca.MX
        ):
            means = ca.horzcat(s0, means_next)  # (ds, T+1)
            covs = ca.horzcat(ca.MX.zeros(ds, ds), covs_next)  # (ds, ds (T+1))
            cost = ca.sum2(stage_map(means[:, :T], covs[:, : ds * T], A, tgt)) + terminal(
                means[:, T], covs[:, ds * T :], tgt
            )
            # the mode margin r widens the state distribution the probability integrates over
            probs = prob_map(means_next, covs_next + margin**2 * eye_T)  # (1, T)
            ent = entropy_fn(means) if entropy_fn is not None else ca.MX(0)
            return means, covs, cost, ent, probs

        # Numeric evaluator of any action sequence (also used after every solve) -----
        s0s, tgs, As = ca.MX.sym("s0", ds), ca.MX.sym("target", ds), ca.MX.sym("A", du, T)
        mn, cn = roll(s0s, ca.MX.zeros(ds, ds), As)
        rs = ca.MX.sym("margin")
        means, covs, cost, ent, probs = parts(s0s, tgs, As, mn, cn, rs)
        p0 = fns.mode_probability(s0s, rs**2 * ca.DM.eye(ds))
        self._evaluate = ca.Function(
            "evaluate",
            [s0s, tgs, As, rs],
            [means, covs, ca.horzcat(p0, probs), cost, ent],
            ["s0", "target", "actions", "margin"],
            ["means", "covs", "probs", "cost", "entropy"],
        )
        self._start_prob = ca.Function("start_prob", [s0s, rs], [p0])

        # The NLP --------------------------------------------------------------------
        opti = ca.Opti()
        self._p_s0 = opti.parameter(ds)
        self._p_target = opti.parameter(ds)
        self._p_beta = opti.parameter()
        self._p_level = opti.parameter(1, T)  # per-step bounds 1 − δ_t (MPC recovery)
        self._p_budget = opti.parameter()  # risk="episode": bound on Σ_t (1 − p_t)
        self._p_margin = opti.parameter()  # mode margin r (integrated probability only)
        self._A = opti.variable(du, T)
        self._cached = None
        self._stagewise = None
        self._X = self._L = None

        scale = st.objective_scale
        if scale is None:
            e0 = np.array(prob.start) - np.array(prob.target)
            scale = 1.0 / max(1.0, T * float(e0 @ Q @ e0) + float(e0 @ H @ e0))
        self.objective_scale = float(scale)

        if st.transcription == "single" and st.derivatives == "stagewise":
            self._build_stagewise(opti, parts)
        else:
            if st.transcription == "single" and st.derivatives == "cached":
                self._cached = CachedRollout(fns.step, T, jacobian="chain")
                means_next, covs_next = self._cached.split(self._cached(self._A, self._p_s0))
            elif st.transcription == "single":
                means_next, covs_next = roll(self._p_s0, ca.MX.zeros(ds, ds), self._A)
            else:
                means_next, covs_next = self._multiple_shooting(opti, roll_step=fns.step)
            _, _, cost, ent, probs = parts(
                self._p_s0, self._p_target, self._A, means_next, covs_next, self._p_margin
            )
            opti.minimize(self.objective_scale * (cost - self._p_beta * ent))
            self._pose_bounds(opti)
            for kind, expr, lo_b, hi_b in self._constraint_exprs(
                means_next, covs_next, probs, self._p_level, self._p_budget
            ):
                if kind == "bounded":
                    opti.subject_to(opti.bounded(lo_b, expr, hi_b))
                else:
                    opti.subject_to(expr >= 0)

        plugin: dict[str, Any] = {"print_time": False, "detect_simple_bounds": True}
        if st.jit:
            plugin.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}})
        plugin.update(st.plugin_options)
        self._clock: WallClock | None = None
        self._deadline: float | None = None  # of the solve() under way
        if st.max_wall_time is not None:
            self._clock = WallClock(opti.nx, opti.ng)
            plugin["iteration_callback"] = self._clock
        if st.solver == "ipopt":
            ipopt = st.ipopt_dict()
            self._ipopt_options = ipopt
            opti.solver("ipopt", plugin, ipopt)
        else:
            plugin.update(st.sqp_dict())
            opti.solver("sqpmethod", plugin)
        self.opti = opti
        self._budget = float(prob.delta)
        self._margin = float(prob.mode_margin)
        self._set_parameters(np.array(prob.start), np.array(prob.target), prob.beta, 0.0)

    def _pose_bounds(self, opti: ca.Opti) -> None:
        prob, T = self.problem, self.problem.horizon
        lo = np.repeat(np.array(prob.action_low)[:, None], T, axis=1)
        hi = np.repeat(np.array(prob.action_high)[:, None], T, axis=1)
        opti.subject_to(opti.bounded(lo, self._A, hi))

    def _constraint_exprs(
        self, means_next: ca.MX, covs_next: ca.MX, probs: ca.MX, level: ca.MX, budget: ca.MX
    ) -> list[tuple[str, ca.MX, Any, Any]]:
        """The constraints after the action box, in the order of :meth:`_constraint_blocks`:
        (kind, expression, lower, upper) with kind ``bounded`` (lower ≤ expr ≤ upper) or
        ``positive`` (expr ≥ 0)."""
        prob, T, ds = self.problem, self.problem.horizon, self.problem.state_dim
        out: list[tuple[str, ca.MX, Any, Any]] = []
        if prob.state_low is not None:
            m = prob.state_margin
            slo = np.repeat(np.array(prob.state_low)[:, None] + m, T, axis=1)
            shi = np.repeat(np.array(prob.state_high)[:, None] - m, T, axis=1)
            if prob.state_backoff > 0:
                # σ_t = sqrt(diag Σ_t) of every step; Σ_t ≥ the expert's noise, so sqrt is smooth
                spread = prob.state_backoff * ca.sqrt(_diagonals(covs_next, ds, T))
                # vec(): Opti reads an inequality between (Ds, T) matrices as a matrix one
                out.append(("positive", ca.vec(means_next - spread - ca.DM(slo)), None, None))
                out.append(("positive", ca.vec(ca.DM(shi) - means_next - spread), None, None))
            else:
                out.append(("bounded", means_next, slo, shi))
        self._constraint = None
        if prob.constrained:
            self._constraint = probs - level
            out.append(("positive", self._constraint, None, None))
        if prob.constrained and prob.risk == "episode":
            # one union bound; the optimiser allocates the risk over the steps
            out.append(("positive", budget - ca.sum2(1.0 - probs), None, None))
        return out

    def _build_stagewise(self, opti: ca.Opti, parts: Any) -> None:
        """Single shooting through one :class:`StagewiseNLP` node (the default)."""
        prob, fns = self.problem, self.model
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        params = ca.vertcat(
            self._p_s0,
            self._p_target,
            self._p_beta,
            ca.vec(self._p_level),
            self._p_budget,
            self._p_margin,
        )
        p = ca.MX.sym("p", params.numel())
        s0, tgt, beta = p[:ds], p[ds : 2 * ds], p[2 * ds]
        level = p[2 * ds + 1 : 2 * ds + 1 + T].T
        budget = p[2 * ds + 1 + T]
        margin = p[2 * ds + 2 + T]
        rollout = CachedRollout(fns.step, T)
        y = ca.MX.sym("y", rollout.n_out)
        A = ca.MX.sym("A", du, T)
        means_next, covs_next = rollout.split(y)
        _, _, cost, ent, probs = parts(s0, tgt, A, means_next, covs_next, margin)
        exprs = self._constraint_exprs(means_next, covs_next, probs, level, budget)
        g = [ca.vec(e) for _, e, _, _ in exprs]
        outputs = ca.Function(
            "nlp_outputs",
            [y, A, p],
            [self.objective_scale * (cost - beta * ent), ca.vertcat(ca.MX(0, 1), *g)],
        )
        self._stagewise = StagewiseNLP(fns.step, T, outputs, ca.Function("start", [p], [s0]))
        out = self._stagewise(self._A, params)
        opti.minimize(out[0])
        self._pose_bounds(opti)
        offset = 1
        for kind, e, lo_b, hi_b in exprs:
            n = int(e.numel())
            row = out[offset : offset + n]
            offset += n
            if kind == "bounded":
                opti.subject_to(opti.bounded(ca.vec(ca.DM(lo_b)), row, ca.vec(ca.DM(hi_b))))
            else:
                opti.subject_to(row >= 0)
        self._constraint = None  # only the symbolic outputs know it

    def _multiple_shooting(self, opti: ca.Opti, roll_step: ca.Function) -> tuple[ca.MX, ca.MX]:
        """Means and Cholesky factors of the covariances as variables, with defects."""
        T, ds = self.problem.horizon, self.problem.state_dim
        rows, cols = np.tril_indices(ds)
        nl = rows.size
        lv = ca.MX.sym("l", nl)
        L = ca.MX.zeros(ds, ds)
        for k, (i, j) in enumerate(zip(rows, cols, strict=True)):
            L[int(i), int(j)] = lv[k]
        to_cov = ca.Function("chol_to_cov", [lv], [ca.mtimes(L, L.T)]).map(T)
        S = ca.MX.sym("S", ds, ds)
        tril = ca.Function(
            "tril", [S], [ca.vertcat(*[S[int(i), int(j)] for i, j in zip(rows, cols, strict=True)])]
        )
        tril_map = tril.map(T)
        self._tril_rows, self._tril_cols = rows, cols
        X = opti.variable(ds, T)
        Lv = opti.variable(nl, T)
        covs = to_cov(Lv)  # (ds, ds T)
        prev_means = ca.horzcat(self._p_s0, X[:, : T - 1])
        prev_covs = ca.horzcat(ca.MX.zeros(ds, ds), covs[:, : ds * (T - 1)])
        mn, cn = roll_step.map(T)(prev_means, prev_covs, self._A)
        opti.subject_to(X - mn == 0)
        opti.subject_to(tril_map(covs) - tril_map(cn) == 0)
        diag = [k for k, (i, j) in enumerate(zip(rows, cols, strict=True)) if i == j]
        opti.subject_to(ca.vec(Lv[diag, :]) >= 1e-9)
        self._X, self._L = X, Lv
        return X, covs

    # ------------------------------------------------------------------ helpers
    def _set_parameters(
        self, s0: np.ndarray, target: np.ndarray, beta: float, level: float | np.ndarray
    ) -> None:
        opti = self.opti
        level = np.broadcast_to(np.asarray(level, dtype=np.float64), (self.problem.horizon,))
        opti.set_value(self._p_s0, s0)
        opti.set_value(self._p_target, target)
        opti.set_value(self._p_beta, beta)
        opti.set_value(self._p_level, level[None, :])
        opti.set_value(self._p_budget, self._budget)
        opti.set_value(self._p_margin, self._margin)

    def _set_initial(self, s0: np.ndarray, actions: np.ndarray) -> None:
        self.opti.set_initial(self._A, actions.T)
        if self._X is not None:
            out = self._evaluate(s0, np.zeros_like(s0), actions.T, self._margin)
            means, covs = np.array(out[0]), np.array(out[1])
            ds, T = self.problem.state_dim, self.problem.horizon
            lv = np.zeros((self._tril_rows.size, T))
            for t in range(1, T + 1):
                c = covs[:, ds * t : ds * (t + 1)]
                c = 0.5 * (c + c.T) + 1e-12 * np.eye(ds)
                try:
                    Lc = np.linalg.cholesky(c)
                except np.linalg.LinAlgError:
                    Lc = np.diag(np.sqrt(np.clip(np.diag(c), 1e-12, None)))
                lv[:, t - 1] = Lc[self._tril_rows, self._tril_cols]
            self.opti.set_initial(self._X, means[:, 1:])
            self.opti.set_initial(self._L, lv)

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        return np.clip(actions, self.problem.action_low, self.problem.action_high)

    def evaluate(
        self, actions: np.ndarray, start: Any = None, target: Any = None
    ) -> dict[str, np.ndarray | float]:
        """Roll ``actions`` (T, Du) out through the model from ``start`` (default: the
        problem's): ``means`` (T+1, Ds), ``covariances`` (T+1, Ds, Ds), ``mode_probs``
        (T+1,), ``cost`` and ``entropy`` (of the problem's strategy)."""
        prob = self.problem
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (T, du):
            raise ValueError(f"actions must have shape ({T}, {du}); got {a.shape}")
        s0 = _as_state("start", prob.start if start is None else start, ds)
        tg = _as_state("target", prob.target if target is None else target, ds)
        out = self._evaluate(s0, tg, a.T, self._margin)
        means = np.array(out[0]).T
        covs = np.array(out[1]).reshape(ds, T + 1, ds).transpose(1, 0, 2)
        return {
            "means": means,
            "covariances": covs,
            "mode_probs": np.array(out[2]).reshape(-1),
            "cost": float(out[3]),
            "entropy": float(out[4]),
        }

    def start_probability(self, start: Any) -> float:
        """Pr(α = k*) at a (Ds,) state (with zero covariance, widened by the mode margin)."""
        return float(
            self._start_prob(_as_state("start", start, self.problem.state_dim), self._margin)
        )

    def _violation(self, ev: dict, actions: np.ndarray, level: float | np.ndarray) -> float:
        viol = 0.0
        if self.problem.constrained:
            viol = max(viol, float(np.max(level - ev["mode_probs"][1:])))
        if self.problem.constrained and self.problem.risk == "episode":
            viol = max(viol, float(np.sum(1.0 - ev["mode_probs"][1:])) - self._budget)
        lo, hi = np.array(self.problem.action_low), np.array(self.problem.action_high)
        viol = max(viol, float(np.max(lo - actions)), float(np.max(actions - hi)))
        prob = self.problem
        if prob.state_low is not None:
            means = np.asarray(ev["means"])[1:]
            covs = np.asarray(ev["covariances"])[1:]
            spread = prob.state_margin + prob.state_backoff * np.sqrt(
                np.maximum(np.diagonal(covs, axis1=1, axis2=2), 0.0)
            )
            viol = max(
                viol,
                float(np.max(np.array(prob.state_low) - (means - spread))),
                float(np.max((means + spread) - np.array(prob.state_high))),
            )
        return max(viol, 0.0)

    @property
    def previous(self) -> OCPResult | None:
        """The last result returned by :meth:`solve` (the next solve's default guess)."""
        return self._previous

    def _constraint_blocks(self) -> list[int]:
        """Rows per step of each constraint block, in the order they were posed: the action
        box (Du), the state bounds (Ds once, or twice with a back-off), the mode constraint
        (one row per step), and (0) the single summed-risk row of ``risk="episode"``."""
        prob = self.problem
        blocks = [prob.action_dim]
        if prob.state_low is not None:
            blocks += [prob.state_dim] * (2 if prob.state_backoff > 0 else 1)
        if prob.constrained:
            blocks.append(1)
        if prob.constrained and prob.risk == "episode":
            blocks.append(0)
        return blocks

    def shifted_multipliers(self, horizon: int) -> np.ndarray | None:
        """The last solve's constraint multipliers shifted one step ahead, for a problem of
        ``horizon`` steps with the same constraints (single shooting only; None if
        unavailable). Every per-step block drops its first step and repeats its last."""
        lam = self._previous_lam_g
        T = self.problem.horizon
        blocks = self._constraint_blocks()
        size = sum(T * rows if rows else 1 for rows in blocks)
        if lam is None or self._X is not None or lam.size != size:
            return None
        out, offset = [], 0
        for rows in blocks:
            if rows == 0:  # the one summed-risk row keeps its multiplier
                out.append(lam[offset : offset + 1])
                offset += 1
                continue
            block = lam[offset : offset + rows * T].reshape(T, rows)[1:]  # column-major (rows, T)
            offset += rows * T
            if len(block) == 0:
                block = np.zeros((1, rows))
            while len(block) < horizon:
                block = np.vstack([block, block[-1:]])
            out.append(block[:horizon].ravel())
        return np.concatenate(out)

    def reset(self) -> None:
        """Forget the previous solution (the next solve starts from the §5.1 warm start)."""
        self._previous = None
        self._previous_lam_g = None

    # ------------------------------------------------------------------ solving
    def _run(
        self,
        s0: np.ndarray,
        target: np.ndarray,
        beta: float,
        level: float | np.ndarray,
        guess: np.ndarray,
        lam_g: np.ndarray | None = None,
        deadline: float | None = None,
    ) -> tuple[np.ndarray, dict[str, Any], np.ndarray | None]:
        """One IPOPT solve from ``guess``, stopped at ``deadline`` (``time.perf_counter()``
        seconds; None: this optimizer's own ``solve()`` deadline); returns
        (actions (T, Du), stats, lam_g)."""
        self._set_parameters(s0, target, beta, level)
        self._set_initial(s0, guess)
        if lam_g is not None and lam_g.size == self.opti.ng:
            self.opti.set_initial(self.opti.lam_g, lam_g)
        else:
            self.opti.set_initial(self.opti.lam_g, np.zeros(self.opti.ng))
        lam = None
        clock = self._clock
        if clock is not None:
            clock.start(self._deadline if deadline is None else deadline)
        t0 = time.perf_counter()
        try:
            sol = self.opti.solve()
            actions = np.array(sol.value(self._A)).reshape(self.problem.action_dim, -1).T
            lam = np.array(sol.value(self.opti.lam_g)).reshape(-1)
            stats = dict(sol.stats())
        except RuntimeError as err:
            stats = dict(self.opti.stats())
            stats.setdefault("return_status", _FAILED)
            stats["exception"] = str(err).splitlines()[-1] if str(err) else repr(err)
            try:
                actions = np.array(self.opti.debug.value(self._A))
                actions = actions.reshape(self.problem.action_dim, -1).T
            except RuntimeError:
                actions = guess.copy()
            if not np.isfinite(actions).all():
                actions = guess.copy()
        stats["t_wall_solve"] = time.perf_counter() - t0
        if clock is not None and clock.fired:
            stats["return_status"], stats["success"] = WALL_TIME_STATUS, False
        return actions, stats, lam

    def _warm_start_optimizer(self) -> TrajectoryOptimizer:
        """The unconstrained (greedy) problem with the warm-start tolerances, built lazily."""
        st = self.settings
        if st.warm_start_tol is None:
            return self
        if getattr(self, "_warm", None) is None:
            self._warm = TrajectoryOptimizer(
                self.model,
                self.problem.with_(strategy="greedy", beta=0.0),
                st.with_(tol=st.warm_start_tol, max_iter=st.warm_start_max_iter, acceptable_iter=0),
            )
        return self._warm

    def _fake_target_guess(
        self, s0: np.ndarray, target: np.ndarray, level: np.ndarray, timings: list[float]
    ) -> tuple[np.ndarray, dict]:
        """Paper §5.1: unconstrained solves towards fake targets inside S0."""
        width = self.settings.initial_width
        step = np.clip(target - s0, -width, width)
        zeros = self._clip(np.zeros((self.problem.horizon, self.problem.action_dim)))
        best, best_viol = zeros, np.inf
        iterations = 0
        for frac in self.settings.fake_target_fraction:
            fake = s0 + frac * step
            t0 = time.perf_counter()
            warm = self._warm_start_optimizer()
            actions, wstats, _ = warm._run(s0, fake, 0.0, 0.0, zeros, deadline=self._deadline)
            timings.append(time.perf_counter() - t0)
            iterations += int(wstats.get("iter_count", 0))
            actions = self._clip(actions)
            ev = self.evaluate(actions, s0, target)
            viol = self._violation(ev, actions, level)
            if viol < best_viol:
                best, best_viol = actions, viol
            if viol <= self.settings.feasibility_tol:
                break
        return best, {
            "fake_target_solves": len(timings),
            "fake_target_iterations": iterations,
            "fake_target_violation": best_viol,
        }

    def solve(
        self,
        start: Any = None,
        target: Any = None,
        *,
        beta: float | None = None,
        delta: float | None = None,
        initial_guess: np.ndarray | OCPResult | None = None,
        lam_g: np.ndarray | None = None,
        probability_level: float | np.ndarray | None = None,
        risk_budget: float | None = None,
        mode_margin: float | None = None,
        repair_guess: bool = True,
    ) -> OCPResult:
        """Solve the problem (from ``start``, towards ``target``, with ``beta``/``delta``
        overriding the problem's values) and return an :class:`OCPResult`.

        The initial guess is, in this order: ``initial_guess`` (a (T, Du) array or a
        previous result); else the previous solution of this optimizer; else (and also
        whenever the guess violates the mode constraint) the §5.1 warm start: the
        unconstrained problem solved towards a fake target inside S0.

        Solver failures never raise: they come back as ``status`` with the best iterate
        (the last IPOPT iterate, or the initial guess if that is better).

        Args:
            start: (Ds,) start state (default: ``problem.start``).
            target: (Ds,) target state (default: ``problem.target``).
            beta: exploration weight β ≥ 0 (default: ``problem.beta``).
            delta: constraint level δ ∈ (0, 1) (default: ``problem.delta``).
            initial_guess: (T, Du) actions or an :class:`OCPResult` to start from.
            lam_g: constraint multipliers to warm start IPOPT with (advanced; MPC).
            probability_level: override of the per-step bound 1 − δ_t, a number or one
                per step (T,) (advanced; MPC recovery when the measured state already
                violates the constraint).
            risk_budget: ``risk="episode"`` only: the bound on Σ_t (1 − p_t) for this
                solve (default ``delta``); the MPC passes what is left of the episode's
                budget, the agent a calibrated one.
            mode_margin: override of ``problem.mode_margin`` for this solve (and for the
                results it returns): the mode probability integrates over a state
                distribution widened by r² I (``integrated`` variant only).
            repair_guess: replace a given/previous guess that violates the constraint by
                the §5.1 warm start (True, the paper's procedure); False hands it to IPOPT
                as it is (MPC: a shifted plan is usually only slightly infeasible).

        Raises:
            ValueError: bad ``start``/``target``/``beta``/``delta``/``initial_guess``, or a
                start state whose mode probability is already below the constraint level.
        """
        t_start = time.perf_counter()
        prob = self.problem
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        s0 = _as_state("start", prob.start if start is None else start, ds)
        tg = _as_state("target", prob.target if target is None else target, ds)
        check_solve_inputs(prob, s0, tg, lam_g, self.opti.ng)
        b = prob.beta if beta is None else validate_beta(beta)
        d = prob.delta if delta is None else validate_delta(delta)
        level = _levels(
            constraint_level(d, T, prob.risk) if probability_level is None else probability_level,
            T,
        )
        if risk_budget is not None and prob.risk != "episode":
            raise ValueError(f"risk_budget applies to risk='episode' only; got risk={prob.risk!r}")
        budget = d if risk_budget is None else float(risk_budget)
        if not (np.isfinite(budget) and budget > 0):
            raise ValueError(f"risk_budget must be a finite number > 0; got {risk_budget!r}")
        self._budget = budget
        if mode_margin is not None:
            self._margin = _margin(mode_margin, prob)
        if prob.constrained:
            p0 = self.start_probability(s0)
            if p0 < level[0]:
                raise ValueError(
                    f"start state {s0.tolist()} already violates the mode constraint: "
                    f"Pr(alpha = {prob.desired_mode}) = {p0:.4f} < 1 - delta_t = {level[0]:.4f} "
                    f"(delta={d}, risk={prob.risk!r})"
                )

        if prob.terminal_delta is not None and prob.constrained:
            # after the start-state check: the start is held to the per-step level only
            level = level.copy()
            level[-1] = max(level[-1], 1.0 - prob.terminal_delta)

        limit = self.settings.max_wall_time
        self._deadline = None if limit is None else time.perf_counter() + float(limit)
        source = "given"
        if initial_guess is None and self._previous is not None:
            initial_guess, source = self._previous, "previous"
            if lam_g is None:
                lam_g = self._previous_lam_g
        if isinstance(initial_guess, OCPResult):
            initial_guess = initial_guess.actions
        guess = None
        if initial_guess is not None:
            guess = np.asarray(initial_guess, dtype=np.float64)
            if guess.shape != (T, du) or not np.isfinite(guess).all():
                raise ValueError(
                    f"initial_guess must be finite actions of shape ({T}, {du}); got {guess.shape}"
                )
            guess = self._clip(guess)
        timings: list[float] = []
        extra: dict[str, Any] = {}
        if guess is None:
            if prob.constrained:
                guess, extra = self._fake_target_guess(s0, tg, level, timings)
                source, lam_g = "fake_target", None
            else:
                guess, source = self._clip(np.zeros((T, du))), "zeros"
        elif prob.constrained and repair_guess:
            ev = self.evaluate(guess, s0, tg)
            if self._violation(ev, guess, level) > self.settings.feasibility_tol:
                guess, extra = self._fake_target_guess(s0, tg, level, timings)
                source, lam_g = f"fake_target (infeasible {source} guess)", None

        actions, stats, lam = self._run(s0, tg, b, level, guess, lam_g)
        actions = np.where(np.isfinite(actions), actions, guess)
        ev = self._result_parts(actions, s0, tg, level, b)
        if not stats.get("success", False):
            ev_guess = self._result_parts(guess, s0, tg, level, b)
            if (ev_guess["max_violation"], ev_guess["objective"]) < (
                ev["max_violation"],
                ev["objective"],
            ):
                actions, ev = guess, ev_guess
        # a solve whose objective is not finite is never a success
        status, success = checked_status(stats, ev["objective"], _FAILED)
        result = OCPResult(
            actions=actions,
            means=ev["means"],
            covariances=ev["covariances"],
            mode_probs=ev["mode_probs"],
            objective=ev["objective"],
            cost=ev["cost"],
            entropy=ev["entropy"],
            entropy_kind=prob.entropy_kind,
            beta=b,
            probability_level=float(level.min()),
            risk_budget=budget if prob.risk == "episode" else None,
            status=status,
            success=success,
            iterations=int(stats.get("iter_count", 0)),
            solve_time_s=time.perf_counter() - t_start,
            solver_time_s=float(stats["t_wall_solve"]),
            max_violation=ev["max_violation"],
            warm_start=source,
            stats={
                **_plain_stats(stats),
                **extra,
                "warm_start_times_s": timings,
                "objective_scale": self.objective_scale,
            },
        )
        self._previous = result
        self._previous_lam_g = lam
        return result

    def _result_parts(
        self, actions: np.ndarray, s0: np.ndarray, tg: np.ndarray, level: np.ndarray, beta: float
    ) -> dict[str, Any]:
        ev = self.evaluate(actions, s0, tg)
        ev["max_violation"] = self._violation(ev, actions, level)
        ev["objective"] = ev["cost"] - beta * ev["entropy"]
        if not np.isfinite(ev["objective"]):
            ev["objective"] = float("inf")
        return ev


def _plain_stats(stats: dict[str, Any]) -> dict[str, Any]:
    keep = {}
    for k, v in stats.items():
        if k == "iterations":
            continue
        if isinstance(v, bool | int | float | str):
            keep[k] = v
    return keep
