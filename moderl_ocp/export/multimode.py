"""K ≥ 3 modes: the softmax gating's desired-mode probability and exploration terms as
CasADi Functions (the K = 2 probit ones are in :mod:`~moderl_ocp.export.mode` and
:mod:`~moderl_ocp.export.entropy`).

With K latent gating GPs h = (h_0, …, h_{K−1}) and Pr(α = k | h) = softmax(h)_k, the mode
probability at a state distribution is E_h[softmax(h)_{k*}] with h Gaussian:

* ``paper`` (Eq. 18b's analogue): h ~ N(μ_h(mean), diag σ²_h(mean)) at the state mean; the
  K posterior GPs are independent there.
* ``integrated`` (Eq. 15's analogue): h(s) for s ~ N(mean, cov) moment matched (exact mean
  and full K × K covariance of h), then treated as Gaussian.

The expectation is a tensor-product Gauss–Hermite rule with n nodes per latent (n^K nodes,
:func:`default_num_nodes`): exact for a Gaussian h up to the rule's error, which the tests
bound against Monte Carlo. No closed form exists, so the Monte Carlo of the training
likelihood is replaced by a deterministic, smooth rule that IPOPT can differentiate.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

from moderl_ocp.export.moments import _check_snapshot, moment_matching_expr
from moderl_ocp.export.psd import psd_guard, spd_logdet
from moderl_ocp.export.snapshots import ModelSnapshot
from moderl_ocp.export.sparse_gp import kernel_columns, sparse_gp_expr, sparse_gp_joint_expr
from moderl_ocp.words import ENTROPY_KINDS, MODE_PROBABILITY_VARIANTS

__all__ = [
    "default_num_nodes",
    "gauss_hermite_rule",
    "softmax_gating_entropy",
    "softmax_mode_probability",
]

_LOG_2PIE = float(np.log(2.0 * np.pi * np.e))
#: the largest tensor-product rule :func:`default_num_nodes` builds
MAX_NODES = 1000
#: softmax logit differences are clipped here (exp stays finite, derivatives too)
_MAX_LOGIT_GAP = 60.0


def default_num_nodes(num_modes: int) -> int:
    """n per latent such that n^K ≤ :data:`MAX_NODES` (K = 3: 10, K = 4: 5, K = 5: 3)."""
    return max(2, int(np.floor(MAX_NODES ** (1.0 / num_modes) + 1e-9)))


def gauss_hermite_rule(dim: int, num_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (n^dim, dim) and weights (n^dim,) with Σ w f(ξ) ≈ E[f(ξ)], ξ ~ N(0, I)."""
    if dim < 1 or num_nodes < 1:
        raise ValueError(f"dim and num_nodes must be >= 1; got {dim}, {num_nodes}")
    x, w = np.polynomial.hermite_e.hermegauss(num_nodes)  # weight exp(−x²/2)
    w = w / w.sum()
    nodes = np.array(list(itertools.product(x, repeat=dim)))
    weights = np.prod(np.array(list(itertools.product(w, repeat=dim))), axis=1)
    return nodes, weights


def require_softmax_gating(snapshot: ModelSnapshot) -> None:
    """ValueError unless the model has K ≥ 3 experts and K gating outputs."""
    K = snapshot.num_experts
    if K < 3 or snapshot.gating.output_dim != K:
        raise ValueError(
            f"the softmax gating needs K >= 3 experts with K gating outputs; got K = {K} and "
            f"{snapshot.gating.output_dim} gating outputs"
        )


