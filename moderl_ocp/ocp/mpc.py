"""Receding-horizon MPC on top of :class:`~moderl_ocp.ocp.transcription.TrajectoryOptimizer`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from moderl_ocp import checks
from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.problem import RECOVERY_MARGIN, OCPProblem, recovery_levels
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.rti import RTIScheme, RTISettings, check_start
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.transcription import TrajectoryOptimizer
from moderl_ocp.words import HORIZON_MODES, MPC_SCHEMES


@dataclass(frozen=True)
class MPCSettings:
    """How the MPC policy re-solves.

    Attributes:
        horizon_mode: ``receding`` (always plan ``problem.horizon`` steps ahead) or
            ``shrinking`` (plan to the episode end: T_t = episode_length − t, at least
            ``min_horizon``; one optimizer per horizon length is built and cached).
        episode_length: number of steps in an episode for ``shrinking`` (default
            ``problem.horizon``).
        min_horizon: the shortest horizon ``shrinking`` uses (≥ 1).
        recovery: when the measured state already violates the mode constraint, solve
            with the level lowered to Pr(α = k* | s) − ``recovery_margin`` for the first
            ``recovery_steps`` steps of the plan (the full level after them) instead of
            raising ``ValueError``.
        recovery_margin: see ``recovery``.
        recovery_steps: how many steps of the plan get the lowered level (≥ 1), or
            ``None`` (default): the whole horizon (1: back inside from the second step on).
        repair_guess: if True, a shifted plan that violates the constraint from the new
            state is replaced by the §5.1 fake-target warm start (IPOPT solves); if False
            (default, faster, docs/ocp.md) it is handed to IPOPT as it is.
        warm_start_multipliers: also shift the previous constraint multipliers and start
            IPOPT from them (``warm_start_init_point=yes`` and the ``warm_start_ipopt``
            options are added to the solver settings of the MPC's optimizers).
        warm_start_ipopt: the IPOPT options of ``warm_start_multipliers``.
        fill: how the shifted warm start fills its last action: ``repeat`` (the last
            planned action again) or ``zero``.
        min_risk_budget: ``risk="episode"``: the smallest summed-risk budget a re-plan is
            given once the episode's δ is (nearly) spent; such a step is marked
            ``recovered``.
        scheme: ``rti`` (default: one SQP step with zero-order uncertainty, checked
            exactly, re-solved by IPOPT on a miss; :mod:`moderl_ocp.ocp.rti`, docs/ocp.md)
            or ``ipopt`` (an IPOPT re-solve every step). Step 0 of an episode is IPOPT's.
        rti: :class:`~moderl_ocp.ocp.rti.RTISettings` of the ``rti`` scheme.
    """

    horizon_mode: Literal["receding", "shrinking"] = "receding"
    episode_length: int | None = None
    min_horizon: int = 1
    recovery: bool = True
    recovery_margin: float = RECOVERY_MARGIN
    recovery_steps: int | None = None
    repair_guess: bool = False
    warm_start_multipliers: bool = True
    warm_start_ipopt: tuple[tuple[str, Any], ...] = (
        ("warm_start_init_point", "yes"),
        ("mu_init", 1e-4),
        ("warm_start_bound_push", 1e-6),
        ("warm_start_mult_bound_push", 1e-6),
        ("warm_start_slack_bound_push", 1e-6),
    )
    fill: Literal["repeat", "zero"] = "repeat"
    min_risk_budget: float = 1e-3
    scheme: Literal["rti", "ipopt"] = "rti"
    rti: RTISettings = field(default_factory=RTISettings)

    def __post_init__(self) -> None:
        name = "MPCSettings."
        checks.choice(name + "scheme", self.scheme, MPC_SCHEMES)
        if not isinstance(self.rti, RTISettings):
            raise TypeError(f"{name}rti must be an RTISettings; got {type(self.rti).__name__}")
        checks.choice(name + "horizon_mode", self.horizon_mode, HORIZON_MODES)
        checks.choice(name + "fill", self.fill, ("repeat", "zero"))
        for field_name, optional in (("episode_length", True), ("min_horizon", False),
                                     ("recovery_steps", True)):  # fmt: skip
            value = getattr(self, field_name)
            if value is None and optional:
                continue
            if checks.is_number(value) and float(value).is_integer():
                value = int(value)  # 20.0 is accepted as 20
            try:
                v = checks.as_value_error(checks.integer, name + field_name, value, low=1)
            except ValueError as err:
                if not optional:
                    raise
                raise ValueError(str(err).replace(" must be ", " must be None or ", 1)) from None
            object.__setattr__(self, field_name, v)
        checks.as_value_error(
            checks.finite_number, name + "recovery_margin", self.recovery_margin, low=0.0,
            high=1.0, high_open=True,
        )  # fmt: skip
        checks.as_value_error(
            checks.finite_number, name + "min_risk_budget", self.min_risk_budget, low=0.0,
            high=1.0, low_open=True, high_open=True,
        )  # fmt: skip


@dataclass(frozen=True)
class MPCStep:
    """What happened at one MPC step.

    Attributes:
        t: step index within the episode (0 after ``reset``).
        state: (Ds,) the measured state.
        action: (Du,) the action returned (the plan's first action).
        horizon: the horizon solved.
        solve_time_s: wall time of the solve.
        recovered: True when the measured state violated the constraint and the level was
            lowered in this step's solve (see ``MPCSettings.recovery``), or (``risk="episode"``)
            when the plan could not keep within what was left of the episode's budget.
        result: the full :class:`OCPResult` of the step.
        committed_risk: the risk this step spends from the episode's budget: 1 − the level
            that bounded the next state (``per_step``: δ, ``joint``: δ/T), or
            (``episode``) the plan's own 1 − Pr(α_1 = k*) for the next state.
        risk_budget: ``episode``: what was left of δ when this step was solved; else None.
        marked: True when the executed plan does not meet its levels (and the other
            constraints) under exact moment matching to ``RTISettings.check_tol``, after
            the fallback (``result.stats`` of an RTI step records the check and fallback).
    """

    t: int
    state: np.ndarray
    action: np.ndarray
    horizon: int
    solve_time_s: float
    recovered: bool
    result: OCPResult
    committed_risk: float = 0.0
    risk_budget: float | None = None
    marked: bool = False


class MPC:
    """A closed-loop policy ``mpc(state) -> action`` that re-solves every step.

    Each call re-plans from the measured state, starting from the previous plan shifted by
    one step, and returns the plan's first action: by default (``scheme="rti"``) with one
    real-time SQP iteration whose plan is checked by an exact rollout and re-solved by
    IPOPT if it misses a level (:mod:`moderl_ocp.ocp.rti`); with ``scheme="ipopt"`` by a
    full IPOPT solve. The first call of an episode is an IPOPT solve (§5.1 warm start). Per-step records are in :attr:`steps` (solve times in
    :attr:`solve_times`).

    One risk budget per episode: ``risk="joint"`` bounds every state of the episode at
    1 − δ/T with T the episode length (not the shrinking horizon of the current re-plan),
    and ``risk="episode"`` hands each re-plan only what is left of δ after the risk
    already committed at the executed steps (:attr:`risk_spent`). Under the union bound,
    the risks committed over an episode then add up to at most δ.

    Works in a plain Gymnasium loop::

        mpc = MPC(problem, model)
        obs, _ = env.reset(seed=0)
        mpc.reset()
        while True:
            obs, r, terminated, truncated, info = env.step(mpc(obs))
            if terminated or truncated:
                break

    Args:
        problem: the problem (its ``start`` is only used as the default before the first
            call), or an existing :class:`TrajectoryOptimizer` (then ``model`` and
            ``solver`` are taken from it).
        model: the model functions (required unless ``problem`` is an optimizer).
        settings: :class:`MPCSettings`.
        solver: :class:`SolverSettings` for the optimizers.
    """

    def __init__(
        self,
        problem: OCPProblem | TrajectoryOptimizer,
        model: ModelFunctions | None = None,
        settings: MPCSettings | None = None,
        solver: SolverSettings | None = None,
    ) -> None:
        if isinstance(problem, TrajectoryOptimizer):
            opt = problem
            self.problem, self.model, self.solver = opt.problem, opt.model, opt.settings
            self._optimizers = {opt.problem.horizon: opt}
        else:
            if not isinstance(problem, OCPProblem):
                raise TypeError(
                    f"problem must be an OCPProblem or a TrajectoryOptimizer; got {type(problem).__name__}"
                )
            if not isinstance(model, ModelFunctions):
                raise TypeError(f"model must be a ModelFunctions; got {type(model).__name__}")
            self.problem, self.model = problem, model
            self.solver = SolverSettings() if solver is None else solver
            if self.solver.transcription == "auto":  # one transcription for all horizons
                choice = self.solver.auto_transcription(problem.horizon, problem.state_dim)
                self.solver = self.solver.with_(transcription=choice)
            self._optimizers = {}
        self.settings = MPCSettings() if settings is None else settings
        if (
            not self._optimizers
            and self.settings.warm_start_multipliers
            and self.solver.solver == "ipopt"
        ):
            extra = dict(self.settings.warm_start_ipopt)
            extra.update(self.solver.ipopt_options)
            self.solver = self.solver.with_(ipopt_options=extra)
        self.steps: list[MPCStep] = []
        self._plan: np.ndarray | None = None
        self._last: TrajectoryOptimizer | None = None
        self._t = 0
        self._spent = 0.0
        self._episode_budget: float | None = None
        self._rti = RTIScheme(self.settings.rti, self.settings.fill)
        main = self.optimizer(self.problem.horizon)  # build the main optimizer up front
        if self.settings.scheme == "rti":
            self._rti.functions(main)

    def optimizer(self, horizon: int) -> TrajectoryOptimizer:
        """The (cached) optimizer for a horizon."""
        if horizon not in self._optimizers:
            prob = (
                self.problem
                if horizon == self.problem.horizon
                else self.problem.with_(horizon=horizon)
            )
            self._optimizers[horizon] = TrajectoryOptimizer(self.model, prob, self.solver)
            if self.settings.scheme == "rti":
                self._rti.functions(self._optimizers[horizon])  # built up front
        return self._optimizers[horizon]

    def reset(
        self, plan: np.ndarray | OCPResult | None = None, risk_budget: float | None = None
    ) -> None:
        """Start a new episode: forget the plan and the step records.

        Args:
            plan: optional (T, Du) actions (or a result) to warm start the first step
                with, e.g. the open-loop solution from the start state; None → the first
                step uses the §5.1 warm start.
            risk_budget: ``risk="episode"``: the episode's total budget on the summed risk
                (default δ; the agent passes its calibrated budget).
        """
        if risk_budget is not None and not (np.isfinite(risk_budget) and risk_budget > 0):
            raise ValueError(f"risk_budget must be a finite number > 0; got {risk_budget!r}")
        self._episode_budget = None if risk_budget is None else float(risk_budget)
        self.steps = []
        self._t = 0
        self._spent = 0.0
        self._last = None
        for opt in self._optimizers.values():
            opt.reset()
        self._rti.reset()
        if isinstance(plan, OCPResult):
            plan = plan.actions
        # the first call shifts the plan by one step; prepend a dummy row to cancel that
        self._plan = None if plan is None else np.vstack([plan[:1], np.asarray(plan)])

    def _horizon(self) -> int:
        if self.settings.horizon_mode == "receding":
            return self.problem.horizon
        length = self.settings.episode_length or self.problem.horizon
        return max(self.settings.min_horizon, length - self._t)

    def _shifted(self, horizon: int) -> np.ndarray | None:
        if self._plan is None:
            return None
        plan = self._plan[1:]
        if len(plan) == 0:
            return None
        last = plan[-1] if self.settings.fill == "repeat" else np.zeros_like(plan[-1])
        while len(plan) < horizon:
            plan = np.vstack([plan, last[None]])
        return plan[:horizon]

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """The action (Du,) for the measured state (Ds,)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.shape != (self.problem.state_dim,) or not np.isfinite(s).all():
            raise ValueError(
                f"state must be a finite ({self.problem.state_dim},) vector; got {state!r}"
            )
        horizon = self._horizon()
        opt = self.optimizer(horizon)
        guess = self._shifted(horizon)
        lam = None
        if self.settings.warm_start_multipliers and guess is not None and self._last is not None:
            lam = self._last.shifted_multipliers(horizon)
        level, budget, recovered = self._risk_for_step(opt, s, horizon)
        rti = self.settings.scheme == "rti"
        t0 = time.perf_counter()
        if rti and self._rti.ready and guess is not None:
            if level is not None and not self.settings.recovery:
                check_start(opt, s, level)
            result = self._rti.step(opt, s, level, budget)
        else:
            result = opt.solve(
                start=s,
                initial_guess=guess,
                lam_g=lam,
                probability_level=level,
                risk_budget=budget,
                repair_guess=self.settings.repair_guess,
            )
            if rti:
                self._rti.start(opt, s, result)
        elapsed = time.perf_counter() - t0
        marked = bool(result.max_violation > self.settings.rti.check_tol)
        self._plan = result.actions
        self._last = opt
        action = result.actions[0].copy()
        committed = 0.0
        if self.problem.constrained:
            if budget is not None:
                committed = float(1.0 - result.mode_probs[1])
                recovered = recovered or result.max_violation > opt.settings.feasibility_tol
            else:  # the level is the promise for the next state
                committed = float(1.0 - (self._full_level() if level is None else level[0]))
        self._spent += committed
        self.steps.append(
            MPCStep(
                self._t, s, action, horizon, elapsed, recovered, result, committed, budget, marked
            )
        )
        self._t += 1
        return action

    @property
    def episode_length(self) -> int:
        """The number of steps of an episode (``MPCSettings.episode_length`` or T)."""
        return self.settings.episode_length or self.problem.horizon

    @property
    def risk_spent(self) -> float:
        """The risk committed at the steps executed so far in this episode (see ``MPCStep``)."""
        return self._spent

    def _full_level(self) -> float:
        """The per-step level of the episode: 1 − δ, or 1 − δ/T_episode for ``joint``."""
        from moderl_ocp.ocp.problem import constraint_level

        return constraint_level(self.problem.delta, self.episode_length, self.problem.risk)

    def _risk_for_step(
        self, opt: TrajectoryOptimizer, state: np.ndarray, horizon: int
    ) -> tuple[np.ndarray | None, float | None, bool]:
        """(per-step levels or None, summed-risk budget or None, recovered) for this solve."""
        prob = self.problem
        if not prob.constrained:
            return None, None, False
        budget, recovered = None, False
        if prob.risk == "episode":
            total = prob.delta if self._episode_budget is None else self._episode_budget
            left = total - self._spent
            floor = self.settings.min_risk_budget
            budget, recovered = max(left, floor), left < floor
        full = self._full_level()
        level = None
        if self.settings.recovery:
            level = recovery_levels(
                full, opt.start_probability(state), horizon, self.settings.recovery_margin,
                self.settings.recovery_steps,
            )  # fmt: skip
            recovered = recovered or level is not None
        return (np.full(horizon, full) if level is None else level), budget, recovered

    @property
    def solve_times(self) -> np.ndarray:
        """(steps,) wall time of each step's solve."""
        return np.array([st.solve_time_s for st in self.steps])

    @property
    def iterations(self) -> np.ndarray:
        """(steps,) solver iterations of each step."""
        return np.array([st.result.iterations for st in self.steps])
