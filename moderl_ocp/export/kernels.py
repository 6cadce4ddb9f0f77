"""Squared-exponential (ARD) kernel in numpy."""

from __future__ import annotations

import numpy as np

__all__ = ["se_kernel"]


def se_kernel(
    X1: np.ndarray, X2: np.ndarray, variance: float, lengthscales: np.ndarray
) -> np.ndarray:
    """k(x, x') = σ² exp(−½ Σ_d (x_d − x'_d)² / ℓ_d²) for (N1, D) and (N2, D) → (N1, N2)."""
    A = np.asarray(X1, dtype=np.float64) / lengthscales
    C = np.asarray(X2, dtype=np.float64) / lengthscales
    r2 = (A**2).sum(1)[:, None] + (C**2).sum(1)[None, :] - 2.0 * A @ C.T
    return variance * np.exp(-0.5 * np.maximum(r2, 0.0))