def _chol(C: ca.MX, K: int) -> ca.MX:
    """Lower Cholesky factor of a small K × K PSD matrix, unrolled (pivots floored at 1e-12)."""
    L = [[ca.MX(0) for _ in range(K)] for _ in range(K)]
    for j in range(K):
        d = C[j, j] - sum(L[j][k] ** 2 for k in range(j))
        L[j][j] = ca.sqrt(ca.fmax(d, 1e-12))
        for i in range(j + 1, K):
            L[i][j] = (C[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return ca.vertcat(*[ca.horzcat(*row) for row in L])


def _expected_softmax(m: ca.MX, L: ca.MX, k: int, nodes: np.ndarray, w: np.ndarray) -> ca.MX:
    """Σ_s w_s softmax(m + L ξ_s)_k for h = m + L ξ, ξ ~ N(0, I); m (K, 1), L (K, K)."""
    K = nodes.shape[1]
    H = ca.repmat(m, 1, nodes.shape[0]) + ca.mtimes(L, ca.DM(nodes.T))  # (K, S)
    gaps = H - ca.repmat(H[k, :], K, 1)  # h_j − h_k, row k is 0
    denom = ca.sum1(ca.exp(ca.fmin(gaps, _MAX_LOGIT_GAP)))  # (1, S), ≥ 1
    return ca.mtimes(1.0 / denom, ca.DM(w))


def softmax_mode_probability(
    snapshot: ModelSnapshot, variant: str = "paper", name: str | None = None,
    num_nodes: int | None = None, pessimism: float = 0.0,
) -> ca.Function:  # fmt: skip
    """Pr(α = k* | state distribution) under a K ≥ 3 softmax gating, as a CasADi Function.

    Inputs: ``mean`` (Ds, 1), ``cov`` (Ds, Ds; used by ``integrated`` only, PSD-guarded).
    Output: ``prob`` (1, 1). ``num_nodes``: Gauss–Hermite nodes per latent (default
    :func:`default_num_nodes`). ``pessimism`` κ ≥ 0 lowers the mean of h_{k*} by κ of its
    standard deviations (a lower confidence bound, as for K = 2); 0 is the probability.
    """
    if isinstance(pessimism, bool) or not (np.isfinite(pessimism) and pessimism >= 0):
        raise ValueError(f"pessimism must be a finite number >= 0; got {pessimism!r}")
    snapshot = _check_snapshot(snapshot)
    if variant not in MODE_PROBABILITY_VARIANTS:
        raise ValueError(f"variant must be one of {MODE_PROBABILITY_VARIANTS}; got {variant!r}")
    require_softmax_gating(snapshot)
    K, Ds = snapshot.num_experts, snapshot.state_dim
    nodes, w = gauss_hermite_rule(K, num_nodes or default_num_nodes(K))
    mu = ca.MX.sym("mean", Ds, 1)
    S_in = ca.MX.sym("cov", Ds, Ds)
    if variant == "paper":
        m, v = sparse_gp_expr(snapshot.gating, mu)
        L = ca.diag(ca.sqrt(ca.fmax(v, 0.0)))
    else:
        m, C, _ = moment_matching_expr(snapshot.gating, mu, psd_guard(Ds)(S_in))
        L = _chol(0.5 * (C + C.T), K)
    k = snapshot.desired_mode
    if pessimism > 0:
        shift = np.zeros((K, 1))
        shift[k] = float(pessimism)
        m = m - ca.DM(shift) * ca.sqrt(ca.sumsqr(L[k, :]))
    prob = _expected_softmax(m, L, k, nodes, w)
    return ca.Function(
        name or f"mode_probability_softmax_{variant}", [mu, S_in], [prob], ["mean", "cov"],
        ["prob"],
    )  # fmt: skip


def softmax_gating_entropy(
    snapshot: ModelSnapshot, kind: str = "joint", num_points: int = 16, jitter: float = 1e-6,
    name: str | None = None, num_nodes: int | None = None,
) -> ca.Function:  # fmt: skip
    """An exploration term over state means S̄ (Ds, N) for a K ≥ 3 softmax gating.

    * ``joint``: the joint entropy of all K gating functions over the trajectory,
      Σ_k log det(2πe (Σ_{h_k}(S̄, S̄) + jitter·I)) (the K posterior GPs are independent;
      for K = 2 the probit model has one function and this is Eq. 25).
    * ``myopic``: (1/N) Σ_t Σ_k ½ log(2πe σ²_{h_k}(s_t)).
    * ``aleatoric``: (1/N) Σ_t H_categorical(Pr(α_t = · | s_t)), each Pr(α_t = k) the
      ``paper`` probability of :func:`softmax_mode_probability`.
    """
    snapshot = _check_snapshot(snapshot)
    if kind not in ENTROPY_KINDS:
        raise ValueError(f"kind must be one of {ENTROPY_KINDS}; got {kind!r}")
    require_softmax_gating(snapshot)
    K, N, gp = snapshot.num_experts, int(num_points), snapshot.gating
    X = ca.MX.sym("means", snapshot.state_dim, N)
    if kind == "joint":
        logdet = spd_logdet(N)
        value = 0
        for k in range(K):
            _, cov = sparse_gp_joint_expr(gp, X, k)
            value = value + N * _LOG_2PIE + logdet(cov + jitter * ca.DM.eye(N))
    elif kind == "myopic":
        value = 0
        for k in range(K):
            Kzx = kernel_columns(gp, k, X)
            var = gp.variance[k] + ca.sum1(Kzx * ca.mtimes(ca.DM(gp.B[k]), Kzx))
            value = value + ca.sum2(0.5 * (_LOG_2PIE + ca.log(var))) / N
    else:
        nodes, w = gauss_hermite_rule(K, num_nodes or default_num_nodes(K))
        value = 0
        for t in range(N):
            m, v = sparse_gp_expr(gp, X[:, t])
            L = ca.diag(ca.sqrt(ca.fmax(v, 0.0)))
            for k in range(K):
                p = ca.fmax(_expected_softmax(m, L, k, nodes, w), 1e-300)
                value = value - p * ca.log(p) / N
    return ca.Function(
        name or f"gating_entropy_softmax_{kind}", [X], [value], ["means"], ["entropy"]
    )


#: the model.json meanings of the K >= 3 functions (contract.py uses them for K >= 3)
SOFTMAX_FORMULA = (
    "Pr(alpha = k | h) = softmax(h)_k over K latent gating GPs h_0..h_{K-1}; the expectation "
    "over a Gaussian h is a tensor-product Gauss-Hermite rule (n^K <= 1000 nodes)"
)
SOFTMAX_MEANINGS = {
    "mode_probability_paper": (
        "Pr(alpha = k* | state distribution) = E[softmax(h)_k*] for h ~ N(mu_h(mean), "
        "diag var_h(mean)), the K gating GPs at the state mean; cov is unused"
    ),
    "mode_probability_integrated": (
        "Pr(alpha = k* | state distribution) = E[softmax(h)_k*] for h(s), s ~ N(mean, cov), "
        "moment matched to a Gaussian (exact mean, full K x K covariance)"
    ),
    "gating_entropy_joint": (
        "sum over the K gating GPs of log det(2 pi e (Sigma_hk(S, S) + jitter I)) over the "
        "trajectory of state means (no factor 1/2)"
    ),
    "gating_entropy_myopic": "mean over t of sum_k 0.5 log(2 pi e var_hk(s_t))",
    "gating_entropy_aleatoric": (
        "mean over t of the categorical entropy of Pr(alpha_t = . | s_t) (paper variant)"
    ),
}
