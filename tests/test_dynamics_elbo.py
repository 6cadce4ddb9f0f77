"""The ELBO (paper Eq. 12) against GPflow's own SVGP bound, predict_f and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.dynamics import MixtureOfSVGPExperts
from moderl_ocp.dynamics import elbo as elbo_lib
from moderl_ocp.envs import QuadcopterNavigation, collect_initial_dataset, paper_scenario

import tensorflow as tf  # noqa: E402  isort: skip


@pytest.fixture(scope="module")
def data():
    env = QuadcopterNavigation(paper_scenario())
    return collect_initial_dataset(env, num_trajectories=30, seed=3)


def _randomised(data, num_experts=2, seed=0):
    """A small model with non-trivial variational and hyper-parameters."""
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_experts=num_experts, num_inducing_experts=10, num_inducing_gating=12, seed=seed
    )
    rng = np.random.default_rng(seed)
    for k, expert in enumerate(model.experts):
        expert.q_mu.assign(0.3 * rng.standard_normal(expert.q_mu.shape))
        q_sqrt = np.tril(0.2 * rng.standard_normal(expert.q_sqrt.shape)) + 0.5 * np.eye(10)
        expert.q_sqrt.assign(q_sqrt)
        expert.likelihood.variance.assign([0.05 * (k + 1), 0.2])
        expert.kernel.kernels[0].lengthscales.assign([1.0, 2.0, 3.0, 4.0])
        expert.kernel.kernels[1].variance.assign(0.7)
        expert.mean_function.c.assign([0.1, -0.3 * k])
    return model


def _saturate_gating(model, value=50.0):
    """Gating with (numerically) all mass on expert 0 at the data: h ≈ value, tiny variance."""
    model._init_gating_mean(value)
    m = model.gating.q_sqrt.shape[-1]
    model.gating.q_sqrt.assign(np.tile(1e-3 * np.eye(m), (model.gating.q_sqrt.shape[0], 1, 1)))


def _reference(model, data):
    """GPflow's SVGP.elbo for expert 0 minus the other KL terms."""
    x, y = data.inputs, data.deltas
    others = sum(e.prior_kl() for e in model.experts[1:]) + model.gating.prior_kl()
    return float(model.experts[0].elbo((x, y)) - others)


def _monte_carlo_draws(model, data, seed, repeats):
    """``repeats`` independent Monte Carlo evaluations of the full-data bound."""
    gen = tf.random.Generator.from_seed(seed)
    x, y = tf.constant(data.inputs), tf.constant(data.deltas)
    fn = tf.function(
        lambda: elbo_lib.elbo(model, x, y, estimator="monte_carlo", generator=gen), autograph=False
    )
    return np.array([float(fn()) for _ in range(repeats)])


def test_marginals_match_gpflow_predict_f(data):
    model = _randomised(data)
    mean, var = elbo_lib.experts_marginals(model, tf.constant(data.inputs))
    for k, expert in enumerate(model.experts):
        ref_mean, ref_var = expert.predict_f(data.inputs)
        np.testing.assert_allclose(mean[k], ref_mean, atol=1e-10)
        np.testing.assert_allclose(var[k], ref_var, atol=1e-10)
    h_mean, h_var = elbo_lib.gating_marginals(model, tf.constant(data.states))
    ref_mean, ref_var = model.gating.predict_f(data.states)
    np.testing.assert_allclose(h_mean, ref_mean, atol=1e-10)
    np.testing.assert_allclose(h_var, ref_var, atol=1e-10)


@pytest.mark.parametrize("num_points", [2, 3, 5])
def test_quadrature_elbo_equals_gpflow_svgp_elbo_when_gating_is_saturated(data, num_points):
    model = _randomised(data)
    _saturate_gating(model)
    h_mean, h_var = model.predict_gating(data.states)
    assert (h_mean - 4 * np.sqrt(h_var)).min() > 20  # Φ(−h) underflows: all mass on expert 0
    ours = float(
        elbo_lib.elbo(
            model,
            data.inputs,
            data.deltas,
            estimator="quadrature",
            num_quadrature_points=num_points,
        )
    )
    assert ours == pytest.approx(_reference(model, data), abs=1e-8)


def test_monte_carlo_elbo_within_three_standard_errors_of_gpflow(data):
    model = _randomised(data)
    _saturate_gating(model)
    draws = _monte_carlo_draws(model, data, seed=1, repeats=40)
    se = draws.std(ddof=1) / np.sqrt(len(draws))
    assert se > 0
    assert abs(draws.mean() - _reference(model, data)) < 3 * se


