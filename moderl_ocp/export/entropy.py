"""Exploration terms over a trajectory of state means (paper Eqs. 16–17, 23–25)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from moderl_ocp.export.mode import normal_cdf, require_binary_gating
from moderl_ocp.export.moments import _check_snapshot
from moderl_ocp.export.psd import spd_logdet
from moderl_ocp.export.snapshots import ModelSnapshot
from moderl_ocp.export.sparse_gp import kernel_columns, sparse_gp_joint_expr

__all__ = ["ENTROPY_KINDS", "gating_entropy"]

from moderl_ocp.words import ENTROPY_KINDS  # noqa: E402  (re-exported)

_LOG_2PIE = float(np.log(2.0 * np.pi * np.e))


def gating_entropy(
    snapshot: ModelSnapshot,
    kind: str = "joint",
    num_points: int = 16,
    jitter: float = 1e-6,
    name: str | None = None,
) -> ca.Function:
    """An exploration term over state means S̄ = (s_0, …, s_T), as a CasADi Function.

    Input: ``means`` (Ds, N) with N = ``num_points`` = T + 1 (one state per column).
    Output: ``entropy`` (1, 1):

    * ``joint``: log det(2πe (Σ_h(S̄, S̄) + jitter·I)) = N log(2πe) + 2 Σ log diag chol(·),
      with Σ_h the sparse-GP joint covariance of the gating function (Eq. 25). No factor ½
      (the paper's objective, Eq. 16). The Cholesky is an unrolled SX Function, so first and
      second derivatives are exact.
    * ``myopic``: (1/N) Σ_t ½ log(2πe σ²_h(s_t)).
    * ``aleatoric``: (1/N) Σ_t H_Bernoulli(Pr(α_t = k* | s_t)), with the paper's probit
      probability Φ(sign μ_h / √(1 + σ²_h)).

    K ≥ 3 (softmax gating): :func:`moderl_ocp.export.multimode.softmax_gating_entropy`.
    """
    snapshot = _check_snapshot(snapshot)
    if kind not in ENTROPY_KINDS:
        raise ValueError(f"kind must be one of {ENTROPY_KINDS}; got {kind!r}")
    if isinstance(num_points, bool) or not isinstance(num_points, int | np.integer):
        raise TypeError(f"num_points must be an int (T + 1); got {type(num_points).__name__}")
    if num_points < 1:
        raise ValueError(f"num_points must be >= 1 (T + 1); got {num_points}")
    if not (np.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter must be a non-negative number; got {jitter!r}")
    if snapshot.num_experts > 2:
        from moderl_ocp.export.multimode import softmax_gating_entropy

        return softmax_gating_entropy(snapshot, kind, int(num_points), jitter, name)
    N = int(num_points)
    gp = snapshot.gating
    X = ca.MX.sym("means", snapshot.state_dim, N)
    if kind == "joint":
        _, cov = sparse_gp_joint_expr(gp, X, 0)
        value = N * _LOG_2PIE + spd_logdet(N)(cov + jitter * ca.DM.eye(N))
    else:
        Kzx = kernel_columns(gp, 0, X)  # (M, N)
        var = gp.variance[0] + ca.sum1(Kzx * ca.mtimes(ca.DM(gp.B[0]), Kzx))  # (1, N)
        if kind == "myopic":
            value = ca.sum2(0.5 * (_LOG_2PIE + ca.log(var))) / N
        else:
            require_binary_gating(snapshot)
            mean = ca.mtimes(ca.DM(gp.alpha[:, 0]).T, Kzx) + gp.mean_constant[0]
            p = normal_cdf(snapshot.gating_sign * mean / ca.sqrt(1.0 + var))
            p = ca.fmin(ca.fmax(p, 1e-300), 1.0)
            q = ca.fmax(1.0 - p, 1e-300)
            value = ca.sum2(-p * ca.log(p) - q * ca.log(q)) / N
    return ca.Function(name or f"gating_entropy_{kind}", [X], [value], ["means"], ["entropy"])
