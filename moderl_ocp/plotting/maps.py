"""Gating-network maps over the state domain, from a model snapshot (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import norm


@dataclass(frozen=True)
class GatingMaps:
    """Gating quantities on a regular grid.

    Attributes:
        x: (nx,) grid abscissae.
        y: (ny,) grid ordinates.
        mode_prob: (ny, nx) Pr(α = k* | s).
        h_mean: (ny, nx) mean of the desired mode's gating function (sign-adjusted).
        h_var: (ny, nx) its variance (epistemic uncertainty).
        epistemic_entropy: (ny, nx) ½ log(2πe σ²_h), entropy of h_{k*}(s) (K ≥ 3: the sum
            over the K gating functions).
        aleatoric_entropy: (ny, nx) Bernoulli (K ≥ 3: categorical) entropy of α.
    """

    x: np.ndarray
    y: np.ndarray
    mode_prob: np.ndarray
    h_mean: np.ndarray
    h_var: np.ndarray
    epistemic_entropy: np.ndarray
    aleatoric_entropy: np.ndarray


def gating_maps(snapshot, low, high, resolution: int = 80, embed=None) -> GatingMaps:
    """Evaluate the gating GP of ``snapshot`` on a ``resolution``² grid over [low, high].

    ``embed`` maps the (N, 2) grid points to (N, Ds) states (a
    :class:`~moderl_ocp.envs.projection.Projection`'s ``embed``) when Ds ≠ 2."""
    from moderl_ocp.export.numeric import predict

    x = np.linspace(low[0], high[0], resolution)
    y = np.linspace(low[1], high[1], resolution)
    X, Y = np.meshgrid(x, y)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    if embed is not None:
        pts = embed(pts)
    mean, var = predict(snapshot.gating, pts)
    if snapshot.gating.output_dim > 1:  # K >= 3 softmax gating: h_{k*}, all K for entropies
        p_all = _expected_softmax(mean, var)
        p = p_all[:, snapshot.desired_mode]
        pc = np.clip(p_all, 1e-12, 1.0)
        aleatoric = -(pc * np.log(pc)).sum(1)
        epistemic = (0.5 * np.log(2 * np.pi * np.e * var)).sum(1)
        mean, var = mean[:, snapshot.desired_mode], var[:, snapshot.desired_mode]
    else:
        mean = snapshot.gating_sign * mean[:, 0]
        var = var[:, 0]
        p = norm.cdf(mean / np.sqrt(1.0 + var))
        pc = np.clip(p, 1e-12, 1 - 1e-12)
        aleatoric = -(pc * np.log(pc) + (1 - pc) * np.log(1 - pc))
        epistemic = 0.5 * np.log(2 * np.pi * np.e * var)
    shape = X.shape
    return GatingMaps(
        x, y, p.reshape(shape), mean.reshape(shape), var.reshape(shape),
        epistemic.reshape(shape), aleatoric.reshape(shape),
    )  # fmt: skip


def _expected_softmax(mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """(N, K) E[softmax(h)] for h ~ N(mean, diag var) (N, K), by the export's rule."""
    from moderl_ocp.export.multimode import default_num_nodes, gauss_hermite_rule

    nodes, w = gauss_hermite_rule(mean.shape[1], default_num_nodes(mean.shape[1]))
    h = mean[:, None, :] + np.sqrt(var)[:, None, :] * nodes[None]  # (N, S, K)
    e = np.exp(h - h.max(-1, keepdims=True))
    return np.einsum("nsk,s->nk", e / e.sum(-1, keepdims=True), w)