def test_minibatch_scaling_is_unbiased(data):
    """Averaging the N/B-scaled bound over a partition of the data gives the full bound."""
    model = _randomised(data)
    n = len(data)
    full = float(elbo_lib.elbo(model, data.inputs, data.deltas, estimator="quadrature"))
    parts = np.array_split(np.arange(n), 4)
    scaled = [
        float(
            elbo_lib.elbo(model, data.inputs[i], data.deltas[i], num_data=n, estimator="quadrature")
        )
        * len(i)
        / n
        for i in parts
    ]
    assert sum(scaled) == pytest.approx(full, rel=1e-12)


def _numpy_monte_carlo(model, data, num_samples, seed):
    """An independent per-point MC estimate of E_q[log Σ_k Pr(α=k|h) N(y|f_k, σ²_k)]."""
    from scipy.special import log_ndtr, logsumexp

    rng = np.random.default_rng(seed)
    f_mean, f_var = model.predict_experts_f(data.inputs)  # (K, N, P)
    h_mean, h_var = model.predict_gating(data.states)  # (N, 1)
    noise = model.noise_variances[:, None, :]
    h = h_mean[None, :, 0] + np.sqrt(h_var[None, :, 0]) * rng.standard_normal(
        (num_samples, len(data))
    )
    f = f_mean[None] + np.sqrt(f_var[None]) * rng.standard_normal((num_samples, *f_mean.shape))
    log_lik = -0.5 * (np.log(2 * np.pi * noise) + (data.deltas[None, None] - f) ** 2 / noise).sum(
        -1
    )
    log_w = np.stack([log_ndtr(h), log_ndtr(-h)], axis=1)  # (S, K, N)
    return logsumexp(log_w + log_lik, axis=1)  # (S, N)


def _quadrature_ell(model, data, n):
    x, y = tf.constant(data.inputs), tf.constant(data.deltas)
    ell = elbo_lib.expected_log_likelihood(
        model, x, y, estimator="quadrature", num_quadrature_points=n
    )
    return float(tf.reduce_sum(ell))


def test_quadrature_converges_to_independent_monte_carlo_in_the_mixed_regime(data):
    """Gating near 0.5 and f variance ≫ noise (both experts matter): GH(n=8) agrees with MC."""
    model = _randomised(data)
    model.gating.q_mu.assign(0.1 * np.ones(model.gating.q_mu.shape))
    samples = _numpy_monte_carlo(model, data, num_samples=20_000, seed=0).sum(axis=1)
    mc, se = samples.mean(), samples.std(ddof=1) / np.sqrt(len(samples))
    assert abs(_quadrature_ell(model, data, 8) - mc) < 3 * se + 1e-6 * abs(mc)


def test_default_quadrature_is_accurate_at_the_paper_initialisation(data):
    """GH(3) is within 0.5 % of GH(8) and of MC for the paper's initial values."""
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=20, num_inducing_gating=20, seed=0
    )
    samples = _numpy_monte_carlo(model, data, num_samples=20_000, seed=1).sum(axis=1)
    mc, se = samples.mean(), samples.std(ddof=1) / np.sqrt(len(samples))
    gh3, gh8 = _quadrature_ell(model, data, 3), _quadrature_ell(model, data, 8)
    assert abs(gh8 - mc) < 3 * se + 1e-6 * abs(mc)
    assert abs(gh3 - gh8) < 0.005 * abs(gh8)


def test_softmax_gating_elbo_within_three_standard_errors_of_gpflow(data):
    """K = 3: the softmax path assembles the same bound when h_0 dominates."""
    model = _randomised(data, num_experts=3)
    _saturate_gating(model, value=80.0)
    assert elbo_lib.resolve_estimator(model, "auto", 3) == "monte_carlo"
    draws = _monte_carlo_draws(model, data, seed=2, repeats=20)
    ref = _reference(model, data)
    se = draws.std(ddof=1) / np.sqrt(len(draws))
    assert abs(draws.mean() - ref) < 3 * se + 1e-9 * abs(ref)


def test_quadrature_rejects_softmax_gating(data):
    model = _randomised(data, num_experts=3)
    with pytest.raises(ValueError, match="K = 2"):
        elbo_lib.resolve_estimator(model, "quadrature", 3)
    with pytest.raises(ValueError, match="estimator must be one of"):
        elbo_lib.resolve_estimator(model, "laplace", 3)
