"""Moving inducing inputs onto the data as it grows, without changing what the model predicts.

The paper samples every inducing set from the initial data D0 and leaves it there. In the
MBRL loop the agent explores far from D0, and a gating network whose 90 inducing inputs
all sit in the initial region can hardly represent a boundary found later: one turbulent
transition 3 units away barely moves it. :func:`refresh_gating_inducing` moves
the gating's inducing inputs to a space-filling subset of all visited states and carries
the current posterior over, so the refresh itself changes no prediction at the new
inputs; training then continues from there.
"""

from __future__ import annotations

import gpflow
import numpy as np

from moderl_ocp.dynamics._checks import as_matrix, positive_int
from moderl_ocp.dynamics.model import MixtureOfSVGPExperts
from moderl_ocp.dynamics.svgp import inducing_points, latent_kernels


def farthest_point_subset(points: np.ndarray, size: int, seed: int = 0) -> np.ndarray:
    """Indices (size,) of a greedy farthest-point subset of ``points`` (N, D).

    The first point is drawn with ``seed``; every next one is the point farthest from
    those chosen so far, so the subset covers the data's extent rather than its density.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    size = positive_int("size", size)
    if size > n:
        raise ValueError(f"size={size} exceeds the number of points ({n})")
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(n))]
    dist = np.sum((pts - pts[chosen[0]]) ** 2, axis=1)
    for _ in range(size - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.sum((pts - pts[nxt]) ** 2, axis=1))
    return np.array(chosen)


def move_inducing_inputs(svgp: gpflow.models.SVGP, new_z: np.ndarray) -> None:
    """Set ``svgp``'s inducing inputs to ``new_z`` (M, D) and project q(u) onto them.

    The new q(u') is the current posterior of the latent GP(s) at ``new_z`` (its mean and
    full covariance per latent), whitened with the new K_u'u'. Predictions at ``new_z``
    are unchanged; elsewhere they change only by what the new set cannot represent.
    The number of inducing points must stay the same (the variables keep their shapes).
    """
    z_old = inducing_points(svgp).Z.numpy()
    z = np.asarray(new_z, dtype=np.float64)
    if z.shape != z_old.shape:
        raise ValueError(f"new_z must have shape {z_old.shape}; got {z.shape}")
    if not svgp.whiten:
        raise ValueError("move_inducing_inputs supports whitened SVGPs only")
    mean, cov = svgp.predict_f(z, full_cov=True)  # (M, L), (L, M, M)
    mean = mean.numpy()
    if svgp.mean_function is not None:
        mean = mean - svgp.mean_function(z).numpy()
    cov = cov.numpy()
    jitter = gpflow.config.default_jitter()
    q_mu = np.zeros_like(mean)
    q_sqrt = np.zeros_like(cov)
    m = len(z)
    for latent, kern in enumerate(latent_kernels(svgp)):
        chol = np.linalg.cholesky(kern(z).numpy() + jitter * np.eye(m))
        q_mu[:, latent] = np.linalg.solve(chol, mean[:, latent])
        inv = np.linalg.solve(chol, np.eye(m))
        s = inv @ cov[latent] @ inv.T
        s = 0.5 * (s + s.T)
        w, v = np.linalg.eigh(s)
        s = (v * np.clip(w, 1e-10, None)) @ v.T
        q_sqrt[latent] = np.linalg.cholesky(s + 1e-12 * np.eye(m))
    inducing_points(svgp).Z.assign(z)
    svgp.q_mu.assign(q_mu)
    svgp.q_sqrt.assign(q_sqrt)


def refresh_gating_inducing(
    model: MixtureOfSVGPExperts, states: np.ndarray, seed: int = 0
) -> np.ndarray:
    """Move the gating network's M_h inducing inputs to a farthest-point subset of the
    visited ``states`` (N, Ds), carrying the posterior over; returns the new inputs (M_h, Ds).

    When ``states`` holds fewer than M_h distinct rows, the current inducing inputs are
    candidates too (so D0's many repeated start states are no obstacle).
    """
    s = as_matrix("states", states, model.state_dim)
    m = model.num_inducing_gating
    candidates = np.unique(s, axis=0)
    if len(candidates) < m:
        old = inducing_points(model.gating).Z.numpy()
        candidates = np.unique(np.vstack([candidates, old]), axis=0)
    z = candidates[farthest_point_subset(candidates, m, seed=seed)]
    move_inducing_inputs(model.gating, z)
    return z
