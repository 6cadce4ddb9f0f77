"""Exact moment matching of a sparse SE-ARD GP under Gaussian inputs, and the state step.

For x ~ N(μ, Σ) and output a with Λ_a = diag(ℓ_a²), ν_i = z_i − μ (PILCO / Girard et al.):

    q_ai   = σ²_a |Σ Λ_a⁻¹ + I|^(-½) exp(−½ ν_iᵀ (Σ + Λ_a)⁻¹ ν_i)
    E[f_a] = q_aᵀ α_a + c_a,            Cov(x, f_a) = Σ (Σ + Λ_a)⁻¹ Σ_i α_ai q_ai ν_i
    Q_ab,ij = E[k_a(x, z_i) k_b(x, z_j)]
            = σ²_a σ²_b |R|^(-½) exp(u_i + v_j + ã_iᵀ T b̃_j),   ã_i = Λ_a⁻¹ν_i, b̃_j = Λ_b⁻¹ν_j,
      with Λ_ab = (Λ_a⁻¹ + Λ_b⁻¹)⁻¹, R = (Σ + Λ_ab) Λ_ab⁻¹, T = R⁻¹Σ = Λ_ab − Λ_ab (Σ + Λ_ab)⁻¹ Λ_ab,
      u_i = −½ ν_iᵀΛ_a⁻¹ν_i + ½ ã_iᵀTã_i  (v_j likewise for b)
    Cov[f]_ab = ⟨W_ab, Q_ab⟩ − (E f_a − c_a)(E f_b − c_b) + δ_ab σ²_a,
      W_ab = α_a α_bᵀ + δ_ab B_a (a constant (M, M) matrix per pair).

Only (Σ + Λ)⁻¹ and log|Σ + Λ| are needed, so a singular Σ is fine; a deterministic block
(the action: blkdiag(Σ_s, 0)) is handled structurally. The O(M²) work per output pair is one
(M, r+2)·(r+2, M) product, one elementwise exp and one Frobenius product with a constant.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.export.psd import psd_guard, spd_inverse_logdet
from moderl_ocp.export.snapshots import ModelSnapshot, SparseGPSnapshot
from moderl_ocp.export.sparse_gp import as_sparse_gp

__all__ = ["moment_matching_expr", "moment_matching_function", "state_propagation_step"]


def _diag(v: np.ndarray) -> ca.DM:
    return ca.DM(np.diag(v))


def moment_matching_expr(gp: SparseGPSnapshot, mu: ca.MX, S: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
    """Expressions E[f] (P, 1), Cov[f] (P, P) (latent) and Cov(x_r, f) (r, P).

    The input is x = (x_r, x_d) with x_r ~ N(mu[:r], S) (S is (r, r), symmetric, r ≤ D) and
    the last D − r inputs x_d = mu[r:] deterministic, i.e. input covariance blkdiag(S, 0).
    Exploiting the zero block keeps every matrix inverse r × r and every product over the
    inducing inputs of width r.
    """
    D, P, M = gp.input_dim, gp.output_dim, gp.num_inducing
    r = S.shape[0]
    if S.shape != (r, r) or not 1 <= r <= D or mu.shape != (D, 1):
        raise ValueError(
            f"moment matching needs mean ({D}, 1) and cov (r, r) with 1 <= r <= {D}; "
            f"got {mu.shape} and {S.shape}"
        )
    spd = spd_inverse_logdet(r)
    Nu = ca.DM(gp.Z) - ca.repmat(mu.T, M, 1)  # (M, D) rows ν_i = z_i − μ
    Nr = Nu[:, :r]
    lam = gp.lengthscales**2  # (P, D)
    ones = ca.DM.ones(M, 1)
    # −½ ν_iᵀ Λ_a⁻¹ ν_i over all inputs (the deterministic part enters only here)
    scaled = [ca.mtimes(Nu, _diag(1.0 / lam[a])) for a in range(P)]  # rows Λ_a⁻¹ ν_i
    half_norm = [-0.5 * ca.sum2(Nu * scaled[a]) for a in range(P)]  # (M, 1)
    means, ios = [], []
    for a in range(P):
        G, logdet = spd(S + _diag(lam[a, :r]))
        NG = ca.mtimes(Nr, G)  # (M, r)
        quad = ca.sum2(NG * Nr)
        if r < D:
            quad = quad - 2.0 * half_norm[a] - ca.sum2(Nr * scaled[a][:, :r])
        log_c = np.log(gp.variance[a]) + 0.5 * np.log(lam[a, :r]).sum()
        q = ca.exp(log_c - 0.5 * logdet - 0.5 * quad)  # (M, 1)
        means.append(ca.dot(q, ca.DM(gp.alpha[:, a])))
        ios.append(ca.mtimes(S, ca.mtimes(NG.T, q * ca.DM(gp.alpha[:, a]))))
    cov = [[None] * P for _ in range(P)]
    for a in range(P):
        for b in range(a, P):
            lab = 1.0 / (1.0 / lam[a, :r] + 1.0 / lam[b, :r])
            Ginv, logdet = spd(S + _diag(lab))
            T = _diag(lab) - ca.mtimes(_diag(lab), ca.mtimes(Ginv, _diag(lab)))  # (r, r)
            Ar, Br = scaled[a][:, :r], scaled[b][:, :r]
            AT = ca.mtimes(Ar, T)  # (M, r)
            u = half_norm[a] + 0.5 * ca.sum2(AT * Ar)
            v = u if a == b else half_norm[b] + 0.5 * ca.sum2(ca.mtimes(Br, T) * Br)
            log_c = np.log(gp.variance[a] * gp.variance[b]) + 0.5 * np.log(lab).sum()
            # log Q_ij = c + u_i + v_j + ã_iᵀ T b̃_j as ONE (M, r+2)·(r+2, M) product
            left = ca.horzcat(u + (log_c - 0.5 * logdet), ones, AT)
            right = ca.horzcat(ones, v, Br)
            Q = ca.exp(ca.mtimes(left, right.T))
            W = np.outer(gp.alpha[:, a], gp.alpha[:, b])
            if a == b:
                W = W + gp.B[a]
            c = ca.dot(ca.DM(W), Q) - means[a] * means[b]
            if a == b:
                c = c + gp.variance[a]
            cov[a][b] = c
            cov[b][a] = c
    mean = ca.vertcat(*means) + ca.DM(gp.mean_constant)
    return mean, ca.blockcat(cov), ca.horzcat(*ios)


def moment_matching_function(gp: Any, name: str = "moment_matching") -> ca.Function:
    """Exact moments of f(x) for x ~ N(mean, cov), as a CasADi Function.

    Inputs: ``mean`` (D, 1), ``cov`` (D, D): a covariance, symmetric PSD (may be singular).
    Other inputs are guarded (:func:`~moderl_ocp.export.psd.psd_guard`: symmetrised, and an
    indefinite matrix is clipped to a PSD one), so the outputs stay finite; PD inputs pass
    through unchanged, with unchanged derivatives.
    Outputs: ``mean`` (P, 1) = E[f] (with the mean constant), ``cov`` (P, P) = Cov[f] of
    the latent f (no noise), ``io_cov`` (D, P) = Cov(x, f).

    Args:
        gp: a :class:`SparseGPSnapshot` or a ``gpflow.models.SVGP`` with SE kernels
            (other kernels raise ``TypeError``).
    """
    gp = as_sparse_gp(gp)
    D = gp.input_dim
    mu = ca.MX.sym("mean", D, 1)
    S = ca.MX.sym("cov", D, D)
    m, C, io = moment_matching_expr(gp, mu, psd_guard(D)(S))
    # the contract names inputs and outputs alike (mean, cov); CasADi needs an opt-in for that
    return ca.Function(
        name,
        [mu, S],
        [m, C, io],
        ["mean", "cov"],
        ["mean", "cov", "io_cov"],
        {"allow_duplicate_io_names": True},
    )


def _check_snapshot(snapshot: Any) -> ModelSnapshot:
    if not isinstance(snapshot, ModelSnapshot):
        raise TypeError(
            "snapshot must be a ModelSnapshot (from moderl_ocp.export.snapshot or "
            f"load_snapshot); got {type(snapshot).__name__}"
        )
    return snapshot


def step_inputs(snapshot: ModelSnapshot, mode: int | None) -> tuple:
    """(checked snapshot, expert k's GP, k, and the symbols ``mean`` (Ds, 1), ``cov``
    (Ds, Ds), ``action`` (Du, 1)) of a one-step propagation Function of expert ``mode``
    (None → ``snapshot.desired_mode``)."""
    snapshot = _check_snapshot(snapshot)
    k = snapshot.desired_mode if mode is None else int(mode)
    Ds, Du = snapshot.state_dim, snapshot.action_dim
    mu = ca.MX.sym("mean", Ds, 1)
    S_in = ca.MX.sym("cov", Ds, Ds)
    a = ca.MX.sym("action", Du, 1)
    return snapshot, snapshot.expert(mode), k, mu, S_in, a


def state_propagation_step(
    snapshot: ModelSnapshot, mode: int | None = None, name: str | None = None
) -> ca.Function:
    """One moment-matched step of the delta dynamics s' = s + f_k(s, a) + ε (App. A.3).

    Inputs: ``mean`` (Ds, 1), ``cov`` (Ds, Ds) of the state (symmetric PSD; other inputs are
    guarded by :func:`~moderl_ocp.export.psd.psd_guard`), ``action`` (Du, 1) (deterministic:
    the GP input covariance is blkdiag(cov, 0)).
    Outputs: ``mean_next`` (Ds, 1) = mean + E[Δ]; ``cov_next`` (Ds, Ds) =
    cov + Cov[Δ] + C + Cᵀ + diag(noise_k), with C = Cov(s, Δ) (Eqs. 30–32).

    Args:
        snapshot: the model; mode: the expert k (None → ``snapshot.desired_mode``).
        name: the Function's name (default ``state_step_mode{k}``).
    """
    snapshot, gp, k, mu, S_in, a = step_inputs(snapshot, mode)
    Ds = snapshot.state_dim
    S = psd_guard(Ds)(S_in)  # exact for PD input; clipped to PSD otherwise
    # input (s, a) ~ N((mean, action), blkdiag(S, 0)): the action block is exploited
    m, C, Csd = moment_matching_expr(gp, ca.vertcat(mu, a), S)
    mean_next = mu + m
    cov_next = S + C + Csd + Csd.T + _diag(gp.likelihood_variance)
    return ca.Function(
        name or f"state_step_mode{k}",
        [mu, S_in, a],
        [mean_next, cov_next],
        ["mean", "cov", "action"],
        ["mean_next", "cov_next"],
        {"ad_weight": 1.0},  # 6 outputs, 8 inputs, O(M²) per output: reverse mode wins
    )
