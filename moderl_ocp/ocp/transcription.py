"""The solver of an :class:`~moderl_ocp.ocp.problem.OCPProblem`: :class:`TrajectoryOptimizer`.

It builds its ``Opti`` object once, from the shared pieces of :mod:`.nlp_parts` and the
transcription :mod:`.shooting` selects. The start state, target, β, the per-step levels,
the summed-risk budget and the mode margin are ``opti.parameter``s, so re-solves (the next
episode, every MPC step, the §5.1 warm start of :mod:`.warm_start`) reuse one NLP and
solver.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.multipliers import shift_multipliers
from moderl_ocp.ocp.nlp_parts import NLPHandles, build_parts, objective_scale, plan_violation
from moderl_ocp.ocp.options import (
    as_state,
    check_solve_inputs,
    checked_status,
    levels_and_budget,
    mode_margin_value,
    plain_stats,
    start_checked_levels,
)
from moderl_ocp.ocp.problem import OCPProblem, validate_beta
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.shooting import transcription_for
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.stagewise import StagewiseNLP
from moderl_ocp.ocp.timelimit import TIME_LIMIT_STATUS, CpuClock
from moderl_ocp.ocp.warm_start import GuessContext, initial_guess_for

_FAILED = "Solver_Exception"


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
        self._warm: TrajectoryOptimizer | None = None  # the §5.1 warm start's, built lazily
        t0 = time.perf_counter()
        self._build()
        self.build_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        prob, st = self.problem, self.settings
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        self._parts = build_parts(prob, self.model)
        self._evaluate, self._start_prob = self._parts.evaluate, self._parts.start_probability

        opti = ca.Opti()
        self._p_s0 = opti.parameter(ds)
        self._p_target = opti.parameter(ds)
        self._p_beta = opti.parameter()
        self._p_level = opti.parameter(1, T)  # per-step bounds 1 − δ_t (MPC recovery)
        self._p_budget = opti.parameter()  # risk="episode": bound on Σ_t (1 − p_t)
        self._p_margin = opti.parameter()  # mode margin r (integrated probability only)
        self._A = opti.variable(du, T)
        self.objective_scale = objective_scale(prob, st)
        handles = NLPHandles(
            problem=prob, model=self.model, parts=self._parts, objective_scale=self.objective_scale,
            actions=self._A, start=self._p_s0, target=self._p_target, beta=self._p_beta,
            level=self._p_level, budget=self._p_budget, margin=self._p_margin,
        )  # fmt: skip
        self.transcription = transcription_for(st)(handles)
        self.transcription.build(opti, self._parts)

        plugin: dict[str, Any] = {"print_time": False, "detect_simple_bounds": True}
        if st.jit:
            plugin.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}})
        plugin.update(st.plugin_options)
        self._clock: CpuClock | None = None
        self._deadline: float | None = None  # of the solve() under way
        if st.max_cpu_time is not None:
            self._clock = CpuClock(opti.nx, opti.ng)
            plugin["iteration_callback"] = self._clock
        if st.solver == "ipopt":
            opti.solver("ipopt", plugin, st.ipopt_dict())
        else:
            plugin.update(st.sqp_dict())
            opti.solver("sqpmethod", plugin)
        self.opti = opti
        self._budget = float(prob.delta)
        self._margin = float(prob.mode_margin)
        self._set_parameters(np.array(prob.start), np.array(prob.target), prob.beta, 0.0)

    @property
    def _stagewise(self) -> StagewiseNLP | None:
        """The stagewise node of the default transcription (None for the others)."""
        return getattr(self.transcription, "nlp", None)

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
        s0 = as_state("start", prob.start if start is None else start, ds)
        tg = as_state("target", prob.target if target is None else target, ds)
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
            self._start_prob(as_state("start", start, self.problem.state_dim), self._margin)
        )

    def _violation(self, ev: dict, actions: np.ndarray, level: float | np.ndarray) -> float:
        return plan_violation(self.problem, ev, actions, level, self._budget)

    def _warm_optimizer(self) -> TrajectoryOptimizer:
        """The greedy problem at the warm-start tolerances (self without warm_start_tol)."""
        st = self.settings
        if st.warm_start_tol is None:
            return self
        if self._warm is None:
            changes = dict(
                tol=st.warm_start_tol, max_iter=st.warm_start_max_iter, acceptable_iter=0
            )
            if self.transcription.warm_start_constr_viol_tol is not None:
                changes["constr_viol_tol"] = self.transcription.warm_start_constr_viol_tol
            greedy = self.problem.with_(strategy="greedy", beta=0.0)
            self._warm = type(self)(self.model, greedy, st.with_(**changes))
        return self._warm

    def _guess_context(self) -> GuessContext:
        """What the §5.1 warm start (:mod:`.warm_start`) needs of this optimizer."""

        def violation(actions: np.ndarray, s0: np.ndarray, tg: np.ndarray, level: Any) -> float:
            return self._violation(self.evaluate(actions, s0, tg), actions, level)

        def greedy_solve(s0: np.ndarray, fake: np.ndarray, guess: np.ndarray) -> tuple:
            actions, stats, _ = self._warm_optimizer()._run(
                s0, fake, 0.0, 0.0, guess, deadline=self._deadline
            )
            return actions, stats

        return GuessContext(self.problem, self.settings, self._clip, violation, greedy_solve)

    @property
    def previous(self) -> OCPResult | None:
        """The last result returned by :meth:`solve` (the next solve's default guess)."""
        return self._previous

    def _constraint_blocks(self) -> list[int]:
        """Rows per step of each block of this NLP's constraints, in the order they are
        posed (:func:`.nlp_parts.constraint_blocks`, after multiple shooting's defects)."""
        return self.transcription.multiplier_blocks()

    def shifted_multipliers(self, horizon: int) -> np.ndarray | None:
        """The last solve's constraint multipliers shifted one step ahead, for a problem of
        ``horizon`` steps with the same constraints (single shooting and stagewise multiple
        shooting; None if unavailable): :func:`moderl_ocp.ocp.multipliers.shift_multipliers`."""
        if not self.transcription.shifts_multipliers:
            return None
        return shift_multipliers(
            self._previous_lam_g, self._constraint_blocks(), self.problem.horizon, horizon
        )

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
        self.transcription.set_initial(self.opti, s0, guess)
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
            stats["return_status"], stats["success"] = TIME_LIMIT_STATUS, False
        return actions, stats, lam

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
        s0 = as_state("start", prob.start if start is None else start, prob.state_dim)
        tg = as_state("target", prob.target if target is None else target, prob.state_dim)
        check_solve_inputs(prob, s0, tg, lam_g, self.opti.ng)
        b = prob.beta if beta is None else validate_beta(beta)
        level, budget = self._levels(s0, delta, probability_level, risk_budget, mode_margin)
        limit = self.settings.max_cpu_time
        self._deadline = None if limit is None else time.process_time() + float(limit)
        timings: list[float] = []
        previous = None if self._previous is None else (self._previous, self._previous_lam_g)
        guess, source, lam_g, extra = initial_guess_for(
            self._guess_context(), s0, tg, level, initial_guess, lam_g, previous, repair_guess,
            timings,
        )  # fmt: skip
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
            actions=actions, means=ev["means"], covariances=ev["covariances"],
            mode_probs=ev["mode_probs"], objective=ev["objective"], cost=ev["cost"],
            entropy=ev["entropy"], entropy_kind=prob.entropy_kind, beta=b,
            probability_level=float(level.min()),
            risk_budget=budget if prob.risk == "episode" else None,
            status=status, success=success, iterations=int(stats.get("iter_count", 0)),
            solve_time_s=time.perf_counter() - t_start,
            solver_time_s=float(stats["t_wall_solve"]), max_violation=ev["max_violation"],
            warm_start=source,
            stats={**plain_stats(stats), **extra, "warm_start_times_s": timings,
                   "objective_scale": self.objective_scale},
        )  # fmt: skip
        self._previous = result
        self._previous_lam_g = lam
        return result

    def _levels(
        self, s0: np.ndarray, delta: Any, probability_level: Any, risk_budget: Any, margin: Any
    ) -> tuple[np.ndarray, float]:
        """(per-step levels (T,), summed-risk budget) of one solve, checked; sets the
        budget and margin parameters. Raises ValueError when s0 is already below the level."""
        prob = self.problem
        d, level, self._budget = levels_and_budget(prob, delta, probability_level, risk_budget)
        if margin is not None:
            self._margin = mode_margin_value(margin, prob)
        p0 = self.start_probability(s0) if prob.constrained else None
        return start_checked_levels(prob, s0, level, d, p0), self._budget

    def _result_parts(
        self, actions: np.ndarray, s0: np.ndarray, tg: np.ndarray, level: np.ndarray, beta: float
    ) -> dict[str, Any]:
        ev = self.evaluate(actions, s0, tg)
        ev["max_violation"] = self._violation(ev, actions, level)
        ev["objective"] = ev["cost"] - beta * ev["entropy"]
        if not np.isfinite(ev["objective"]):
            ev["objective"] = float("inf")
        return ev
