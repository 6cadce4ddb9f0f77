"""Violation marks: a memory of the states a run has seen outside the desired mode.

A mark is a state c_j where the agent attributed a transition to another mode. The marked
mode probability multiplies the model's Pr(α = k* | μ, Σ) by a clearance factor, the
product over the marks of the expected clearance from each,

    m(μ, Σ) = Π_j (1 − E_{s ~ N(μ, Σ)} exp(−‖s − c_j‖² / (2ℓ²))),

with the Gaussian expectation in closed form,
|I + Σ/ℓ²|^{−1/2} exp(−½ (μ − c_j)ᵀ (Σ + ℓ² I)⁻¹ (μ − c_j)). At a mark itself (Σ = 0) the
factor is 0; it is within 1 − 10⁻² of 1 beyond about 3ℓ. The gating GP smooths a sharp
corner or a thin tip, so a plan can sit on its level where the true boundary cuts in;
the marks keep the plans off the spots where that was seen, whatever the next retraining
believes.

The distance is over the coordinates the modes depend on, when the task names them
(``Task.mode_axes``: a point mass's position), else over the whole state. Over the whole
state of a 4-state system a mark would also mark the velocity it was seen at, and a state
distribution widened by a mode margin r reaches at most 1 − (ℓ²/(ℓ² + r²))^{d/2} at a mark
(0.64 for d = 2 coordinates, 0.87 for d = 4, at ℓ = 0.15 and r = 0.2): on the two position
coordinates a mark binds at the exploring levels (0.7, 0.9) too, not at the exploit level
only.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from moderl_ocp.checks import finite_number, state_indices

#: the agent keeps no mark within this many ℓ of the start (D0 is in the desired mode)
START_CLEARANCE = 3.0


def check_marks(marks: object, state_dim: int, length: object) -> np.ndarray:
    """The (N, Ds) float64 marks and a check of the length ℓ > 0; ValueError naming the
    argument, its value and what is accepted."""
    finite_number("marks length", length, low=0.0, low_open=True)
    pts = np.asarray(marks, dtype=np.float64)
    if pts.size == 0:
        return np.zeros((0, state_dim))
    if pts.ndim != 2 or pts.shape[1] != state_dim:
        raise ValueError(
            f"marks must be an (N, {state_dim}) array of states; got shape {pts.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise ValueError("marks must be finite states; got a NaN or an infinity")
    return pts


def mark_axes(axes: tuple[int, ...] | None, state_dim: int) -> list[int]:
    """The state indices a mark's distance is measured on (all for None); ValueError for
    indices outside 0..state_dim−1 or repeated."""
    idx = state_indices("mark axes", axes, state_dim)
    return list(range(state_dim)) if idx is None else list(idx)


def clearance_factor(
    mean: np.ndarray, cov: np.ndarray, marks: np.ndarray, length: float,
    axes: tuple[int, ...] | None = None,
) -> float:  # fmt: skip
    """m(μ, Σ) in NumPy on the coordinates ``axes`` (None: all), the reference the symbolic
    factor is tested against."""
    full = np.asarray(mean, dtype=np.float64).reshape(-1)
    idx = mark_axes(axes, full.size)
    mu = full[idx]
    S = np.asarray(cov, dtype=np.float64)[np.ix_(idx, idx)] + length**2 * np.eye(mu.size)
    coef = np.sqrt(length ** (2 * mu.size) / np.linalg.det(S))
    out = 1.0
    for c in np.asarray(marks, dtype=np.float64).reshape(-1, full.size)[:, idx]:
        d = mu - c
        out *= 1.0 - coef * np.exp(-0.5 * d @ np.linalg.solve(S, d))
    return float(out)


def marked_mode_probability(
    prob: ca.Function, marks: object, length: float, axes: tuple[int, ...] | None = None
) -> ca.Function:
    """``prob`` ``(mean (Ds,1), cov (Ds,Ds)) -> (1,1)`` times the clearance factor of
    ``marks`` (N, Ds) at length ``length`` on the coordinates ``axes`` (None: all;
    ``prob`` itself for no marks)."""
    ds = prob.size1_in(0)
    pts = check_marks(marks, ds, length)
    if len(pts) == 0:
        return prob
    idx = mark_axes(axes, ds)
    d = len(idx)
    mu, cov = ca.MX.sym("mean", ds, 1), ca.MX.sym("cov", ds, ds)
    S = cov[idx, idx] + length**2 * ca.DM.eye(d)
    coef = ca.sqrt(length ** (2 * d) / ca.det(S))
    D = ca.repmat(mu[idx], 1, len(pts)) - ca.DM(pts[:, idx].T)  # (d, N)
    q = ca.sum1(D * ca.solve(S, D))  # (1, N) squared Mahalanobis distances
    hits = 1.0 - coef * ca.exp(-0.5 * q)
    factor = hits[0]
    for j in range(1, len(pts)):
        factor = factor * hits[j]
    return ca.Function(
        f"{prob.name()}_marked", [mu, cov], [prob(mu, cov) * factor], ["mean", "cov"], ["prob"]
    )


def merge_marks(
    old: np.ndarray, new: np.ndarray, length: float, axes: tuple[int, ...] | None = None
) -> np.ndarray:
    """``old`` with the states of ``new`` that lie farther than ℓ/2 (on ``axes``; None: all)
    from every mark kept so far (nearby marks add little but cost a factor each)."""
    idx = mark_axes(axes, new.shape[1])
    out = [np.asarray(m, dtype=np.float64) for m in np.asarray(old).reshape(-1, new.shape[1])]
    for s in np.asarray(new, dtype=np.float64):
        if all(np.linalg.norm(s[idx] - m[idx]) > 0.5 * length for m in out):
            out.append(s)
    return np.asarray(out).reshape(-1, new.shape[1])
