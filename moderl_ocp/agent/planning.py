"""The agent's planner: builds the strategy's trajectory problem from a model snapshot,
solves it warm-started, and turns a failed solve into a usable (or explicitly unusable) plan."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from moderl_ocp.agent.decisions import steers_to_frontier
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.envs import Scenario, Task
from moderl_ocp.ocp.result import OCPResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Plan:
    """What the agent executes and records for one episode: the solver's record and what
    the agent adds to it.

    Attributes:
        result: the kept solve's :class:`~moderl_ocp.ocp.OCPResult` (actions, predicted
            means, covariances and mode probabilities, status, success, iterations,
            entropy, violation, summed risk, objective, warm start); a held episode's is a
            record of no solve (:func:`~moderl_ocp.agent.guards.held_plan`).
        usable: the solve succeeded, so the plan becomes the next episode's warm start.
        target: the state the plan steered to when it was not the task's target (the
            frontier point of ``explore_target="frontier"``), else None.
    """

    result: OCPResult
    usable: bool
    target: tuple[float, ...] | None = None


class Planner:
    """Solves one episode's problem per :class:`AgentSettings` (strategy, δ, β, variant)."""

    def __init__(self, task: Task | Scenario, settings: AgentSettings) -> None:
        self.task = task
        self.settings = settings
        self._last: tuple[object, object] | None = None  # (snapshot, its optimizer)
        #: (N, Ds) states every plan keeps clear of with ``plan.violation_marks`` (the loop
        #: sets them before each episode's planning)
        self.marks: np.ndarray | None = None

    def _problem(self, beta: float, delta: float, margin: float | None = None, **changes):
        from moderl_ocp.ocp import OCPProblem

        margin = self.settings.plan.mode_margin if margin is None else margin
        kw = dict(
            strategy=self.settings.run.strategy, delta=delta, beta=beta, risk=self.settings.plan.risk,
            mode_probability=self.settings.plan.mode_probability,
            state_margin=self.settings.plan.state_margin, state_backoff=self.settings.plan.state_backoff,
            terminal_delta=self.settings.experimental.terminal_delta, mode_margin=margin,
        )  # fmt: skip
        return OCPProblem.from_task(self.task, **{**kw, **changes})

    def _optimizer(
        self, snapshot, beta: float, delta: float, margin: float | None = None,
        pessimism: float | None = None, **changes,
    ):  # fmt: skip
        from moderl_ocp.ocp import ModelFunctions, TrajectoryOptimizer

        model = ModelFunctions.from_snapshot(
            snapshot,
            mode_probability=self.settings.plan.mode_probability,
            pessimism=self.settings.experimental.mode_pessimism if pessimism is None else pessimism,
        )
        length = self.settings.plan.violation_marks
        if length is not None and self.marks is not None and len(self.marks):
            model = model.with_marks(self.marks, length, self.task.mode_axes)
        return TrajectoryOptimizer(model, self._problem(beta, delta, margin, **changes))

    def frontier_target(self, snapshot, delta: float, margin: float | None = None):
        """``explore_target="frontier"``: the first state of the optimistic route to the
        target whose mode probability, under the episode's model and margin, is below the
        episode's level 1 − δ; None when the whole route is above it or the route's solve
        fails (then the plan steers to the target). The route is greedy, with every state
        at Pr(α = k*) ≥ ``frontier_level``: it passes unexplored states (at the prior ½)
        and avoids what the model believes turbulent."""
        from moderl_ocp.ocp.problem import constraint_level

        s = self.settings
        opt = self._optimizer(
            snapshot, 0.0, 1.0 - s.experimental.frontier_level, margin, pessimism=0.0,
            strategy="greedy_constrained", risk="per_step", terminal_delta=None,
        )  # fmt: skip
        route = opt.solve(probability_level=self._recovery_level(opt, opt.problem.delta))
        if not route.success:
            log.info("the optimistic route failed (%s): steering to the target", route.status)
            return None
        explore = self._optimizer(snapshot, 0.0, delta, margin)
        probs = np.asarray(explore.evaluate(route.actions)["mode_probs"])
        level = constraint_level(delta, explore.problem.horizon, s.plan.risk)
        outside = np.nonzero(probs[1:] < level - 1e-6)[0]
        if len(outside) == 0:
            return None
        goal = np.asarray(route.means)[1 + outside[0]]
        log.info("frontier target %s (step %d of the optimistic route)", goal, 1 + outside[0])
        return tuple(float(x) for x in goal)

    def plan(
        self,
        snapshot,
        *,
        beta: float,
        delta: float,
        warm_start=None,
        risk_budget=None,
        margin: float | None = None,
        both_starts: bool = False,
        refuse_unsafe_start: bool = False,
    ) -> Plan | None:
        """Solve from s0; ``warm_start`` is the last successful (T, Du) plan or None;
        ``risk_budget`` is the summed-risk budget of ``risk="episode"`` (None: δ);
        ``margin`` the mode margin r (None: ``AgentSettings.plan.mode_margin``).

        With a warm start, IPOPT starts from it as it is (under the retrained model it is
        often slightly infeasible, and IPOPT recovers from there better than from the §5.1
        fake-target repair). If that solve fails, or always with ``both_starts``, the §5.1
        warm start is tried too and the better result is kept (feasible first, then
        successful, then lower objective).

        When the retrained model puts the start below the level, the episode is planned at
        the start's own probability (the MPC's recovery), or, with ``refuse_unsafe_start``,
        not at all: None is returned.
        """
        target = None
        if steers_to_frontier(self.settings, beta):
            target = self.frontier_target(snapshot, delta, margin)
        changes = {} if target is None else {"target": target}
        opt = self._optimizer(snapshot, beta, delta, margin, **changes)
        self._last = (snapshot, opt)
        tol = 1e-4
        level = self._recovery_level(opt, delta)
        if level is not None and refuse_unsafe_start:
            log.warning("the start is below the level under the retrained model: no plan")
            return None
        kw = {"risk_budget": risk_budget, "probability_level": level}

        def rank(r) -> tuple:
            return (r.max_violation > tol, not r.success, r.objective)

        if warm_start is None:
            result = opt.solve(**kw)
        else:
            guess = np.asarray(warm_start, dtype=float)
            result = opt.solve(initial_guess=guess, repair_guess=False, **kw)
            if both_starts or not result.success:
                log.info("solve from the previous plan ended %s (objective %.4g); trying the "
                         "§5.1 warm start", result.status, result.objective)  # fmt: skip
                opt.reset()
                result = min(result, opt.solve(**kw), key=rank)
        usable = bool(result.success)
        if not usable:
            log.warning(
                "solver status %s (constraint violation %.2e): executing the best iterate, "
                "keeping the previous plan as the next warm start", result.status,
                result.max_violation,
            )  # fmt: skip
        return Plan(result=result, usable=usable, target=target)

    def reachable_plan(self, snapshot, levels, warm_start=None) -> Plan | None:
        """``exploit_when_reachable``: the plan at the exploit ``levels`` (an
        :class:`~moderl_ocp.agent.decisions.EpisodeLevels`, β = 0) when it is feasible and its
        predicted final state lies within ``solved_distance`` of the target; else None
        (the episode explores)."""
        plan = self.plan(
            snapshot, warm_start=warm_start, both_starts=True, beta=0.0, delta=levels.delta,
            risk_budget=levels.budget, margin=levels.margin,
            refuse_unsafe_start=self.settings.guard.footing_guard,
        )  # fmt: skip
        if plan is None or not plan.result.success or plan.result.max_violation > 1e-4:
            return None
        miss = float(np.linalg.norm(plan.result.means[-1] - np.asarray(self.task.target)))
        if miss > self.settings.run.solved_distance:
            return None
        log.info("a plan at the exploit level reaches the target (%.3f): exploiting", miss)
        return plan

    @staticmethod
    def _recovery_level(opt, delta: float) -> np.ndarray | None:
        """None, or the lowered per-step levels when the retrained model already puts the
        start state below the episode's level (the MPC's recovery, for the open-loop plan:
        :func:`~moderl_ocp.ocp.problem.recovery_levels`), so that the episode is planned,
        not aborted."""
        from moderl_ocp.ocp.problem import constraint_level, recovery_levels

        prob = opt.problem
        if not prob.constrained:
            return None
        full = constraint_level(delta, prob.horizon, prob.risk)
        p0 = opt.start_probability(prob.start)
        level = recovery_levels(full, p0, prob.horizon)
        if level is not None:
            log.warning(
                "the retrained model puts the start state at Pr(mode %d) = %.3f, below the "
                "level %.3f: this episode is planned at %.3f (the MPC's recovery)",
                prob.desired_mode, p0, full, level[0],
            )  # fmt: skip
        return level

    def mpc_policy(
        self,
        snapshot,
        plan: Plan,
        *,
        beta: float,
        delta: float,
        risk_budget=None,
        margin: float | None = None,
    ):
        """A closed-loop policy state → action that re-solves every step, warm-started by
        the open-loop plan; the horizon follows ``AgentSettings.plan.mpc_horizon``."""
        from moderl_ocp.ocp import MPC, MPCSettings

        if self._last is not None and self._last[0] is snapshot:
            opt = self._last[1]  # built by plan() for this model: reuse it
        else:
            opt = self._optimizer(snapshot, beta, delta, margin)
        settings = MPCSettings(
            horizon_mode=self.settings.plan.mpc_horizon,
            episode_length=self.task.horizon,
            scheme=self.settings.plan.mpc_scheme,
        )
        mpc = MPC(opt, settings=settings)
        mpc.reset(plan.result.actions if plan.usable else None, risk_budget=risk_budget)
        return mpc
