"""Real-time iterations for the MPC: one Gauss–Newton SQP step per MPC step, with
zero-order uncertainty (:mod:`moderl_ocp.ocp.rti_functions`), an exact check of every
executed plan and a fallback to the IPOPT re-solve.

Per MPC step (after the first, which is an IPOPT solve):

1. the linearisation of the last plan (its rollout from the last state, one step longer
   than the plan) is shifted by one step;
2. the condensed QP around it is solved from the measured state (``qp`` phase);
3. the new plan is rolled out exactly (means and moment-matched covariances) from the
   measured state, with the mean-step Jacobians and the mode probabilities and their
   gradients (``rollout`` phase): this is both the check of the plan and the
   linearisation of the next step;
4. every level Pr(α_t = k*) ≥ 1 − δ_t (and the state bounds, the action box and the
   summed-risk budget) is checked to ``check_tol``; a plan that fails is re-solved by
   IPOPT from it (``fallback="ipopt"``) and the step is recorded as such.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np

from moderl_ocp.ocp.nlp_parts import plan_violation
from moderl_ocp.ocp.problem import OCPProblem
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.rti_functions import RTIFunctions, build_rti_functions

if TYPE_CHECKING:
    from moderl_ocp.ocp.transcription import TrajectoryOptimizer

#: ``RTISettings.tightening=None`` for the exploring strategies.
AUTO_TIGHTENING = 0.01

#: The conic solvers the RTI step accepts (all ship with CasADi's wheel).
QP_SOLVERS = ("daqp", "qpoases", "qrqp", "osqp")


@dataclass(frozen=True)
class RTISettings:
    """How the real-time iteration scheme of the MPC works (``MPCSettings.scheme="rti"``).

    Attributes:
        qp_solver: the CasADi conic solver of the condensed QP: ``daqp`` (default; with
            ``qpoases`` the fastest measured, docs/ocp.md, and silent, where qpOASES
            prints its licence banner), ``qpoases``, ``qrqp`` (CasADi's own active-set
            solver, 5–10× slower here; the one CasADi writes as C) or ``osqp``.
        damping: ρ ≥ 0 of the ρ‖ΔU‖² term added to the Gauss–Newton Hessian (it also
            bounds the step the linear entropy term asks for).
        tightening: ε ≥ 0 added to each linearised mode level (and subtracted from the
            summed-risk budget) in the QP, to absorb the linearisation error; None
            (default): 0.01 for the exploring strategies (their plans ride the boundary:
            fewer IPOPT fallbacks, docs/ocp.md), 0 for the greedy ones (whose RTI plans
            then equal the IPOPT plans on a convex problem).
        trust_region: for the exploring strategies (an entropy term), each action may move
            by at most this fraction of its range per step (``|Δu| ≤ r·(high − low)``): the
            entropy enters the QP only through its gradient. None: no limit.
        max_iterations: SQP iterations per MPC step (≥ 1): the first from the shifted
            plan; a plan that fails the check is linearised where it is (its check rollout
            is that linearisation) and iterated again, up to this many in all, before the
            fallback. Each costs one QP and one rollout.
        halve: after a plan fails the check, try the half step (from the same
            linearisation point) before the next iteration, which then starts from there.
        check_tol: a plan passes the exact check when each level Pr(α_t = k*) ≥ 1 − δ_t,
            the budget, the state bounds and the action box hold to this.
        fallback: what a step whose plan fails the check does: ``ipopt`` (re-solve with
            IPOPT from the RTI plan, the default) or ``none`` (execute the RTI plan; the
            step is still marked).
    """

    qp_solver: str = "daqp"
    damping: float = 1e-6
    tightening: float | None = None
    trust_region: float | None = 0.1
    max_iterations: int = 3
    halve: bool = True
    check_tol: float = 1e-3
    fallback: Literal["ipopt", "none"] = "ipopt"

    def __post_init__(self) -> None:
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(
                f"RTISettings.qp_solver must be one of {list(QP_SOLVERS)}; got {self.qp_solver!r}"
            )
        if not ca.has_conic(self.qp_solver):
            raise ValueError(f"RTISettings.qp_solver {self.qp_solver!r} is not in this CasADi")
        if self.trust_region is not None and not (
            isinstance(self.trust_region, int | float) and 0 < self.trust_region <= 1
        ):
            raise ValueError(
                f"RTISettings.trust_region must be None or in (0, 1]; got {self.trust_region!r}"
            )
        for name in ("damping", "tightening", "check_tol"):
            v = getattr(self, name)
            if v is None and name == "tightening":
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
                raise ValueError(f"RTISettings.{name} must be a finite number >= 0; got {v!r}")
        if (
            isinstance(self.max_iterations, bool)
            or not isinstance(self.max_iterations, int)
            or self.max_iterations < 1
        ):
            raise ValueError(
                f"RTISettings.max_iterations must be an integer >= 1; got {self.max_iterations!r}"
            )
        if self.fallback not in ("ipopt", "none"):
            raise ValueError(
                f"RTISettings.fallback must be 'ipopt' or 'none'; got {self.fallback!r}"
            )


def check_start(opt: TrajectoryOptimizer, state: np.ndarray, level: np.ndarray) -> None:
    """ValueError when the measured state is already below the first level (as
    ``TrajectoryOptimizer.solve`` raises)."""
    p0 = opt.start_probability(state)
    if p0 < level[0]:
        raise ValueError(
            f"start state {state.tolist()} already violates the mode constraint: "
            f"Pr(alpha = {opt.problem.desired_mode}) = {p0:.4f} < 1 - delta_t = {level[0]:.4f}"
        )


def expected_cost(
    prob: OCPProblem, means: np.ndarray, covs: np.ndarray, actions: np.ndarray
) -> float:
    """The expected quadratic cost (Eq. 18a) of a plan: means (T+1, Ds), covariances
    (T+1, Ds, Ds), actions (T, Du)."""
    Q, R, H = prob.Q_matrix, prob.R_matrix, prob.H_matrix
    e = means - np.array(prob.target)
    stage = np.einsum("ti,ij,tj->", e[:-1], Q, e[:-1]) + np.einsum("tii->", Q @ covs[:-1])
    terminal = e[-1] @ H @ e[-1] + np.trace(H @ covs[-1])
    return float(stage + terminal + np.einsum("ti,ij,tj->", actions, R, actions))


def _shift_cols(x: np.ndarray, n: int, width: int = 1, shift: int = 1) -> np.ndarray:
    """``n`` blocks of ``width`` columns of ``x`` from block ``shift`` on, the last block
    repeated where ``x`` has too few."""
    blocks = x.shape[1] // width
    idx = np.minimum(np.arange(shift, n + shift), blocks - 1)
    cols = (idx[:, None] * width + np.arange(width)[None, :]).reshape(-1)
    return x[:, cols]


class RTIScheme:
    """The RTI state of one MPC: the linearisation of the last plan and the QP multipliers.

    Args:
        settings: :class:`RTISettings`.
        fill: how the shifted plan fills its last action (``repeat`` or ``zero``).
    """

    def __init__(self, settings: RTISettings, fill: str = "repeat") -> None:
        self.settings = settings
        self.fill = fill
        self._functions: dict[int, RTIFunctions] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the last plan (the next step is an IPOPT solve)."""
        self._lin: dict[str, Any] | None = None
        self._lam: tuple[np.ndarray, np.ndarray] | None = None

    def functions(self, opt: TrajectoryOptimizer) -> RTIFunctions:
        """The (cached) Functions of the optimizer's horizon."""
        T = opt.problem.horizon
        if T not in self._functions:
            st = self.settings
            self._functions[T] = build_rti_functions(
                opt.model, opt.problem, T, st.qp_solver, st.damping, self.tightening(opt),
                st.trust_region if opt.problem.entropy_kind else None,
            )  # fmt: skip
        return self._functions[T]

    def tightening(self, opt: TrajectoryOptimizer) -> float:
        """The QP's level tightening for the optimizer's problem (``RTISettings.tightening``)."""
        if self.settings.tightening is not None:
            return float(self.settings.tightening)
        return AUTO_TIGHTENING if opt.problem.entropy_kind else 0.0

    # ------------------------------------------------------------------ pieces
    def _fill_action(self, actions: np.ndarray) -> np.ndarray:
        return actions[-1] if self.fill == "repeat" else np.zeros(actions.shape[1])

    def linearise(self, opt: TrajectoryOptimizer, state: np.ndarray, actions: np.ndarray) -> dict:
        """The rollout of ``actions`` (T, Du) from ``state`` and its linearisation."""
        prob = opt.problem
        fns = self.functions(opt)
        out = fns.linearise(state, actions.T, self._fill_action(actions), prob.mode_margin)
        names = ("means", "covs", "jx", "ju", "probs", "grads")
        lin = {k: np.array(v) for k, v in zip(names, out, strict=True)}
        lin["actions"] = np.array(actions, dtype=np.float64)
        lin["horizon"] = prob.horizon
        return lin

    def _qp_inputs(self, T: int, ds: int, du: int, shift: int) -> list[np.ndarray]:
        """The linearisation for a plan of T steps, shifted by ``shift`` (0 or 1) steps."""
        lin = self._lin
        assert lin is not None
        acts = lin["actions"]
        U = _shift_cols(np.hstack([acts.T, self._fill_action(acts)[:, None]]), T, 1, shift)
        M = _shift_cols(lin["means"], T + 1, 1, shift)
        covs = lin["covs"].reshape(ds, -1, ds)  # (ds, T+2, ds)
        diag = np.sqrt(np.maximum(np.einsum("itj->ti", covs * np.eye(ds)[:, None, :]), 0.0))
        spread = _shift_cols(diag.T[:, 1:], T, 1, shift)  # new t = 1..T ← old t + shift
        P = _shift_cols(lin["probs"][:, 1:], T, 1, shift)
        G = _shift_cols(lin["grads"][:, 1:], T, 1, shift)
        jx = _shift_cols(lin["jx"], T, ds, shift)
        ju = _shift_cols(lin["ju"], T, du, shift)
        return [U, M, jx, ju, spread, P, G]

    def _warm_multipliers(
        self, T: int, du: int, rows_per_step: int, n_rows: int, shift: int
    ) -> list:
        if self._lam is None:
            return [np.zeros(du * T), np.zeros(n_rows)]
        lx, la = self._lam
        if shift == 0 and lx.size == du * T and la.size == n_rows:
            return [lx, la]
        t_old = lx.size // du
        lx = _shift_cols(lx.reshape(1, -1), T, du).reshape(-1)
        if rows_per_step == 0:
            return [lx, np.zeros(n_rows)]
        steps = la[: rows_per_step * t_old].reshape(1, -1)
        shifted = _shift_cols(steps, T, rows_per_step).reshape(-1)
        la_new = np.zeros(n_rows)
        la_new[: shifted.size] = shifted[:n_rows]
        if n_rows > T * rows_per_step and la.size > steps.size:  # the budget row
            la_new[-1] = la[-1]
        return [lx, la_new]

    # ------------------------------------------------------------------ one step
    def start(self, opt: TrajectoryOptimizer, state: np.ndarray, result: OCPResult) -> float:
        """Linearise around an IPOPT result (the first step of an episode, or a fallback);
        returns the wall time of that rollout."""
        t0 = time.perf_counter()
        self._lin = self.linearise(opt, state, np.asarray(result.actions))
        self._lam = None
        return time.perf_counter() - t0

    @property
    def ready(self) -> bool:
        """Whether there is a plan to iterate from."""
        return self._lin is not None

    def step(
        self,
        opt: TrajectoryOptimizer,
        state: np.ndarray,
        level: np.ndarray | None,
        budget: float | None,
    ) -> OCPResult:
        """One real-time iteration from ``state`` (with the levels/budget of this step);
        the returned result's ``stats`` hold the phase times and the check."""
        t_start = time.perf_counter()
        prob, st = opt.problem, self.settings
        T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
        fns = self.functions(opt)
        lev = np.full(T, 1.0) * (level if level is not None else 0.0)
        if prob.terminal_delta is not None and prob.constrained:  # as TrajectoryOptimizer
            lev[-1] = max(lev[-1], 1.0 - prob.terminal_delta)
        bud = float(prob.delta if budget is None else budget)
        rows_per_step = (1 if prob.constrained else 0) + (ds if prob.state_low is not None else 0)
        target = np.array(prob.target)
        stats: dict[str, Any] = {"scheme": "rti", "t_qp_s": 0.0, "t_rollout_s": 0.0,
                                 "t_check_s": 0.0, "t_fallback_s": 0.0, "fallback": None}  # fmt: skip
        passed, first, shifted = False, None, None
        for it in range(st.max_iterations):
            shift = 1 if it == 0 else 0
            U, M, jx, ju, spread, P, G = self._qp_inputs(T, ds, du, shift)
            lx0, la0 = self._warm_multipliers(T, du, rows_per_step, fns.n_rows, shift)
            t0 = time.perf_counter()
            try:
                out = fns.qp_step(state, U, M, jx, ju, spread, P, G, lev[None, :], bud,
                                  target, prob.beta, lx0, la0)  # fmt: skip
                actions, qp_viol = np.array(out[0]).T, float(out[3])
                self._lam = (np.array(out[1]).reshape(-1), np.array(out[2]).reshape(-1))
            except RuntimeError:  # an ill-posed QP (non-finite data): the fallback decides
                actions, qp_viol, self._lam = U.T.copy(), float("inf"), None
            t1 = time.perf_counter()
            if not np.isfinite(actions).all():
                actions, qp_viol = U.T.copy(), float("inf")
            # a failed QP may return a point outside the box: the plan never leaves it
            actions = np.clip(actions, prob.action_low, prob.action_high)
            lin = self.linearise(opt, state, actions)
            t2 = time.perf_counter()
            viol, ev = self._check(opt, lin, actions, lev, bud)
            t3 = time.perf_counter()
            self._lin = lin  # the next iteration (or MPC step) linearises here
            stats["t_qp_s"] += t1 - t0
            stats["t_rollout_s"] += t2 - t1
            stats["t_check_s"] += t3 - t2
            shifted = U.T.copy() if first is None else shifted
            first = actions if first is None else first
            passed = viol <= st.check_tol
            if passed or not st.halve:
                if passed:
                    break
                continue
            # half the step from this iteration's linearisation point: its rollout is both
            # its check and, should it fail too, the next iteration's linearisation
            half = U.T + 0.5 * (actions - U.T)
            t4 = time.perf_counter()
            lin = self.linearise(opt, state, half)
            viol, ev = self._check(opt, lin, half, lev, bud)
            stats["t_rollout_s"] += time.perf_counter() - t4
            self._lin, actions, stats["halved"] = lin, half, stats.get("halved", 0) + 1
            passed = viol <= st.check_tol
            if passed:
                break
        stats.update(iterations=it + 1, qp_violation=qp_viol, rti_violation=viol,
                     check_passed=bool(passed))  # fmt: skip
        if passed or st.fallback == "none":
            return self._result(
                prob, actions, ev, lev, viol, passed, t_start, stats["t_qp_s"], stats
            )
        t4 = time.perf_counter()
        res = opt.solve(  # the IPOPT MPC's step: from the shifted plan
            start=state,
            initial_guess=np.clip(shifted, prob.action_low, prob.action_high),
            probability_level=lev if prob.constrained else None,
            risk_budget=budget,
            repair_guess=False,
        )
        stats.update(fallback="ipopt", fallback_status=res.status,
                     fallback_iterations=res.iterations)  # fmt: skip
        objective = ev["cost"] - prob.beta * ev["entropy"]
        if not res.success and (res.max_violation, res.objective) > (viol, objective):
            # IPOPT failed and did worse than the RTI plan: keep that (still marked)
            stats.update(t_fallback_s=time.perf_counter() - t4, fallback="ipopt_rejected")
            return self._result(
                prob, actions, ev, lev, viol, passed, t_start, stats["t_qp_s"], stats
            )
        self.start(opt, state, res)
        stats["t_fallback_s"] = time.perf_counter() - t4
        return replace(
            res, solve_time_s=time.perf_counter() - t_start, stats={**res.stats, **stats}
        )

    def _check(
        self, opt: TrajectoryOptimizer, lin: dict, actions: np.ndarray, lev: np.ndarray, bud: float
    ) -> tuple[float, dict]:
        """The exact violation of the plan's constraints and its evaluated parts."""
        prob = opt.problem
        T, ds = prob.horizon, prob.state_dim
        means = lin["means"][:, : T + 1].T
        covs = lin["covs"][:, : ds * (T + 1)].reshape(ds, T + 1, ds).transpose(1, 0, 2)
        ev = {
            "means": means,
            "covariances": covs,
            "mode_probs": lin["probs"][0, : T + 1],
            "cost": expected_cost(prob, means, covs, actions),
            "entropy": self._entropy(opt, means),
        }
        viol = plan_violation(prob, ev, actions, lev, bud)
        return (viol if np.isfinite(ev["cost"]) else float("inf")), ev

    def _entropy(self, opt: TrajectoryOptimizer, means: np.ndarray) -> float:
        """The strategy's entropy over the plan's means (0 without one)."""
        kind = opt.problem.entropy_kind
        if kind is None:
            return 0.0
        return float(opt.model.entropy_function(kind, means.shape[0])(means.T))

    @staticmethod
    def _result(prob, actions, ev, lev, viol, passed, t_start, t_qp, stats) -> OCPResult:
        objective = ev["cost"] - prob.beta * ev["entropy"]
        return OCPResult(
            actions=actions, means=ev["means"], covariances=ev["covariances"],
            mode_probs=ev["mode_probs"], objective=objective, cost=ev["cost"],
            entropy=ev["entropy"], entropy_kind=prob.entropy_kind, beta=prob.beta,
            probability_level=float(lev.min()) if prob.constrained else prob.probability_level,
            risk_budget=float(stats.get("budget", prob.delta)) if prob.risk == "episode" else None,
            status="RTI_Step" if passed else "RTI_Check_Failed", success=bool(passed),
            iterations=stats["iterations"], solve_time_s=time.perf_counter() - t_start, solver_time_s=t_qp,
            max_violation=viol, warm_start="shifted", stats=stats,
        )  # fmt: skip
