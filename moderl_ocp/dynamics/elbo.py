"""The evidence lower bound of the MoSVGPE model (paper Eq. 12) and its estimators.

The bound optimised is Eq. 12 with the per-point marginals of the variational posteriors,

    L = Σ_n E_{q(h(s_n)) Π_k q(f_k(ŝ_n))} [ log Σ_k Pr(α_n = k | h(s_n)) N(Δs_n | f_k(ŝ_n), diag σ²_k) ]
        − Σ_k KL(q(u_k) ‖ p(u_k)) − Σ_j KL(q(u_h,j) ‖ p(u_h,j)),

where q(f_k(ŝ_n)) = N(μ_k, diag v_k) is expert k's SVGP marginal at ŝ_n (GPflow's
``predict_f``, epistemic variance only) and q(h(s_n)) the gating marginal. For K = 2,
Pr(α = 0 | h) = Φ(h) and Pr(α = 1 | h) = Φ(−h). The expectation stays *outside* the
log: this is a true lower bound on the log marginal likelihood of the augmented model
(Jensen on q), and it reduces to GPflow's ``SVGP.elbo`` of expert k when the gating puts
all mass on k. (Moving E_f inside the log would give Σ_n log E[...] − KL, which is *not*
a lower bound.) Noise enters as a variance, never as a standard deviation.

Two estimators of the expectation:

* ``"quadrature"`` (K = 2 only): tensor-product Gauss–Hermite over the 1 + K·P
  independent Gaussian dimensions (h and every f_k,p) with ``n`` nodes each. It is
  deterministic; because log N(y | f, σ²) is quadratic in f, it is *exact* (to rounding)
  whenever one expert carries all the gating mass, and it converges to the expectation
  above as ``n`` grows otherwise.
* ``"monte_carlo"``: S_h samples of h and S_f samples of every f_k (paper: 1 each),
  averaged over all S_h × S_f pairs. Unbiased for the expectation; the only option for
  the softmax gating (K > 2).

Minibatches: the data term is scaled by N / B (B the batch size) so each batch gives an
unbiased estimate of the full-data bound.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import tensorflow as tf
import tensorflow_probability as tfp

from moderl_ocp.dynamics.protocol import MixtureLike
from moderl_ocp.dynamics.svgp import stacked_marginals, svgp_marginals

ESTIMATORS = ("auto", "quadrature", "monte_carlo")
#: Largest tensor-product grid "auto" uses before falling back to Monte Carlo.
MAX_QUADRATURE_NODES = 4096

_STD_NORMAL = tfp.distributions.Normal(np.float64(0.0), np.float64(1.0))
_LOG_2PI = math.log(2.0 * math.pi)


def resolve_estimator(model: MixtureLike, estimator: str, num_points: int) -> str:
    """The concrete estimator ("quadrature" or "monte_carlo") for ``model``.

    ``"auto"`` picks quadrature for K = 2 when the grid has at most
    :data:`MAX_QUADRATURE_NODES` nodes, else Monte Carlo.
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}; got {estimator!r}")
    dims = 1 + model.num_experts * model.state_dim
    if estimator == "quadrature":
        if model.num_experts != 2:
            raise ValueError(
                f"estimator='quadrature' needs K = 2 (probit gating); this model has "
                f"K = {model.num_experts}: use 'monte_carlo' or 'auto'"
            )
        return "quadrature"
    if estimator == "auto":
        if model.num_experts == 2 and num_points**dims <= MAX_QUADRATURE_NODES:
            return "quadrature"
        return "monte_carlo"
    return "monte_carlo"


def log_mode_weights(model: MixtureLike, h: tf.Tensor) -> tf.Tensor:
    """log Pr(α = k | h) for gating values h (..., G) → (..., K).

    K = 2: [log Φ(h), log Φ(−h)] (stable for large |h|); K > 2: log softmax(h).
    """
    if model.num_experts == 2:
        return tf.concat([_STD_NORMAL.log_cdf(h), _STD_NORMAL.log_cdf(-h)], axis=-1)
    return tf.nn.log_softmax(h, axis=-1)


def experts_marginals(model: MixtureLike, inputs: tf.Tensor) -> tuple[tf.Tensor, tf.Tensor]:
    """Means and variances (K, B, P) of q(f_k(ŝ)) at inputs (B, D)."""
    return stacked_marginals(model.experts, inputs)


def gating_marginals(model: MixtureLike, states: tf.Tensor) -> tuple[tf.Tensor, tf.Tensor]:
    """Mean and variance (B, G) of q(h(s)) at states (B, Ds)."""
    return svgp_marginals(model.gating, states)


def _log_gaussian(y: tf.Tensor, f: tf.Tensor, noise: tf.Tensor) -> tf.Tensor:
    """Σ_p log N(y_p | f_p, σ²_p); broadcasting over leading axes, summing the last."""
    return -0.5 * tf.reduce_sum(_LOG_2PI + tf.math.log(noise) + tf.square(y - f) / noise, axis=-1)


