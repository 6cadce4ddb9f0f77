"""Numpy-facing predictions of a trained mixture (what planning, simulation and plots need).

Conventions: states (N, Ds), actions (N, Du), inputs ŝ = (s, a) (N, D); K experts,
P = Ds outputs, G gating functions (1 for K = 2, K otherwise). All outputs are float64
numpy arrays.
"""

from __future__ import annotations

import numpy as np
import tensorflow as tf
from scipy.special import ndtr

from moderl_ocp.dynamics._checks import as_matrix, positive_int
from moderl_ocp.dynamics.protocol import MixtureLike
from moderl_ocp.dynamics.svgp import stacked_marginals, svgp_marginals


def experts_f(model: MixtureLike, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latent f_k at ŝ: mean and *epistemic* variance, both (K, N, P) (= GPflow's ``predict_f``)."""
    x = as_matrix("inputs", inputs, model.input_dim)
    mean, var = stacked_marginals(model.experts, tf.constant(x))
    return mean.numpy(), var.numpy()


def experts_delta(model: MixtureLike, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Δs under each expert: mean (K, N, P) and total variance (K, N, P) = epistemic + σ²_k.

    The aleatoric part alone is :attr:`MixtureLike.noise_variances` (K, P).
    """
    mean, var = experts_f(model, inputs)
    return mean, var + model.noise_variances[:, None, :]


def gating_moments(model: MixtureLike, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gating function(s) h at s: mean and (epistemic) variance, both (N, G) (= ``predict_f``)."""
    s = as_matrix("states", states, model.state_dim)
    mean, var = svgp_marginals(model.gating, tf.constant(s))
    return mean.numpy(), var.numpy()


def mode_probability(
    model: MixtureLike,
    states: np.ndarray,
    num_samples: int = 2000,
    seed: int = 0,
) -> np.ndarray:
    """Pr(α = k | s) marginalising q(h): (N, Ds) → (N, K), rows sum to 1.

    K = 2, closed form: Pr(α = 0 | s) = Φ(μ_h / √(1 + σ²_h)), Pr(α = 1 | s) = 1 − that.
    K > 2: Monte Carlo over q(h) with ``num_samples`` draws (fixed ``seed``, so the result
    is deterministic); ``num_samples`` and ``seed`` are ignored for K = 2.
    """
    mean, var = gating_moments(model, states)
    if model.num_experts == 2:
        p0 = ndtr(mean[:, 0] / np.sqrt(1.0 + var[:, 0]))
        return np.stack([p0, 1.0 - p0], axis=1)
    num_samples = positive_int("num_samples", num_samples)
    rng = np.random.default_rng(seed)
    probs, done = np.zeros_like(mean), 0
    while done < num_samples:  # chunks of 500 draws bound the memory
        chunk = min(500, num_samples - done)
        h = mean[None] + np.sqrt(var)[None] * rng.standard_normal((chunk, *mean.shape))
        w = np.exp(h - h.max(axis=-1, keepdims=True))
        probs += (w / w.sum(axis=-1, keepdims=True)).sum(axis=0)
        done += chunk
    return probs / num_samples


def mode_entropy(model: MixtureLike, states: np.ndarray, **kwargs) -> np.ndarray:
    """(N,) entropy −Σ_k p_k log p_k (nats) of the mode indicator: its aleatoric uncertainty."""
    p = mode_probability(model, states, **kwargs)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log(p), 0.0)
    return terms.sum(axis=1)


def _state_action_inputs(
    model: MixtureLike, states: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    s = as_matrix("states", states, model.state_dim)
    a = as_matrix("actions", actions, model.action_dim)
    if a.shape[0] != s.shape[0]:
        raise ValueError(
            f"states and actions must have the same number of rows; got {s.shape[0]} and {a.shape[0]}"
        )
    return s, np.concatenate([s, a], axis=1)


def next_state_moments(
    model: MixtureLike, states: np.ndarray, actions: np.ndarray, **kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance (N, Ds) of s' = s + Δs under the full mixture (per dimension).

    mean = s + Σ_k p_k μ_k,  var = Σ_k p_k (v_k + μ_k²) − (Σ_k p_k μ_k)²  with
    p_k = Pr(α = k | s), μ_k and v_k the mean and total variance of Δs under expert k.
    """
    s, x = _state_action_inputs(model, states, actions)
    p = mode_probability(model, s, **kwargs).T[:, :, None]  # (K, N, 1)
    mu, var = experts_delta(model, x)
    mean_delta = (p * mu).sum(axis=0)
    second = (p * (var + mu**2)).sum(axis=0)
    return s + mean_delta, np.maximum(second - mean_delta**2, 0.0)


def sample_next_state(
    model: MixtureLike,
    states: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """One draw (N, Ds) of s' under the full mixture, independently for every row.

    For each row: α ~ Pr(α | s), then Δs ~ N(μ_α, v_α) with the marginal (epistemic +
    noise) variance of expert α at ŝ. Rows are independent (no joint function sample).
    """
    s, x = _state_action_inputs(model, states, actions)
    rng = np.random.default_rng(rng)
    p = mode_probability(model, s)
    mu, var = experts_delta(model, x)
    u = rng.uniform(size=(s.shape[0], 1))
    modes = np.minimum((u > np.cumsum(p, axis=1)).sum(axis=1), model.num_experts - 1)
    rows = np.arange(s.shape[0])
    return s + mu[modes, rows] + np.sqrt(var[modes, rows]) * rng.standard_normal(s.shape)


def responsibilities(
    model: MixtureLike,
    states: np.ndarray,
    actions: np.ndarray,
    next_states: np.ndarray,
) -> np.ndarray:
    """Posterior Pr(α = k | s, a, s') of every observed transition: (N,) rows → (N, K).

    Bayes' rule with the gating prior Pr(α = k | s) and each expert's marginal likelihood
    N(s' − s; μ_k(ŝ), v_k(ŝ)) (epistemic + noise variance, per dimension). This is how
    the agent infers, from data alone, which mode governed a step (the mode is hidden).
    """
    s, x = _state_action_inputs(model, states, actions)
    nxt = as_matrix("next_states", next_states, model.state_dim)
    if nxt.shape[0] != s.shape[0]:
        raise ValueError(f"next_states must have {s.shape[0]} rows like states; got {nxt.shape[0]}")
    prior = np.clip(mode_probability(model, s), 1e-300, None)  # (N, K)
    mu, var = experts_delta(model, x)  # (K, N, P)
    delta = (nxt - s)[None]
    loglik = -0.5 * np.sum(np.log(2 * np.pi * var) + (delta - mu) ** 2 / var, axis=-1)  # (K, N)
    logpost = np.log(prior) + loglik.T
    logpost -= logpost.max(axis=1, keepdims=True)
    post = np.exp(logpost)
    return post / post.sum(axis=1, keepdims=True)
