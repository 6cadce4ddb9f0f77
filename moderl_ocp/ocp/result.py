"""The record a solve returns."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Fields written by :meth:`OCPResult.to_json` (the CLI's ``--json`` record) by default.
JSON_FIELDS: tuple[str, ...] = (
    "actions",
    "means",
    "mode_probs",
    "status",
    "iterations",
    "solve_time_s",
    "max_violation",
)


@dataclass(frozen=True)
class OCPResult:
    """One solution of a trajectory problem (all arrays float64, read-only copies).

    The means, covariances, mode probabilities and objective parts are always those
    of the returned actions, rolled out through the model's step function from the start
    state (also after a solver failure), so they are mutually consistent.

    Attributes:
        actions: (T, Du) the open-loop actions a_0..a_{T-1}.
        means: (T+1, Ds) predicted state means μ_0 = s0, ..., μ_T.
        covariances: (T+1, Ds, Ds) predicted state covariances Σ_0 = 0, ..., Σ_T.
        mode_probs: (T+1,) Pr(α_t = k*) for t = 0..T (t = 0 is the start state's).
        objective: cost − β · entropy (unscaled), the quantity minimised.
        cost: the expected quadratic cost (Eq. 18a without the exploration term).
        entropy: the exploration term of the problem's strategy (its kind is
            ``entropy_kind``); 0 for the greedy strategies.
        entropy_kind: ``joint``/``myopic``/``aleatoric`` or None.
        beta: the exploration weight used.
        probability_level: the per-step lower bound used (1 − δ or 1 − δ/T); with per-step
            levels (MPC recovery) the lowest of them.
        status: the solver's return status (IPOPT ``return_status``, e.g.
            ``Solve_Succeeded``), or ``Invalid_Number_Detected``-style failures.
        success: True when the solver reported success and the objective is finite (a
            non-finite one gives status ``Nonfinite_Objective``).
        iterations: solver iterations of the final solve (warm-start solves excluded).
        solve_time_s: wall time of the whole ``solve()`` call, warm start included.
        solver_time_s: wall time of the final ``opti.solve()`` call alone.
        max_violation: max over t of max(0, level − Pr(α_t = k*)) for t = 1..T (0 for
            unconstrained strategies), of the action-bound violations and, with state
            bounds, of low + m + z·σ_t ≤ μ_t ≤ high − m − z·σ_t.
        warm_start: how the initial guess was obtained: ``given``, ``previous``,
            ``fake_target`` (paper §5.1) or ``zeros``.
        stats: further solver statistics (a plain dict: ``t_wall_*`` timings, number of
            function evaluations, warm-start solves and their times).
        risk_budget: ``risk="episode"``: the bound on Σ_t (1 − p_t) this solve used
            (then ``max_violation`` counts Σ_t (1 − p_t) − budget); None otherwise.
    """

    actions: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    mode_probs: np.ndarray
    objective: float
    cost: float
    entropy: float
    entropy_kind: str | None
    beta: float
    probability_level: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    solver_time_s: float
    max_violation: float
    warm_start: str
    stats: dict[str, Any] = field(default_factory=dict)
    risk_budget: float | None = None

    def __post_init__(self) -> None:
        for name in ("actions", "means", "covariances", "mode_probs"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def horizon(self) -> int:
        """T."""
        return int(self.actions.shape[0])

    @property
    def summed_risk(self) -> float:
        """Σ_{t=1..T} (1 − Pr(α_t = k*)): the union bound on leaving mode k* under the model."""
        return float(np.sum(1.0 - self.mode_probs[1:]))

    @property
    def feasible(self) -> bool:
        """True when the mode constraint and bounds hold to 1e-6."""
        return bool(self.max_violation <= 1e-6)

    def to_dict(self, fields: tuple[str, ...] | None = None) -> dict[str, Any]:
        """A JSON-serialisable dict (arrays as nested lists) of ``fields`` (default all)."""
        names = fields if fields is not None else tuple(self.__dataclass_fields__)
        out: dict[str, Any] = {}
        for name in names:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, np.generic):
                value = value.item()
            elif name == "stats":
                value = json.loads(json.dumps(value, default=_jsonable))
            out[name] = value
        return out

    def to_json(
        self, fields: tuple[str, ...] | None = JSON_FIELDS, indent: int | None = None
    ) -> str:
        """JSON text of :meth:`to_dict` (default: the CLI's record fields)."""
        return json.dumps(self.to_dict(fields), indent=indent, default=_jsonable)

    def summary(self) -> str:
        """A few human-readable lines."""
        end = np.array2string(self.means[-1], precision=3)
        return "\n".join(
            [
                f"status: {self.status} ({self.iterations} iterations, {self.solve_time_s:.3f} s, "
                f"warm start: {self.warm_start})",
                f"objective: {self.objective:.6g} = cost {self.cost:.6g} - beta {self.beta:g} "
                f"* entropy[{self.entropy_kind}] {self.entropy:.6g}",
                f"final mean: {end}; min mode probability (t>=1): "
                f"{self.mode_probs[1:].min():.4f} (level {self.probability_level:.4f}); "
                f"summed risk {self.summed_risk:.4f}"
                + (f" (budget {self.risk_budget:.4f}); " if self.risk_budget is not None else "; ")
                + f"max violation: {self.max_violation:.2e}",
            ]
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
