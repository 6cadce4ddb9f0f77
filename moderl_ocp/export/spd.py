"""Small symmetric-positive-definite helpers as SX Functions, called from MX graphs.

CasADi has no differentiable Cholesky for MX. For the small dense matrices the export
needs (D×D input covariances, the (T+1)×(T+1) gating covariance), an unrolled Cholesky in
SX is cheap (n³/6 operations), exact, and has exact first and second derivatives. Each
helper is built once per size and embedded into the MX graphs as a single call node.
"""

from __future__ import annotations

from functools import cache

import casadi as ca

__all__ = ["psd_guard", "spd_inverse_logdet", "spd_logdet"]


def _cholesky(A: ca.SX) -> ca.SX:
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        L[j][j] = ca.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t = t - L[i][k] * L[j][k]
            L[i][j] = t / L[j][j]
    out = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(i + 1):
            out[i, j] = L[i][j]
    return out


@cache
def psd_guard(n: int) -> ca.Function:
    """Function ``psd_guard_n``: any (n, n) matrix → a symmetric PSD matrix.

    S = ½(A + Aᵀ) is factorised as L D Lᵀ (unit lower-triangular L, pivots d_j). When every
    pivot is > 0 (S is positive definite) the output is S itself: exactly, in value and in
    first and second derivatives (the other branch is finite and multiplied by zero).
    Otherwise the output is L D₊ Lᵀ, with negative pivots clipped to 0 and the columns of
    zero (or tiny) pivots dropped: PSD, finite for finite input, and equal to S (to
    rounding) whenever S is PSD but singular. An indefinite S is *not* projected onto the
    nearest PSD matrix in the Frobenius norm; the map only guarantees a valid covariance.
    """
    A = ca.SX.sym("A", n, n)
    S = 0.5 * (A + A.T)
    scale = ca.sum1(ca.fabs(ca.diag(S)))  # trace of |diag|, the threshold's scale
    tiny = 1e-14 * scale + 1e-300
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    dplus = [None] * n
    definite = ca.SX(1)
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k] * dplus[k]
        d[j] = s
        dplus[j] = ca.if_else(s >= 0, s, 0)
        definite = ca.logic_and(definite, s > 0)
        keep = s > tiny
        for i in range(j + 1, n):
            t = S[i, j]
            for k in range(j):
                t = t - L[i][k] * L[j][k] * dplus[k]
            L[i][j] = ca.if_else(keep, t / ca.fmax(s, tiny), 0)
        L[j][j] = ca.SX(1)
    Lm = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(i + 1):
            Lm[i, j] = L[i][j]
    clipped = ca.mtimes(ca.mtimes(Lm, ca.diag(ca.vertcat(*dplus))), Lm.T)
    out = ca.if_else(definite, S, clipped)
    return ca.Function(f"psd_guard_{n}", [A], [out], ["A"], ["S"])


@cache
def spd_inverse_logdet(n: int) -> ca.Function:
    """Function ``spd_inv_logdet_n``: A (n, n) SPD (lower triangle read) → inv (n, n), logdet (1, 1)."""
    A = ca.SX.sym("A", n, n)
    L = _cholesky(A)
    Linv = ca.SX.zeros(n, n)  # forward substitution, column by column of I
    for c in range(n):
        for i in range(c, n):
            t = 1.0 if i == c else 0.0
            for k in range(c, i):
                t = t - L[i, k] * Linv[k, c]
            Linv[i, c] = t / L[i, i]
    inv = ca.mtimes(Linv.T, Linv)
    logdet = 2.0 * ca.sum1(ca.log(ca.diag(L)))
    return ca.Function(f"spd_inv_logdet_{n}", [A], [inv, logdet], ["A"], ["inv", "logdet"])


@cache
def spd_logdet(n: int) -> ca.Function:
    """Function ``spd_logdet_n``: A (n, n) SPD (lower triangle read) → log det A (1, 1)."""
    A = ca.SX.sym("A", n, n)
    L = _cholesky(A)
    logdet = 2.0 * ca.sum1(ca.log(ca.diag(L)))
    return ca.Function(f"spd_logdet_{n}", [A], [logdet], ["A"], ["logdet"])
