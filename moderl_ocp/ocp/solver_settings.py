"""How a trajectory problem is transcribed and solved: :class:`SolverSettings` (documented
defaults, every IPOPT option checked before anything is built)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

#: The fields that take one of a few words, and the words each accepts.
_CHOICES: dict[str, tuple[str, ...]] = {
    "solver": ("ipopt", "sqpmethod"),
    "transcription": ("auto", "single", "multiple"),
    "hessian": ("limited-memory", "exact"),
    "derivatives": ("stagewise", "cached", "casadi"),
    "propagation": ("exact", "linearized", "mean"),
}


@dataclass(frozen=True)
class SolverSettings:
    """How the problem is transcribed and solved (documented defaults, all overridable).

    Attributes:
        solver: ``ipopt`` (interior point, the default) or ``sqpmethod`` (CasADi's SQP
            with the ``qrqp`` active-set QP solver; warm starts better).
        transcription: ``auto`` (the default: ``multiple`` for long horizons of
            low-dimensional states, T ≥ ``multiple_min_horizon`` and Ds ≤
            ``multiple_max_state_dim``, with IPOPT, L-BFGS and stagewise derivatives;
            ``single`` otherwise, so the paper's T = 15 plans are unchanged), ``single``
            (shooting over the actions only; means/covariances are
            functions of the actions, so Σ_t stays SPD) or ``multiple`` (means, Cholesky
            factors of the covariances and actions are all variables, linked by
            equality constraints; with ``derivatives="stagewise"`` the defects are
            z_{t+1} = F(z_t, a_t) in Cholesky coordinates with per-stage Jacobians, so
            ∂g is block-banded and its cost linear in T). The default was chosen by
            measurement, see docs/ocp.md ("Defaults and how cost grows").
        hessian: ``limited-memory`` (L-BFGS, IPOPT ``hessian_approximation``) or
            ``exact`` (second derivatives by CasADi AD). Chosen by measurement.
        derivatives: for single shooting: ``stagewise`` (the default: one rollout and
            one Jacobian per point, shared by f, g, ∇f and ∂g via
            :class:`moderl_ocp.ocp.rollout_callback.CachedRollout`; the Jacobian is built from the T
            per-stage Jacobians of the step, chained in numpy, so its cost is linear in T),
            ``cached`` (the same cache, but the Jacobian is CasADi's forward mode through
            the whole rollout, cost ∝ T²: the earlier default) or ``casadi``
            (plain CasADi AD on the expression graph). For multiple shooting:
            ``stagewise`` (stage functions that give CasADi their whole Jacobian, see
            :mod:`moderl_ocp.ocp.stage_functions`) or ``casadi``/``cached`` (the earlier
            form: defects on the covariances, plain AD). ``stagewise`` and ``cached``
            switch to ``casadi`` when ``jit=True``, and for single shooting also when
            ``hessian="exact"``.
        max_iter: IPOPT iteration limit.
        tol: IPOPT ``tol`` (overall optimality tolerance of the scaled NLP; with the
            objective scaled to O(1); docs/ocp.md measures 1e-4 against 1e-6).
        constr_viol_tol: IPOPT ``constr_viol_tol`` (absolute constraint violation at
            convergence); tight so that the mode constraint holds to ≤ 1e-6.
        acceptable_tol: IPOPT ``acceptable_tol``.
        acceptable_iter: IPOPT ``acceptable_iter`` (0, the default, disables the
            "acceptable level" stop, which ends moderl solves at worse objectives).
        print_level: IPOPT ``print_level`` (0 = silent).
        objective_scale: the objective is multiplied by this before it is handed to the
            solver. None = automatic: 1 / max(1, cost of the start state held for the
            horizon), which brings the H = 100 I terminal cost to O(1).
        fake_target_fraction: the §5.1 warm start aims at s0 + f·(clip of s_f − s0 to the
            initial region's half-width); f is tried in this order until the
            unconstrained solution satisfies the mode constraint.
        warm_start_tol: IPOPT ``tol`` of the §5.1 fake-target solves (a separate, lazily
            built unconstrained optimizer: the guess only needs to be feasible, not
            optimal). None = use this optimizer itself with ``tol``. ``"auto"`` (default):
            None for small problems (T·Ds ≤ ``small_size``, the paper's T = 15, Ds = 2,
            so its plans are unchanged), 1e-2 above (at T = 60 the warm start took 33
            iterations at ``tol`` and 14 at 1e-2; on the 4-state point mass 55 and 4).
            With ``transcription="multiple"`` that optimizer also closes its defects to
            ``constr_viol_tol`` 1e-6 only (its actions are rolled out again).
        warm_start_max_iter: iteration limit of the fake-target solves.
        feasibility_tol: a guess (or solution) counts as satisfying the mode constraint
            when its largest violation is at most this.
        initial_width: if set, overrides ``OCPProblem.initial_width`` (the half-width of
            the initial region S0 = s0 ± width in which the §5.1 fake targets lie); None
            (default) uses the problem's.
        propagation: how the state distribution is propagated: ``exact`` (moment
            matching, the paper; default), ``linearized`` (first-order Taylor of the GP
            mean) or ``mean`` (no uncertainty propagation through the dynamics); see
            :mod:`moderl_ocp.export.propagation` and docs/ocp.md for each one's error
            against Monte Carlo. The approximations need a model built from a snapshot.
        lbfgs_history: IPOPT ``limited_memory_max_history`` (the number of L-BFGS pairs).
            ``"auto"`` (default): IPOPT's 6 for small problems (T·Ds ≤ ``small_size``), 50
            above (fewer iterations on long horizons, docs/ocp.md "Defaults and how cost
            grows").
        small_size: the T·Ds up to which the ``"auto"`` fields keep the small-problem
            values (default 40).
        multiple_min_horizon: the shortest horizon for which ``transcription="auto"``
            chooses multiple shooting (default 30: on ``paper_d0`` it is 1.9× / 1.5×
            cheaper than single shooting at T = 30 for greedy_constrained / moderl and
            4.0× / 2.9× at T = 60; docs/ocp.md).
        multiple_max_state_dim: the largest state dimension for which ``"auto"`` chooses
            it (default 2: on the 4- and 6-state point mass multiple shooting was 1.3–2.6×
            slower at T = 10–40).
        jit: compile the NLP functions with CasADi's JIT (needs a C compiler).
        max_cpu_time: CPU seconds (of this process) after which a ``solve()`` (its §5.1
            warm-start solves and the main solve together) stops with status
            ``Maximum_CpuTime_Exceeded`` (a failure; the best iterate is kept), for either
            solver: an iteration callback checks the deadline after every iteration. CPU
            time, so that load on a shared machine does not change results. Default 30;
            None: no limit.
        ipopt_options: further IPOPT options, passed through unchanged (they override
            the fields above), e.g. ``{"mu_strategy": "adaptive"}``.
        plugin_options: options for the CasADi ``nlpsol`` plugin itself (e.g.
            ``{"print_time": True}``), passed through unchanged.
    """

    solver: Literal["ipopt", "sqpmethod"] = "ipopt"
    transcription: Literal["auto", "single", "multiple"] = "auto"
    hessian: Literal["limited-memory", "exact"] = "limited-memory"
    derivatives: Literal["stagewise", "cached", "casadi"] = "stagewise"
    max_iter: int = 200
    tol: float = 1e-4
    constr_viol_tol: float = 1e-8
    acceptable_tol: float = 1e-4
    acceptable_iter: int = 0
    print_level: int = 0
    objective_scale: float | None = None
    fake_target_fraction: tuple[float, ...] = (0.5, 0.25, 0.0)
    warm_start_tol: float | None | Literal["auto"] = "auto"
    warm_start_max_iter: int = 30
    feasibility_tol: float = 1e-6
    initial_width: float | None = None
    propagation: Literal["exact", "linearized", "mean"] = "exact"
    lbfgs_history: int | Literal["auto"] = "auto"
    small_size: int = 40
    multiple_min_horizon: int = 30
    multiple_max_state_dim: int = 2
    jit: bool = False
    max_cpu_time: float | None = 30.0
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    plugin_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from moderl_ocp.ocp.options import check_solver_options, check_solver_scalars

        check_solver_options(self.solver, self.ipopt_options, self.plugin_options)
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"SolverSettings.{name} must be one of {list(allowed)}; "
                    f"got {getattr(self, name)!r}"
                )
        check_solver_scalars(self)
        object.__setattr__(
            self, "fake_target_fraction", tuple(map(float, self.fake_target_fraction))
        )
        object.__setattr__(self, "ipopt_options", dict(self.ipopt_options))
        object.__setattr__(self, "plugin_options", dict(self.plugin_options))

    def resolved(self, horizon: int, state_dim: int) -> SolverSettings:
        """A copy with the ``"auto"`` fields replaced by their values for a problem of
        ``horizon`` steps and ``state_dim`` states (see ``small_size`` and
        ``multiple_min_horizon``), and ``derivatives`` set to ``"casadi"`` where ``jit`` (or,
        in single shooting, ``hessian="exact"``) needs CasADi's own graph."""
        small = int(horizon) * int(state_dim) <= self.small_size
        changes: dict[str, Any] = {}
        if self.transcription == "auto":
            changes["transcription"] = self.auto_transcription(horizon, state_dim)
        single = changes.get("transcription", self.transcription) == "single"
        if self.derivatives != "casadi" and (self.jit or (single and self.hessian == "exact")):
            changes["derivatives"] = "casadi"  # second derivatives and codegen need the graph
        if self.warm_start_tol == "auto":
            changes["warm_start_tol"] = None if small else 1e-2
        if self.lbfgs_history == "auto":
            changes["lbfgs_history"] = 6 if small else 50
        return replace(self, **changes) if changes else self

    def auto_transcription(self, horizon: int, state_dim: int) -> str:
        """What ``transcription="auto"`` chooses for ``horizon`` steps of ``state_dim``
        states: ``multiple`` where it was measured faster (long horizons, Ds ≤
        ``multiple_max_state_dim``, IPOPT with L-BFGS and stagewise derivatives, no JIT),
        ``single`` elsewhere."""
        long_low = (
            int(horizon) >= self.multiple_min_horizon
            and int(state_dim) <= self.multiple_max_state_dim
        )
        fast_path = (
            self.solver == "ipopt"
            and self.hessian == "limited-memory"
            and self.derivatives == "stagewise"
            and not self.jit
        )
        return "multiple" if long_low and fast_path else "single"

    def ipopt_dict(self) -> dict[str, Any]:
        """The IPOPT option dictionary these settings stand for."""
        opts: dict[str, Any] = {
            "max_iter": int(self.max_iter),
            "tol": float(self.tol),
            "constr_viol_tol": float(self.constr_viol_tol),
            "acceptable_tol": float(self.acceptable_tol),
            "acceptable_iter": int(self.acceptable_iter),
            "acceptable_constr_viol_tol": float(self.constr_viol_tol),
            "print_level": int(self.print_level),
            "sb": "yes",
            "hessian_approximation": self.hessian,
        }
        if isinstance(self.lbfgs_history, int) and self.lbfgs_history != 6:
            opts["limited_memory_max_history"] = int(self.lbfgs_history)
        opts.update(self.ipopt_options)
        return opts

    def sqp_dict(self) -> dict[str, Any]:
        """The ``sqpmethod`` plugin options these settings stand for."""
        opts: dict[str, Any] = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "hessian_approximation": self.hessian,
            "max_iter": int(self.max_iter),
            "tol_pr": float(self.constr_viol_tol),
            "tol_du": float(self.tol),
            "print_header": self.print_level > 0,
            "print_iteration": self.print_level > 0,
            "print_status": self.print_level > 0,
            "error_on_fail": False,
        }
        opts.update(self.ipopt_options)
        return opts

    def with_(self, **changes: Any) -> SolverSettings:
        """A copy with some fields replaced."""
        return replace(self, **changes)
