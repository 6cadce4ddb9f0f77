"""Solver-agnostic description of the mode-constrained trajectory problem (paper Eq. 16-18).

Nothing in here knows about CasADi: an :class:`OCPProblem` is plain, validated data that
can be written to JSON and rendered by any solver (the IPOPT transcription in
:mod:`moderl_ocp.ocp.transcription`, or another OCP tool through the export). Its checks
live in :mod:`moderl_ocp.ocp.problem_checks`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from moderl_ocp.envs.task import ArrayViews
from moderl_ocp.ocp.problem_checks import (  # noqa: F401  (check_horizon, validate_*: re-exported)
    check_horizon,
    check_problem,
    validate_beta,
    validate_delta,
)
from moderl_ocp.words import (  # noqa: F401  (re-exported)
    MODE_PROBABILITY_VARIANTS,
    RISKS,
    STRATEGIES,
    ModeProbabilityVariant,
    Risk,
    Strategy,
)

if TYPE_CHECKING:
    from moderl_ocp.envs.scenario import Scenario
    from moderl_ocp.envs.task import Task


#: Which entropy (``gating_entropy(kind=...)``) each strategy maximises; None = no exploration.
ENTROPY_KIND: dict[str, str | None] = {
    "greedy": None,
    "greedy_constrained": None,
    "moderl": "joint",
    "myopic": "myopic",
    "aleatoric": "aleatoric",
}

#: Whether each strategy imposes the δ-mode constraint.
CONSTRAINED: dict[str, bool] = {
    "greedy": False,
    "greedy_constrained": True,
    "moderl": True,
    "myopic": True,
    "aleatoric": True,
}


#: The state margin and back-off of a scenario's problem (:meth:`OCPProblem.from_task`
#: and the agent's defaults): the plan's means keep 0.1 plus two predicted standard
#: deviations from the domain edge, where the environment ends an episode.
SCENARIO_STATE_MARGIN = 0.1
SCENARIO_STATE_BACKOFF = 2.0


@dataclass(frozen=True)
class OCPProblem(ArrayViews):
    """One mode-constrained trajectory optimisation problem (paper Eq. 18).

    Minimise over the actions a_0..a_{T-1} (all expectations under the moment-matched
    state distributions N(μ_t, Σ_t) of the desired mode's GP, μ_0 = s0, Σ_0 = 0)::

        Σ_{t=0}^{T-1} [(μ_t − s_f)ᵀQ(μ_t − s_f) + tr(QΣ_t) + a_tᵀRa_t]
            + (μ_T − s_f)ᵀH(μ_T − s_f) + tr(HΣ_T)  −  β · exploration
        s.t.  Pr(α_t = k* | s0, a_{0:t}) ≥ 1 − δ_t,  t = 1..T,
              action_low ≤ a_t ≤ action_high,
              state_low + m + z·σ_t ≤ μ_t ≤ state_high − m − z·σ_t  (if state bounds are set),

    with δ_t = δ (``risk="per_step"``, the paper) or δ/T (``risk="joint"``, Bonferroni: the
    whole trajectory then stays in mode k* with probability ≥ 1 − δ under the model).
    ``risk="episode"`` adds one union bound, Σ_{t=1..T} (1 − Pr(α_t = k*)) ≤ b, to the
    per-step constraints and lets the optimiser allocate the risk over the steps (Ono &
    Williams' risk allocation). With the default budget b = δ the per-step bounds are
    implied, and under the model the whole trajectory stays in mode k* with probability
    ≥ 1 − δ (exactly so with the ``integrated`` mode probability, which is the marginal
    Pr(α_t = k*) under the state distribution). A larger budget (the agent's closed-loop
    calibration, ``solve(risk_budget=...)``) keeps every step at 1 − δ.
    The cost part is exactly the expected negative return of the environment's reward
    (paper Eq. 33), so ``result.cost`` can be compared with rollouts.

    Attributes:
        start: (Ds,) start state s0.
        target: (Ds,) target state s_f.
        action_low: (Du,) lower control bounds.
        action_high: (Du,) upper control bounds (each ≥ the lower bound).
        horizon: number of steps 1 ≤ T ≤ 200 (paper: 15; ``checks.MAX_HORIZON``).
        Q: (Ds,Ds) state weight, symmetric PSD; a scalar or a diagonal is accepted (default I).
        R: (Du,Du) control weight, symmetric positive definite (default I).
        H: (Ds,Ds) terminal weight, symmetric PSD (default 100 I).
        delta: constraint level δ ∈ (0, 1) (paper: 0.3).
        beta: exploration weight β ≥ 0 (paper: 10 initially, decayed).
        strategy: ``greedy`` (no constraint, no exploration), ``greedy_constrained``,
            ``moderl`` (constraint + joint gating entropy over s_0..s_T), ``myopic``
            (constraint + mean of marginal gating entropies) or ``aleatoric``
            (constraint + entropy of the mode indicator).
        risk: ``per_step`` (1 − δ at every step, paper Eq. 18b), ``joint``
            (1 − δ/T at every step) or ``episode`` (Σ_t (1 − p_t) ≤ δ, one constraint; see
            docs/ocp.md for what it promises).
        mode_probability: which mode-probability expression to constrain:
            ``paper`` (Eq. 18b, gating GP at the state mean) or ``integrated`` (also
            integrates over the state uncertainty); see :mod:`moderl_ocp.export`.
        desired_mode: the mode k* to stay in (must match the model's).
        state_low: (Ds,) lower bounds on the predicted state means μ_1..μ_T, or None for
            none (``from_task`` uses the scenario's domain, which the environment
            terminates on leaving; this keeps exploration inside it). With bounds, the
            start and the target must lie inside [state_low, state_high].
        state_high: (Ds,) upper bounds on the means, or None.
        state_margin: a fixed back-off m ≥ 0 from the state bounds (it absorbs model error
            on the executed trajectory): low + m ≤ μ_t ≤ high − m (``from_task``: 0.1).
        mode_margin: a margin r ≥ 0 (state units) on the mode constraint: the probability
            integrates over N(μ_t, Σ_t + r² I), as if the state were r less certain. Near a
            learned boundary (where h varies) this keeps the plan away from it; far from
            all data (h flat at its prior) it changes nothing. Needs
            ``mode_probability="integrated"``. 0 (default): none.
        initial_width: half-width of the initial region S0 = s0 ± width (the scenario's,
            via :meth:`from_task`; paper: 1): the §5.1 warm start's fake targets lie in it.
        terminal_delta: if set, the plan's final state is held to Pr(α_T = k*) ≥ 1 −
            ``terminal_delta`` (when that is tighter than its per-step level). The terminal
            cost pulls s_T towards the target, and so onto the learned boundary, episode
            after episode; a tighter level there leaves the risk budget to the states
            that explore. None (default): the final state has the level of every step.
        state_backoff: a back-off z ≥ 0 in predicted standard deviations, so that
            low + m + z·σ_t ≤ μ_t ≤ high − m − z·σ_t per dimension, σ_t = sqrt(diag Σ_t);
            z = 2 keeps each coordinate inside with probability ≳ 97.7 % under the model
            (``from_task``: 2.0).
    """

    start: tuple[float, ...]
    target: tuple[float, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    horizon: int = 15
    Q: Any = None
    R: Any = None
    H: Any = None
    delta: float = 0.3
    beta: float = 0.0
    strategy: Strategy = "moderl"
    risk: Risk = "per_step"
    mode_probability: ModeProbabilityVariant = "paper"
    desired_mode: int = 0
    state_low: tuple[float, ...] | None = None
    state_high: tuple[float, ...] | None = None
    state_margin: float = 0.0
    state_backoff: float = 0.0
    mode_margin: float = 0.0
    terminal_delta: float | None = None
    initial_width: float = 1.0

    def __post_init__(self) -> None:
        check_problem(self)

    # ------------------------------------------------------------------ views
    # state_dim, action_dim and Q/R/H_matrix come from ArrayViews
    @property
    def constrained(self) -> bool:
        """Whether the strategy imposes the δ-mode constraint."""
        return CONSTRAINED[self.strategy]

    @property
    def entropy_kind(self) -> str | None:
        """``joint``/``myopic``/``aleatoric`` for the exploring strategies, else None."""
        return ENTROPY_KIND[self.strategy]

    @property
    def probability_level(self) -> float:
        """The per-step lower bound 1 − δ (per_step, episode) or 1 − δ/T (joint)."""
        return constraint_level(self.delta, self.horizon, self.risk)

    @property
    def risk_budget(self) -> float | None:
        """The bound on Σ_t (1 − p_t) (``episode``: δ), or None for the per-step risks."""
        return self.delta if self.risk == "episode" else None

    def with_(self, **changes: Any) -> OCPProblem:
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description (matrices as nested lists)."""
        d = asdict(self)
        for k in ("start", "target", "action_low", "action_high"):
            d[k] = list(d[k])
        for k in ("Q", "R", "H"):
            d[k] = [list(r) for r in d[k]]
        for k in ("state_low", "state_high"):
            d[k] = None if d[k] is None else list(d[k])
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OCPProblem:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)

    @classmethod
    def from_task(cls, task: Task | Scenario, **overrides: Any) -> OCPProblem:
        """The problem of a :class:`moderl_ocp.envs.Task` (or of a quadcopter
        :class:`moderl_ocp.envs.Scenario`, which carries one): start, target, bounds,
        weights, horizon, desired mode; keyword arguments override any field."""
        fields: dict[str, Any] = dict(
            start=task.start,
            target=task.target,
            action_low=task.action_low,
            action_high=task.action_high,
            horizon=task.horizon,
            Q=task.Q_matrix,
            R=task.R_matrix,
            H=task.H_matrix,
            desired_mode=task.desired_mode,
            state_low=task.domain_low,
            state_high=task.domain_high,
            state_margin=SCENARIO_STATE_MARGIN,
            state_backoff=SCENARIO_STATE_BACKOFF,
            initial_width=task.initial_width,
        )
        fields.update(overrides)
        return cls(**fields)

    @classmethod
    def from_scenario(cls, scenario: Task | Scenario, **overrides: Any) -> OCPProblem:
        """The old name of :meth:`from_task` (kept for scripts): the same problem."""
        return cls.from_task(scenario, **overrides)


def constraint_level(delta: float, horizon: int, risk: str) -> float:
    """Per-step lower bound on Pr(α_t = k*): 1 − δ (per_step and episode, where it caps
    each step while the summed-risk constraint carries the episode) or 1 − δ/T (joint)."""
    return 1.0 - (delta / horizon if risk == "joint" else delta)


#: How far below the start state's own Pr(α = k*) a recovery plans (``MPCSettings``'s default).
RECOVERY_MARGIN = 1e-3


def recovery_levels(
    level: float, start_probability: float, horizon: int, margin: float = RECOVERY_MARGIN,
    steps: int | None = None,
) -> np.ndarray | None:  # fmt: skip
    """The per-step levels (horizon,) of a solve whose start state is already below the
    per-step ``level`` (the recovery of the MPC and of the agent's open-loop plan):
    max(Pr(α = k* | s0) − ``margin``, 0) for the first ``steps`` steps (None: all of them)
    and ``level`` after them; None when the start is not below ``level`` (no recovery)."""
    if start_probability >= level:
        return None
    out = np.full(horizon, float(level))
    out[: steps or horizon] = max(start_probability - margin, 0.0)
    return out
