"""The CasADi Functions of one real-time iteration (RTI) of the MPC, with zero-order
uncertainty.

Two Functions per horizon T, both pure (no Python in the loop, so both can be written as
C by CasADi's code generation):

* ``linearise(s0, actions (Du, T), fill (Du, 1), target, margin)``: one forward rollout of
  the moment-matched means and covariances through T + 1 steps (the last one with the
  ``fill`` action, so that the plan shifted by one step has its linearisation), the
  Jacobians of the *mean* step ∂μ'/∂μ, ∂μ'/∂a at every step with the covariance held
  fixed, Pr(α_t = k*) at every mean and its gradient in the mean, and the exact cost.
  It is the check of the plan just computed and the linearisation of the next step.
* ``qp_step(s, Ū, M̄, Jx, Ju, Σ̄-spread, P̄, ∇P̄, levels, budget, target, β, λ)``: the
  condensed QP in ΔU of one Gauss–Newton SQP step around the linearisation (Ū, M̄):
  Δμ_0 = s − μ̄_0, Δμ_{t+1} = Jx_t Δμ_t + Ju_t Δu_t; the quadratic tracking cost exactly
  (Gauss–Newton Hessian), −β·(gradient of the entropy at M̄)·Δμ, a damping ρ‖ΔU‖²;
  the action box; P̄_t + ∇P̄_tᵀΔμ_t ≥ level_t + tightening; the state bounds with the
  back-off spread held fixed; the linearised summed-risk row of ``risk="episode"``. It is
  solved by a CasADi conic solver (``qrqp`` by default) and returns the new actions.

The covariances (and so the state back-offs and the tr(QΣ) cost terms) are held fixed
inside the QP: zero-order uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.problem import OCPProblem


@dataclass(frozen=True)
class RTIFunctions:
    """The pair of Functions of one horizon (see the module docstring).

    Attributes:
        linearise: the rollout with its linearisation.
        qp_step: the condensed QP and its solution.
        horizon: T.
        n_rows: rows of the QP's linear constraints (mode rows, state rows, budget row).
    """

    linearise: ca.Function
    qp_step: ca.Function
    horizon: int
    n_rows: int


def _inline_step(model: ModelFunctions) -> ca.Function:
    """(μ, Σ, a) -> (μ', Σ', ∂μ'/∂μ, ∂μ'/∂a), the Jacobians of the mean with Σ fixed."""
    ds, du = model.state_dim, model.action_dim
    mu, S, a = ca.MX.sym("mean", ds), ca.MX.sym("cov", ds, ds), ca.MX.sym("action", du)
    mn, cn = model.step.call([mu, S, a], True, False)  # inlined: the mean keeps its own graph
    return ca.Function(
        "rti_stage",
        [mu, S, a],
        [mn, cn, ca.jacobian(mn, mu), ca.jacobian(mn, a)],
        ["mean", "cov", "action"],
        ["mean_next", "cov_next", "jac_mean", "jac_action"],
    )


def _probability_with_gradient(model: ModelFunctions, ds: int) -> ca.Function:
    """(μ, Σ, r) -> (Pr(α = k*) under N(μ, Σ + r² I), its gradient in μ (Ds, 1))."""
    mu, S, r = ca.MX.sym("mean", ds), ca.MX.sym("cov", ds, ds), ca.MX.sym("margin")
    (p,) = model.mode_probability.call([mu, S + r**2 * ca.DM.eye(ds)], True, False)
    return ca.Function("rti_prob", [mu, S, r], [p, ca.jacobian(p, mu).T])


def build_linearise(model: ModelFunctions, problem: OCPProblem, horizon: int) -> ca.Function:
    """The ``linearise`` Function of ``horizon`` steps (see the module docstring).

    Inputs: ``s0`` (Ds,), ``actions`` (Du, T), ``fill`` (Du,), ``margin`` (the mode margin r).
    Outputs: ``means`` (Ds, T+2), ``covs`` (Ds, Ds (T+2)), ``jac_mean`` (Ds, Ds (T+1)),
    ``jac_action`` (Ds, Du (T+1)), ``probs`` (1, T+2) and ``prob_grads`` (Ds, T+2).
    """
    T, ds, du = int(horizon), problem.state_dim, problem.action_dim
    roll = _inline_step(model).mapaccum("rti_roll", T + 1, 2, {})
    prob = _probability_with_gradient(model, ds).map(T + 2)
    s0, A = ca.MX.sym("s0", ds), ca.MX.sym("actions", du, T)
    fill, r = ca.MX.sym("fill", du), ca.MX.sym("margin")
    mn, cn, jx, ju = roll(s0, ca.MX.zeros(ds, ds), ca.horzcat(A, fill))
    means = ca.horzcat(s0, mn)  # (ds, T+2)
    covs = ca.horzcat(ca.MX.zeros(ds, ds), cn)  # (ds, ds (T+2))
    probs, grads = prob(means, covs, ca.repmat(r, 1, T + 2))
    return ca.Function(
        f"rti_linearise_T{T}",
        [s0, A, fill, r],
        [means, covs, jx, ju, probs, grads],
        ["s0", "actions", "fill", "margin"],
        ["means", "covs", "jac_mean", "jac_action", "probs", "prob_grads"],
    )


_P_CLIP = 1e-12
_HALLEY_STEPS = 3


def _probit(p: ca.SX, grad: ca.SX | None) -> tuple[ca.SX, ca.SX | None]:
    """z = Φ⁻¹(p) (p clipped to [1e-12, 1 − 1e-12]) and, given ∇p, ∇z = ∇p / φ(z)."""
    pc = ca.fmin(ca.fmax(p, _P_CLIP), 1.0 - _P_CLIP)
    # Abramowitz & Stegun 26.2.23 (error < 4.5e-4), then Halley steps on Φ(z) = p: C's libm
    # has erf but no erfinv, and the step is also written as C
    q = ca.fmin(pc, 1.0 - pc)
    t = ca.sqrt(-2.0 * ca.log(q))
    num = 2.515517 + 0.802853 * t + 0.010328 * t**2
    den = 1.0 + 1.432788 * t + 0.189269 * t**2 + 0.001308 * t**3
    z = ca.sign(pc - 0.5) * (t - num / den)
    for _ in range(_HALLEY_STEPS):
        u = (
            (0.5 * (1.0 + ca.erf(z / np.sqrt(2.0))) - pc)
            * np.sqrt(2.0 * np.pi)
            * ca.exp(0.5 * z**2)
        )
        z = z - u / (1.0 + 0.5 * z * u)
    if grad is None:
        return z, None
    return z, grad / (ca.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi))


def _condensed(
    problem: OCPProblem,
    T: int,
    damping: float,
    tightening: float,
    model: ModelFunctions,
    trust_region: float | None = None,
) -> tuple[ca.Function, int]:
    """The SX Function that builds the condensed QP's (H, g, A, lba, uba, lbx, ubx)."""
    ds, du = problem.state_dim, problem.action_dim
    n = du * T
    sym = ca.SX.sym
    s, U, M = sym("s", ds), sym("U", du, T), sym("M", ds, T + 1)
    Jx, Ju = sym("Jx", ds, ds * T), sym("Ju", ds, du * T)
    spread, P, G = sym("spread", ds, T), sym("P", 1, T), sym("G", ds, T)
    level, budget, tg, beta = sym("level", 1, T), sym("budget"), sym("target", ds), sym("beta")
    Gent = sym("Gent", ds, T + 1)
    Q, R, Hm = problem.Q_matrix, problem.R_matrix, problem.H_matrix
    # Δμ_t = c_t + S_t ΔU (S_t: (ds, n)); S_0 = 0, c_0 = s − μ̄_0
    c, S = s - M[:, 0], ca.SX.zeros(ds, n)
    Hq, g = ca.SX.zeros(n, n), ca.SX.zeros(n, 1)
    rows, lo, hi = [], [], []
    mode_rows: list[tuple[ca.SX, ca.SX]] = []
    kind = problem.entropy_kind
    for t in range(T + 1):
        W = Q if t < T else Hm
        if t > 0:
            e = M[:, t] + c - tg
            SW = ca.mtimes(S.T, ca.DM(W))
            Hq += 2 * ca.mtimes(SW, S)
            g += 2 * ca.mtimes(SW, e)
            if problem.constrained:  # linearised in probit space: Φ⁻¹(p) ≥ Φ⁻¹(level)
                zbar, gz = _probit(P[t - 1], G[:, t - 1])
                zlev = _probit(level[t - 1] + tightening, None)[0]
                rows.append(ca.mtimes(gz.T, S))
                lo.append(zlev - zbar - ca.dot(gz, c))
                hi.append(ca.inf)
                mode_rows.append((ca.mtimes(G[:, t - 1].T, S), -P[t - 1] - ca.dot(G[:, t - 1], c)))
            if problem.state_low is not None:
                low = np.array(problem.state_low) + problem.state_margin
                high = np.array(problem.state_high) - problem.state_margin
                z = problem.state_backoff * spread[:, t - 1]
                # a back-off wider than the box leaves only its centre (the check then
                # fails and the step falls back, as the NLP would be infeasible)
                lo_t, hi_t = low + z, high - z
                mid = 0.5 * (lo_t + hi_t)
                rows.append(S)
                lo.append(ca.fmin(lo_t, mid) - M[:, t] - c)
                hi.append(ca.fmax(hi_t, mid) - M[:, t] - c)
        if kind is not None:
            g -= beta * ca.mtimes(S.T, Gent[:, t])
        if t < T:
            sl = slice(du * t, du * (t + 1))
            jx, ju = Jx[:, ds * t : ds * (t + 1)], Ju[:, du * t : du * (t + 1)]
            Hq[sl, sl] += 2 * ca.DM(R)
            g[sl] += 2 * ca.mtimes(ca.DM(R), U[:, t])
            Snext = ca.mtimes(jx, S)
            Snext[:, sl] += ju
            c, S = ca.mtimes(jx, c), Snext
    if problem.constrained and problem.risk == "episode":
        # Σ_t (1 − P̄_t − ∇P̄_tᵀ(c_t + S_t ΔU)) ≤ budget − ε, linear in the probabilities
        total_row = sum((r for r, _ in mode_rows), ca.SX.zeros(1, n))
        total_rhs = sum((k for _, k in mode_rows), ca.SX(0))  # = Σ_t (−P̄_t − ∇P̄_tᵀc_t)
        rows.append(total_row)
        lo.append(T + total_rhs - budget + tightening)
        hi.append(ca.inf)
    Hq += damping * ca.SX.eye(n)
    Arows = ca.vertcat(*rows) if rows else ca.SX(0, n)
    lba = ca.vertcat(*lo) if lo else ca.SX(0, 1)
    uba = ca.vertcat(*hi) if hi else ca.SX(0, 1)
    ubar = ca.vec(U)
    lbx = ca.repmat(ca.DM(problem.action_low), T, 1) - ubar
    ubx = ca.repmat(ca.DM(problem.action_high), T, 1) - ubar
    if trust_region is not None:  # |Δu| ≤ trust_region · (high − low); the box wins
        width = ca.repmat(
            ca.DM(trust_region * (np.array(problem.action_high) - np.array(problem.action_low))),
            T, 1,
        )  # fmt: skip
        lbx, ubx = ca.fmin(ca.fmax(lbx, -width), ubx), ca.fmax(ca.fmin(ubx, width), lbx)
    ins = [s, U, M, Jx, Ju, spread, P, G, level, budget, tg, beta, Gent]
    fn = ca.Function("rti_condense", ins, [Hq, g, Arows, lba, uba, lbx, ubx])
    return fn, Arows.shape[0]


