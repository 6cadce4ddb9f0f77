"""Random (untrained but valid) snapshots for tests and benchmarks, without GPflow."""

from __future__ import annotations

import numpy as np

from moderl_ocp.export.from_gpflow import precompute_posterior
from moderl_ocp.export.snapshots import ModelSnapshot, SparseGPSnapshot

__all__ = ["random_model_snapshot", "random_sparse_gp"]


def random_sparse_gp(
    input_dim: int,
    output_dim: int,
    num_inducing: int,
    seed: int = 0,
    low: float = -3.0,
    high: float = 3.0,
    likelihood: str = "gaussian",
    whiten: bool = True,
    lengthscale_range: tuple[float, float] = (0.7, 1.5),
) -> SparseGPSnapshot:
    """A SparseGPSnapshot with Z ~ U(low, high)^D, random ARD lengthscales and posterior.

    The variational covariance is shrunk (q_sqrt ≈ 0.3·I + noise) as after training.
    """
    rng = np.random.default_rng(seed)
    D, P, M = input_dim, output_dim, num_inducing
    Z = rng.uniform(low, high, (M, D))
    variance = rng.uniform(0.5, 1.5, P)
    lengthscales = rng.uniform(*lengthscale_range, (P, D))
    q_mu = rng.normal(size=(M, P))
    q_sqrt = np.stack(
        [np.tril(0.05 * rng.normal(size=(M, M)), -1) + 0.3 * np.eye(M) for _ in range(P)]
    )
    jitter = 1e-6
    alpha, B = precompute_posterior(variance, lengthscales, Z, q_mu, q_sqrt, whiten, jitter)
    return SparseGPSnapshot(
        variance=variance,
        lengthscales=lengthscales,
        Z=Z,
        mean_constant=rng.normal(scale=0.1, size=P) if likelihood == "gaussian" else np.zeros(P),
        alpha=alpha,
        B=B,
        q_mu=q_mu,
        q_sqrt=q_sqrt,
        likelihood_variance=rng.uniform(0.001, 0.01, P) if likelihood == "gaussian" else None,
        likelihood=likelihood,
        whiten=whiten,
        jitter=jitter,
    )


def random_model_snapshot(
    state_dim: int = 2,
    action_dim: int = 2,
    num_experts: int = 2,
    num_inducing: int = 50,
    num_inducing_gating: int = 90,
    desired_mode: int = 0,
    seed: int = 0,
) -> ModelSnapshot:
    """A random K-expert model of the paper's sizes by default (D = 4, P = 2, M_f = 50, M_h = 90)."""
    D = state_dim + action_dim
    experts = tuple(
        random_sparse_gp(D, state_dim, num_inducing, seed=seed + 1 + k) for k in range(num_experts)
    )
    gating = random_sparse_gp(
        state_dim,
        1 if num_experts == 2 else num_experts,
        num_inducing_gating,
        seed=seed + 100,
        likelihood="bernoulli_probit",
        lengthscale_range=(0.8, 0.8),
    )
    return ModelSnapshot(
        experts=experts,
        gating=gating,
        desired_mode=desired_mode,
        state_dim=state_dim,
        action_dim=action_dim,
        gating_sign=1.0 if desired_mode == 0 else -1.0,
    )