def _quadrature(
    model: MixtureLike,
    targets: tf.Tensor,
    f_mean: tf.Tensor,
    f_var: tf.Tensor,
    h_mean: tf.Tensor,
    h_var: tf.Tensor,
    noise: tf.Tensor,
    n: int,
) -> tf.Tensor:
    """Tensor-product Gauss–Hermite over h and every f_k,p (K = 2), shape (B,).

    The integrand only depends on f_k through ℓ_k = Σ_p log N(y_p | f_k,p, σ²_k,p), a sum
    of per-dimension terms, so ℓ_k is tabulated on the n**P grid of expert k alone and the
    full n**(1 + K·P) grid is only touched by one two-term log-sum-exp.
    """
    k, p = model.num_experts, model.state_dim
    x, w = np.polynomial.hermite.hermgauss(n)
    z = tf.constant(x * math.sqrt(2.0))  # nodes for N(0, 1)
    w = w / math.sqrt(math.pi)
    # per-(node, expert, point, dim) log density: (n, K, B, P)
    f = f_mean[None] + tf.sqrt(f_var)[None] * z[:, None, None, None]
    log_dens = -0.5 * (
        _LOG_2PI + tf.math.log(noise[None]) + tf.square(targets[None, None] - f) / noise[None]
    )
    # ℓ_k on its own n**P grid: (n**P, K, B), rows in itertools.product order
    ell = log_dens[:, :, :, 0]
    for d in range(1, p):
        ell = tf.reshape(ell[:, None] + log_dens[None, :, :, :, d], [-1, k, tf.shape(targets)[0]])
    w_f = np.array([np.prod(c) for c in itertools.product(w, repeat=p)])
    h = h_mean[None, :, 0] + tf.sqrt(h_var)[None, :, 0] * z[:, None]  # (n, B)
    log_w = log_mode_weights(model, h[..., None])  # (n, B, 2)
    a = log_w[:, None, None, :, 0] + ell[None, :, None, 0]  # (n, n**P, 1, B)
    b = log_w[:, None, None, :, 1] + ell[None, None, :, 1]  # (n, 1, n**P, B)
    integrand = tf.maximum(a, b) + tf.math.log1p(tf.exp(-tf.abs(a - b)))  # (n, n**P, n**P, B)
    weights = tf.constant(w[:, None, None] * w_f[None, :, None] * w_f[None, None, :])
    return tf.reduce_sum(weights[..., None] * integrand, axis=[0, 1, 2])


def expected_log_likelihood(
    model: MixtureLike,
    inputs: tf.Tensor,
    targets: tf.Tensor,
    *,
    estimator: str,
    num_quadrature_points: int = 3,
    num_gating_samples: int = 1,
    num_expert_samples: int = 1,
    generator: tf.random.Generator | None = None,
) -> tf.Tensor:
    """Per-point E_q[log Σ_k Pr(α = k | h) N(Δs | f_k, σ²_k)], shape (B,).

    Args:
        model: the mixture.
        inputs: (B, D) ŝ = (s, a); the first Ds columns are the gating inputs s.
        targets: (B, P) Δs.
        estimator: ``"quadrature"`` or ``"monte_carlo"`` (see :func:`resolve_estimator`).
        num_quadrature_points: Gauss–Hermite nodes per dimension.
        num_gating_samples: S_h (Monte Carlo).
        num_expert_samples: S_f (Monte Carlo).
        generator: the random generator for Monte Carlo (a fresh one if ``None``).
    """
    k, p = model.num_experts, model.state_dim
    states = inputs[:, : model.state_dim]
    f_mean, f_var = experts_marginals(model, inputs)  # (K, B, P)
    h_mean, h_var = gating_marginals(model, states)  # (B, G)
    noise = tf.stack([e.likelihood.variance for e in model.experts])[:, None, :]  # (K, 1, P)
    if estimator == "quadrature":
        return _quadrature(
            model, targets, f_mean, f_var, h_mean, h_var, noise, num_quadrature_points
        )
    if estimator != "monte_carlo":
        raise ValueError(f"estimator must be 'quadrature' or 'monte_carlo'; got {estimator!r}")
    if generator is None:
        generator = tf.random.Generator.from_non_deterministic_state()
    batch = tf.shape(inputs)[0]
    g = model.num_gating_functions
    eps_h = generator.normal(tf.stack([num_gating_samples, batch, g]), dtype=tf.float64)
    eps_f = generator.normal(tf.stack([num_expert_samples, k, batch, p]), dtype=tf.float64)
    h = h_mean[None] + tf.sqrt(h_var)[None] * eps_h  # (S_h, B, G)
    f = f_mean[None] + tf.sqrt(f_var)[None] * eps_f  # (S_f, K, B, P)
    log_w = log_mode_weights(model, h)[:, None]  # (S_h, 1, B, K)
    log_lik = tf.transpose(_log_gaussian(targets[None, None], f, noise[None]), [0, 2, 1])[None]
    integrand = tf.reduce_logsumexp(log_w + log_lik, axis=-1)  # (S_h, S_f, B)
    return tf.reduce_mean(integrand, axis=[0, 1])


def prior_kl(model: MixtureLike) -> tf.Tensor:
    """Σ_k KL(q(u_k) ‖ p(u_k)) + KL(q(u_h) ‖ p(u_h)) (GPflow's ``prior_kl`` of each SVGP)."""
    return tf.add_n([e.prior_kl() for e in model.experts] + [model.gating.prior_kl()])


def elbo(
    model: MixtureLike,
    inputs: tf.Tensor,
    targets: tf.Tensor,
    num_data: tf.Tensor | int | None = None,
    **estimator_options,
) -> tf.Tensor:
    """The bound of Eq. 12 on a (mini)batch, scaled to ``num_data`` points.

    Args:
        model: the mixture.
        inputs: (B, D) ŝ.
        targets: (B, P) Δs.
        num_data: N, the size of the full data set (``None``: the batch is the data set).
        **estimator_options: ``estimator`` and its options, see :func:`expected_log_likelihood`.
    """
    inputs = tf.convert_to_tensor(inputs, dtype=tf.float64)
    targets = tf.convert_to_tensor(targets, dtype=tf.float64)
    data_term = tf.reduce_sum(expected_log_likelihood(model, inputs, targets, **estimator_options))
    if num_data is not None:
        batch = tf.cast(tf.shape(inputs)[0], tf.float64)
        data_term = data_term * tf.cast(num_data, tf.float64) / batch
    return data_term - prior_kl(model)