def build_qp_step(
    model: ModelFunctions,
    problem: OCPProblem,
    horizon: int,
    qp_solver: str = "qrqp",
    damping: float = 1e-6,
    tightening: float = 0.0,
    qp_options: dict[str, Any] | None = None,
    trust_region: float | None = None,
) -> tuple[ca.Function, int]:
    """The ``qp_step`` Function of ``horizon`` steps and its number of constraint rows.

    Inputs: ``state`` (Ds,), ``actions`` Ū (Du, T), ``means`` M̄ (Ds, T+1), ``jac_mean``
    (Ds, Ds T), ``jac_action`` (Ds, Du T), ``spread`` (Ds, T) = sqrt(diag Σ̄_t), t = 1..T,
    ``probs`` (1, T) and ``prob_grads`` (Ds, T) at μ̄_1..μ̄_T, ``levels`` (1, T),
    ``budget``, ``target``, ``beta``, ``lam_x0`` (Du T,) and ``lam_a0`` (rows,) (the
    multipliers to warm start the QP with).
    Outputs: ``actions`` Ū + ΔU (Du, T), ``lam_x``, ``lam_a``, ``qp_violation`` (the largest
    violation of the QP's own constraints by its solution; > 0 when the QP was infeasible
    or the solver failed).
    """
    T, ds, du = int(horizon), problem.state_dim, problem.action_dim
    cond, n_rows = _condensed(problem, T, damping, tightening, model, trust_region)
    n = du * T
    Hs = ca.Sparsity.dense(n, n)
    As = ca.Sparsity.dense(n_rows, n)
    opts: dict[str, Any] = {"error_on_fail": False}
    if qp_solver == "qrqp":
        opts.update({"print_iter": False, "print_header": False, "print_info": False})
    elif qp_solver == "osqp":
        opts.update({"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9}})
    elif qp_solver == "qpoases":
        opts.update({"printLevel": "none"})
    opts.update(qp_options or {})
    qp = ca.conic("rti_qp", qp_solver, {"h": Hs, "a": As}, opts)
    mx = ca.MX.sym
    s, U, M = mx("state", ds), mx("actions", du, T), mx("means", ds, T + 1)
    Jx, Ju = mx("jac_mean", ds, ds * T), mx("jac_action", ds, du * T)
    spread, P, G = mx("spread", ds, T), mx("probs", 1, T), mx("prob_grads", ds, T)
    level, budget, tg, beta = mx("levels", 1, T), mx("budget"), mx("target", ds), mx("beta")
    lx0, la0 = mx("lam_x0", n), mx("lam_a0", n_rows)
    kind = problem.entropy_kind
    if kind is not None:
        ent = model.entropy_function(kind, T + 1)
        xs = mx("xs", ds, T + 1)
        Gent = ca.Function("rti_entropy_grad", [xs], [ca.jacobian(ent(xs), ca.vec(xs)).T])(M)
        Gent = ca.reshape(Gent, ds, T + 1)
    else:
        Gent = ca.MX.zeros(ds, T + 1)
    Hq, g, A, lba, uba, lbx, ubx = cond(
        s, U, M, Jx, Ju, spread, P, G, level, budget, tg, beta, Gent
    )
    # qrqp starts cold: warm started from shifted multipliers it stopped at a suboptimal
    # point in tests/test_ocp_rti.py (convex case)
    warm = {} if qp_solver == "qrqp" else {"lam_x0": lx0, "lam_a0": la0}
    sol = qp(h=Hq, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, **warm)
    dx = sol["x"]
    ax = ca.mtimes(A, dx)
    viol = ca.mmax(ca.vertcat(lbx - dx, dx - ubx, lba - ax, ax - uba, ca.DM(0)))
    new = U + ca.reshape(dx, du, T)
    fn = ca.Function(
        f"rti_qp_step_T{T}",
        [s, U, M, Jx, Ju, spread, P, G, level, budget, tg, beta, lx0, la0],
        [new, sol["lam_x"], sol["lam_a"], viol],
        ["state", "actions", "means", "jac_mean", "jac_action", "spread", "probs",
         "prob_grads", "levels", "budget", "target", "beta", "lam_x0", "lam_a0"],
        ["actions_next", "lam_x", "lam_a", "qp_violation"],
    )  # fmt: skip
    return fn, n_rows


def build_rti_functions(
    model: ModelFunctions,
    problem: OCPProblem,
    horizon: int,
    qp_solver: str = "qrqp",
    damping: float = 1e-6,
    tightening: float = 0.0,
    trust_region: float | None = None,
) -> RTIFunctions:
    """Both Functions of one horizon."""
    qp, rows = build_qp_step(
        model, problem, horizon, qp_solver, damping, tightening, trust_region=trust_region
    )
    return RTIFunctions(build_linearise(model, problem, horizon), qp, int(horizon), rows)
