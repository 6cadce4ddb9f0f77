"""CasADi (MX) sparse-GP predictions: marginal mean/variance and the joint over N inputs.

Every constant (Z scaled by the lengthscales, Kzz⁻¹m, Kzz⁻¹(S − Kzz)Kzz⁻¹) is embedded once
as a ``casadi.DM``; the kernel vector over all M inducing inputs is one matrix expression.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from moderl_ocp.export.snapshots import SUPPORTED_KERNELS, ModelSnapshot, SparseGPSnapshot

__all__ = ["as_sparse_gp", "sparse_gp_function", "sparse_gp_joint_function"]


def as_sparse_gp(gp: Any, name: str = "gp") -> SparseGPSnapshot:
    """``gp`` as a :class:`SparseGPSnapshot` (a GPflow SVGP is converted with its kernels checked)."""
    if isinstance(gp, SparseGPSnapshot):
        return gp
    if type(gp).__module__.startswith("gpflow"):
        from moderl_ocp.export.from_gpflow import from_gpflow_svgp

        return from_gpflow_svgp(gp)
    if isinstance(gp, ModelSnapshot):
        raise TypeError(
            f"{name} must be one sparse GP (e.g. snapshot.experts[k] or snapshot.gating), "
            "not a whole ModelSnapshot"
        )
    raise TypeError(
        f"{name} must be a SparseGPSnapshot or a gpflow.models.SVGP with kernels "
        f"{', '.join(SUPPORTED_KERNELS)}; got {type(gp).__name__}"
    )


def kernel_columns(gp: SparseGPSnapshot, p: int, X: ca.MX) -> ca.MX:
    """k_p(Z, X) as an (M, N) MX for inputs X (D, N)."""
    inv_ls = 1.0 / gp.lengthscales[p]
    Zs = gp.Z * inv_ls  # (M, D) constant
    M, N = gp.num_inducing, X.shape[1]
    Xs = ca.mtimes(ca.DM(np.diag(inv_ls)), X)  # (D, N)
    if N == 1:
        diff = ca.DM(Zs) - ca.repmat(Xs.T, M, 1)
        r2 = ca.sum2(diff * diff)
    else:
        zn = ca.DM((Zs**2).sum(1))  # (M, 1)
        r2 = ca.repmat(zn, 1, N) + ca.repmat(ca.sum1(Xs * Xs), M, 1) - 2 * ca.mtimes(ca.DM(Zs), Xs)
        r2 = ca.fmax(r2, 0)
    return gp.variance[p] * ca.exp(-0.5 * r2)


def kernel_matrix(gp: SparseGPSnapshot, p: int, X: ca.MX) -> ca.MX:
    """k_p(X, X) as an (N, N) MX for X (D, N) (symmetric; exact ones on the diagonal)."""
    inv_ls = 1.0 / gp.lengthscales[p]
    Xs = ca.mtimes(ca.DM(np.diag(inv_ls)), X)
    N = X.shape[1]
    sq = ca.sum1(Xs * Xs)  # (1, N)
    r2 = ca.repmat(sq.T, 1, N) + ca.repmat(sq, N, 1) - 2 * ca.mtimes(Xs.T, Xs)
    r2 = ca.fmax(r2, 0)
    K = gp.variance[p] * ca.exp(-0.5 * r2)
    # exact σ² on the diagonal, symmetric by construction
    off = ca.tril(K, False)
    return off + off.T + gp.variance[p] * ca.DM.eye(N)


def _check_output(gp: SparseGPSnapshot, output: int) -> int:
    if isinstance(output, bool) or not isinstance(output, int | np.integer):
        raise TypeError(f"output must be an int; got {type(output).__name__}")
    if not 0 <= output < gp.output_dim:
        raise ValueError(f"output must be in 0..{gp.output_dim - 1}; got {output}")
    return int(output)


def sparse_gp_expr(gp: SparseGPSnapshot, x: ca.MX) -> tuple[ca.MX, ca.MX]:
    """Marginal mean (P, 1) and variance (P, 1) expressions at x (D, 1)."""
    means, variances = [], []
    cache: dict[tuple, ca.MX] = {}
    for p in range(gp.output_dim):
        key = (gp.variance[p], *gp.lengthscales[p])
        if key not in cache:
            cache[key] = kernel_columns(gp, p, x)
        k = cache[key]
        means.append(ca.dot(ca.DM(gp.alpha[:, p]), k) + gp.mean_constant[p])
        variances.append(gp.variance[p] + ca.dot(k, ca.mtimes(ca.DM(gp.B[p]), k)))
    return ca.vertcat(*means), ca.vertcat(*variances)


def sparse_gp_function(gp: Any, name: str = "sparse_gp") -> ca.Function:
    """Posterior of the latent f at one input, as a CasADi Function.

    Inputs: ``x`` (D, 1). Outputs: ``mean`` (P, 1) (with the mean constant), ``var`` (P, 1)
    (latent variance, no likelihood noise). Equals GPflow's ``predict_f(full_cov=False)``.

    Args:
        gp: a :class:`SparseGPSnapshot` or a ``gpflow.models.SVGP``.
        name: the Function's name (a C identifier).
    """
    gp = as_sparse_gp(gp)
    x = ca.MX.sym("x", gp.input_dim, 1)
    mean, var = sparse_gp_expr(gp, x)
    return ca.Function(name, [x], [mean, var], ["x"], ["mean", "var"])


def sparse_gp_joint_expr(gp: SparseGPSnapshot, X: ca.MX, output: int) -> tuple[ca.MX, ca.MX]:
    """Mean (N, 1) and full covariance (N, N) expressions of output ``output`` at X (D, N)."""
    Kzx = kernel_columns(gp, output, X)  # (M, N)
    mean = ca.mtimes(Kzx.T, ca.DM(gp.alpha[:, output])) + gp.mean_constant[output]
    cov = kernel_matrix(gp, output, X) + ca.mtimes(Kzx.T, ca.mtimes(ca.DM(gp.B[output]), Kzx))
    return mean, cov


def sparse_gp_joint_function(
    gp: Any, num_points: int, output: int = 0, name: str = "sparse_gp_joint"
) -> ca.Function:
    """Joint posterior of one latent output over N inputs, as a CasADi Function.

    Inputs: ``X`` (D, N), one input per column. Outputs: ``mean`` (N, 1), ``cov`` (N, N) of
    latent output ``output``. Equals GPflow's ``predict_f(full_cov=True)[1][output]``.
    """
    gp = as_sparse_gp(gp)
    if isinstance(num_points, bool) or not isinstance(num_points, int | np.integer):
        raise TypeError(f"num_points must be an int; got {type(num_points).__name__}")
    if num_points < 1:
        raise ValueError(f"num_points must be >= 1; got {num_points}")
    output = _check_output(gp, output)
    X = ca.MX.sym("X", gp.input_dim, int(num_points))
    mean, cov = sparse_gp_joint_expr(gp, X, output)
    return ca.Function(name, [X], [mean, cov], ["X"], ["mean", "cov"])
