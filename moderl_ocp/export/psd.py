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

    S = ½(A + Aᵀ). When S is positive definite (every pivot of its L D Lᵀ factorisation is
    > 0) the output is S itself, exactly, with exact first and second derivatives (the
    other branch is finite and piecewise linear, and is multiplied by zero). Otherwise the
    output is S + c·I with c = max(0, −min_i (S_ii − Σ_{j≠i} |S_ij|)), the Gershgorin
    bound, so the output is PSD and finite, and so are its derivatives everywhere. A
    diagonal (e.g. zero) PSD input passes unchanged; an indefinite or a singular,
    non-diagonally-dominant one is shifted. This is not the nearest PSD matrix: it only
    guarantees a valid covariance while an optimiser explores infeasible iterates.
    """
    A = ca.SX.sym("A", n, n)
    S = 0.5 * (A + A.T)
    # definiteness test: L D L' pivots, divisions kept finite; only compared, never differentiated
    tiny = 1e-300
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    definite = ca.SX(1)
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k] * d[k]
        d[j] = s
        definite = ca.logic_and(definite, s > 0)
        for i in range(j + 1, n):
            t = S[i, j]
            for k in range(j):
                t = t - L[i][k] * L[j][k] * d[k]
            L[i][j] = t / ca.fmax(s, tiny)
    lower = ca.mmin(ca.diag(S) - (ca.sum2(ca.fabs(S)) - ca.fabs(ca.diag(S))))
    shifted = S + ca.fmax(0, -lower) * ca.SX.eye(n)
    out = ca.if_else(definite, S, shifted)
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
