"""Solver-agnostic description of the mode-constrained trajectory problem (paper Eq. 16-18).

Nothing in here knows about CasADi: an :class:`OCPProblem` is plain, validated data that
can be written to JSON and rendered by any solver (the IPOPT transcription in
:mod:`moderl_ocp.ocp.transcription`, or SciPy SLSQP in :mod:`moderl_ocp.ocp.slsqp`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import numpy as np

from moderl_ocp.checks import MAX_HORIZON, finite_number, finite_vector, in_box, is_number
from moderl_ocp.words import MODE_PROBABILITY_VARIANTS

Strategy = Literal["greedy", "greedy_constrained", "moderl", "myopic", "aleatoric"]
Risk = Literal["per_step", "joint", "episode"]
ModeProbabilityVariant = Literal["paper", "integrated"]

from moderl_ocp.words import RISKS, STRATEGIES  # noqa: E402  (re-exported)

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


def _vector(name: str, value: Any, size: int | None = None) -> tuple[float, ...]:
    return tuple(float(v) for v in finite_vector(f"OCPProblem.{name}", value, size))


#: The state margin and back-off of a scenario's problem (:meth:`OCPProblem.from_scenario`
#: and the agent's defaults): the plan's means keep 0.1 plus two predicted standard
#: deviations from the domain edge, where the environment ends an episode.
SCENARIO_STATE_MARGIN = 0.1
SCENARIO_STATE_BACKOFF = 2.0

#: Largest magnitude of a weight-matrix entry: beyond it, T·eᵀQe overflows float64 for
#: states of ordinary size and the objective scaling degenerates.
MAX_WEIGHT = 1e12


def _matrix(name: str, value: Any, size: int, definite: bool) -> tuple[tuple[float, ...], ...]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(
            f"OCPProblem.{name} must be a scalar, a diagonal of {size} or ({size},{size}); "
            f"got shape {arr.shape}"
        )
    if not np.isfinite(arr).all() or not np.allclose(arr, arr.T):
        raise ValueError(f"OCPProblem.{name} must be finite and symmetric; got {arr.tolist()}")
    if np.abs(arr).max() > MAX_WEIGHT:
        raise ValueError(
            f"OCPProblem.{name} entries must be at most {MAX_WEIGHT:g} in magnitude (larger "
            f"weights overflow the cost); got {np.abs(arr).max():g}"
        )
    eig = np.linalg.eigvalsh(arr).min()
    if (definite and eig <= 0) or eig < -1e-12:
        kind = "positive definite" if definite else "positive semi-definite"
        raise ValueError(f"OCPProblem.{name} must be {kind}; got {arr.tolist()}")
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True)
class OCPProblem:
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
            none (``from_scenario`` uses the scenario's domain, which the environment
            terminates on leaving; this keeps exploration inside it). With bounds, the
            start and the target must lie inside [state_low, state_high].
        state_high: (Ds,) upper bounds on the means, or None.
        state_margin: a fixed back-off m ≥ 0 from the state bounds (it absorbs model error
            on the executed trajectory): low + m ≤ μ_t ≤ high − m (``from_scenario``: 0.1).
        mode_margin: a margin r ≥ 0 (state units) on the mode constraint: the probability
            integrates over N(μ_t, Σ_t + r² I), as if the state were r less certain. Near a
            learned boundary (where h varies) this keeps the plan away from it; far from
            all data (h flat at its prior) it changes nothing. Needs
            ``mode_probability="integrated"``. 0 (default): none.
        initial_width: half-width of the initial region S0 = s0 ± width (the scenario's,
            via :meth:`from_scenario`; paper: 1): the §5.1 warm start's fake targets lie in it.
        terminal_delta: if set, the plan's final state is held to Pr(α_T = k*) ≥ 1 −
            ``terminal_delta`` (when that is tighter than its per-step level). The terminal
            cost pulls s_T towards the target, and so onto the learned boundary, episode
            after episode; a tighter level there leaves the risk budget to the states
            that explore. None (default): the final state has the level of every step.
        state_backoff: a back-off z ≥ 0 in predicted standard deviations, so that
            low + m + z·σ_t ≤ μ_t ≤ high − m − z·σ_t per dimension, σ_t = sqrt(diag Σ_t);
            z = 2 keeps each coordinate inside with probability ≳ 97.7 % under the model
            (``from_scenario``: 2.0).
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
        set_ = object.__setattr__
        set_(self, "start", _vector("start", self.start))
        ds = len(self.start)
        set_(self, "target", _vector("target", self.target, ds))
        set_(self, "action_low", _vector("action_low", self.action_low))
        du = len(self.action_low)
        set_(self, "action_high", _vector("action_high", self.action_high, du))
        lo, hi = np.array(self.action_low), np.array(self.action_high)
        if np.any(lo > hi):
            raise ValueError(
                f"OCPProblem.action_low {self.action_low} must be <= action_high "
                f"{self.action_high} element-wise"
            )
        if (
            not is_number(self.horizon)
            or not math.isfinite(self.horizon)
            or int(self.horizon) != self.horizon
            or self.horizon < 1
        ):
            raise ValueError(f"OCPProblem.horizon must be an integer >= 1; got {self.horizon!r}")
        check_horizon(self.horizon)
        set_(self, "horizon", int(self.horizon))
        set_(self, "Q", _matrix("Q", 1.0 if self.Q is None else self.Q, ds, definite=False))
        set_(self, "R", _matrix("R", 1.0 if self.R is None else self.R, du, definite=True))
        set_(self, "H", _matrix("H", 100.0 if self.H is None else self.H, ds, definite=False))
        validate_delta(self.delta)
        if self.terminal_delta is not None:
            set_(self, "terminal_delta", validate_delta(self.terminal_delta))
        validate_beta(self.beta)
        set_(self, "delta", float(self.delta))
        set_(self, "beta", float(self.beta))
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"OCPProblem.strategy must be one of {STRATEGIES}; got {self.strategy!r}"
            )
        if self.risk not in RISKS:
            raise ValueError(f"OCPProblem.risk must be one of {RISKS}; got {self.risk!r}")
        if self.mode_probability not in MODE_PROBABILITY_VARIANTS:
            raise ValueError(
                f"OCPProblem.mode_probability must be one of {MODE_PROBABILITY_VARIANTS}; "
                f"got {self.mode_probability!r}"
            )
        if (
            not is_number(self.desired_mode)
            or not math.isfinite(self.desired_mode)
            or int(self.desired_mode) != self.desired_mode
            or self.desired_mode < 0
        ):
            raise ValueError(
                f"OCPProblem.desired_mode must be an integer >= 0; got {self.desired_mode!r}"
            )
        set_(self, "desired_mode", int(self.desired_mode))
        if (self.state_low is None) != (self.state_high is None):
            raise ValueError(
                "OCPProblem.state_low and state_high must be given together or not at all"
            )
        if self.state_low is not None:
            set_(self, "state_low", _vector("state_low", self.state_low, ds))
            set_(self, "state_high", _vector("state_high", self.state_high, ds))
            if np.any(np.array(self.state_low) >= np.array(self.state_high)):
                raise ValueError(
                    f"OCPProblem.state_low {self.state_low} must be < state_high {self.state_high}"
                )
        if self.state_low is not None:  # a start or target outside the domain is a mistake
            in_box("OCPProblem.start", self.start, self.state_low, self.state_high)
            in_box("OCPProblem.target", self.target, self.state_low, self.state_high)
        finite_number("OCPProblem.initial_width", self.initial_width, low=0, low_open=True)
        set_(self, "initial_width", float(self.initial_width))
        e0 = np.array(self.start) - np.array(self.target)
        with np.errstate(over="ignore", invalid="ignore"):
            cost0 = self.horizon * float(e0 @ np.array(self.Q) @ e0) + float(
                e0 @ np.array(self.H) @ e0
            )
        if not math.isfinite(cost0):
            raise ValueError(
                "OCPProblem: the cost of standing still, T·eᵀQe + eᵀHe with e = start − target, "
                f"overflows float64 (start {list(self.start)}, target {list(self.target)}); "
                "rescale the states or the weights"
            )
        for name in ("state_margin", "state_backoff", "mode_margin"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"OCPProblem.{name} must be a number >= 0; got {value!r}")
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"OCPProblem.{name} must be a finite number >= 0; got {value!r}")
            set_(self, name, float(value))
        if self.mode_margin > 0 and self.mode_probability != "integrated":
            raise ValueError(
                f"OCPProblem.mode_margin={self.mode_margin} needs mode_probability='integrated' "
                f"(the 'paper' variant ignores the state distribution); got {self.mode_probability!r}"
            )
        if self.state_low is not None:
            width = np.array(self.state_high) - np.array(self.state_low)
            if np.any(2 * self.state_margin >= width):
                raise ValueError(
                    f"OCPProblem.state_margin {self.state_margin} leaves no room between "
                    f"state_low {self.state_low} and state_high {self.state_high}; it must be "
                    f"< {float(width.min()) / 2}"
                )

    # ------------------------------------------------------------------ views
    @property
    def state_dim(self) -> int:
        """Ds."""
        return len(self.start)

    @property
    def action_dim(self) -> int:
        """Du."""
        return len(self.action_low)

    @property
    def Q_matrix(self) -> np.ndarray:
        """(Ds, Ds) state weight."""
        return np.array(self.Q)

    @property
    def R_matrix(self) -> np.ndarray:
        """(Du, Du) control weight."""
        return np.array(self.R)

    @property
    def H_matrix(self) -> np.ndarray:
        """(Ds, Ds) terminal weight."""
        return np.array(self.H)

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
    def from_scenario(cls, scenario: Any, **overrides: Any) -> OCPProblem:
        """The problem of a :class:`moderl_ocp.envs.Scenario` (start, target, bounds,
        weights, horizon, desired mode); keyword arguments override any field."""
        fields: dict[str, Any] = dict(
            start=scenario.start,
            target=scenario.target,
            action_low=scenario.action_low,
            action_high=scenario.action_high,
            horizon=scenario.horizon,
            Q=scenario.Q_matrix,
            R=scenario.R_matrix,
            H=scenario.H_matrix,
            desired_mode=scenario.desired_mode,
            state_low=scenario.domain_low,
            state_high=scenario.domain_high,
            state_margin=SCENARIO_STATE_MARGIN,
            state_backoff=SCENARIO_STATE_BACKOFF,
            initial_width=scenario.initial_width,
        )
        fields.update(overrides)
        return cls(**fields)


def check_horizon(horizon: int) -> None:
    """ValueError when the horizon exceeds :data:`moderl_ocp.checks.MAX_HORIZON`."""
    if horizon > MAX_HORIZON:
        raise ValueError(
            f"OCPProblem.horizon must be <= {MAX_HORIZON}; got {horizon}: the NLP's memory and "
            "derivative cost grow with T (single shooting as T², T = 1000 ran out of memory); "
            "the paper uses 15"
        )


def validate_delta(delta: Any) -> float:
    """δ as a float, or a ValueError unless 0 < δ < 1."""
    try:
        d = float(delta)
    except (TypeError, ValueError) as err:
        raise TypeError(f"delta must be a number in (0, 1); got {delta!r}") from err
    if not (0.0 < d < 1.0):
        raise ValueError(f"delta must lie in the open interval (0, 1); got {delta!r}")
    return d


def validate_beta(beta: Any) -> float:
    """β as a float, or a ValueError unless β ≥ 0 and finite."""
    try:
        b = float(beta)
    except (TypeError, ValueError) as err:
        raise TypeError(f"beta must be a number >= 0; got {beta!r}") from err
    if not (math.isfinite(b) and b >= 0.0):
        raise ValueError(f"beta must be a finite number >= 0; got {beta!r}")
    return b


def constraint_level(delta: float, horizon: int, risk: str) -> float:
    """Per-step lower bound on Pr(α_t = k*): 1 − δ (per_step and episode, where it caps
    each step while the summed-risk constraint carries the episode) or 1 − δ/T (joint)."""
    return 1.0 - (delta / horizon if risk == "joint" else delta)
