"""Moment matching, state propagation, mode probability and entropies vs Monte Carlo / scipy.

No GPflow here: Monte Carlo references use only the sparse-GP *marginal* predictions
(``numeric.predict``, itself checked against GPflow's predict_f in
test_export_gpflow.py::test_numeric_predict_matches_predict_f).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy import stats
from scipy.special import ndtr

from moderl_ocp.export import (
    gating_entropy,
    mode_probability,
    moment_matching_function,
    numeric,
    state_propagation_step,
)
from moderl_ocp.export.io import load_snapshot
from moderl_ocp.export.snapshots import ModelSnapshot
from moderl_ocp.testing.sparse_gps import random_model_snapshot, random_sparse_gp

MODELS = Path(__file__).resolve().parents[1] / "models"


def _predict_chunked(gp, X, chunk=200_000):
    ms, vs = [], []
    for i in range(0, len(X), chunk):
        m, v = numeric.predict(gp, X[i : i + chunk])
        ms.append(m)
        vs.append(v)
    return np.vstack(ms), np.vstack(vs)


def _mc_moments(gp, mu, S, n, seed):
    """MC estimates and standard errors of E[f], Cov[f] = E[var] + Cov[mean], Cov(x, f)."""
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(mu, S, n)
    m, v = _predict_chunked(gp, x)
    mean = m.mean(0)
    mean_se = m.std(0) / np.sqrt(n)
    dm, dx = m - mean, x - mu
    P = m.shape[1]
    terms = dm[:, :, None] * dm[:, None, :] + np.eye(P)[None] * v[:, :, None]
    cov, cov_se = terms.mean(0), terms.std(0) / np.sqrt(n)
    io_terms = dx[:, :, None] * dm[:, None, :]
    return mean, mean_se, cov, cov_se, io_terms.mean(0), io_terms.std(0) / np.sqrt(n)


LAYOUTS = {
    # (input_dim, output_dim, whiten): single output; SeparateIndependent P = 2 (ARD per output);
    # a shared kernel (identical hyperparameters for all outputs); non-whitened
    # fixed seeds: str hash() is salted per process, so it must not pick the GP
    "single": dict(D=3, P=1, whiten=True, shared=False, seed=101),
    "separate": dict(D=4, P=2, whiten=True, shared=False, seed=202),
    "shared": dict(D=3, P=2, whiten=True, shared=True, seed=303),
    "separate_unwhitened": dict(D=3, P=3, whiten=False, shared=False, seed=404),
}


def _layout_gp(name):
    cfg = LAYOUTS[name]
    gp = random_sparse_gp(cfg["D"], cfg["P"], 15, seed=cfg["seed"], low=-2, high=2,
                          whiten=cfg["whiten"])  # fmt: skip
    if cfg["shared"]:
        from dataclasses import replace

        from moderl_ocp.export.from_gpflow import precompute_posterior

        var = np.full(cfg["P"], gp.variance[0])
        ls = np.tile(gp.lengthscales[0], (cfg["P"], 1))
        alpha, B = precompute_posterior(var, ls, gp.Z, gp.q_mu, gp.q_sqrt, gp.whiten, gp.jitter)
        gp = replace(gp, variance=var, lengthscales=ls, alpha=alpha, B=B)
    return gp


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_moment_matching_vs_monte_carlo(layout):
    """2.5·10⁵ samples x ~ N(μ, Σ); f | x from the posterior marginal: every moment within 3 SE."""
    gp = _layout_gp(layout)
    D = gp.input_dim
    rng = np.random.default_rng(11)
    mu = rng.uniform(-0.5, 0.5, D)
    A = 0.5 * rng.normal(size=(D, D))
    S = A @ A.T + 0.05 * np.eye(D)
    m, c, io = (np.array(o) for o in moment_matching_function(gp)(mu, S))
    mean, mean_se, cov, cov_se, io_mc, io_se = _mc_moments(gp, mu, S, 250_000, seed=3)
    assert np.all(np.abs(m.ravel() - mean) < 3 * mean_se)
    assert np.all(np.abs(c - cov) < 3 * cov_se)
    assert np.all(np.abs(io - io_mc) < 3 * io_se)
    # and the numpy reference agrees with the CasADi Function to rounding
    rm, rc, rio = numeric.moment_match(gp, mu, S)
    np.testing.assert_allclose(m.ravel(), rm, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(c, rc, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(io, rio, rtol=1e-10, atol=1e-13)


def test_moment_matching_with_zero_covariance_is_the_point_prediction():
    gp = _layout_gp("separate")
    x = np.array([0.2, -0.1, 0.4, 0.3])
    m, c, io = moment_matching_function(gp)(x, np.zeros((4, 4)))
    pm, pv = numeric.predict(gp, x[None])
    np.testing.assert_allclose(np.array(m).ravel(), pm[0], rtol=1e-12)
    np.testing.assert_allclose(np.array(c), np.diag(pv[0]), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(np.array(io), 0.0, atol=1e-15)


def test_state_propagation_vs_monte_carlo_rollouts():
    """15-step rollout: the moment-matched cascade vs a Monte Carlo of the process it models.

    What moment matching computes: at every step t the state is Gaussian, s_t ~ N(μ_t, Σ_t);
    the input (s_t, a_t) is pushed through the GP posterior *marginal* p(f(x) | x), noise
    ε ~ N(0, σ²_k) is added, s_{t+1} = s_t + f + ε, and the exact mean and covariance of
    s_{t+1} are kept. It uses no correlation between the function values at different steps,
    so the process it approximates samples f(x) independently for every particle and step
    ("sampled functions" = independent draws of the marginal, not one consistent function
    per rollout, whose cross-step correlations moment matching ignores). The Monte Carlo runs
    exactly that process with 5·10⁴ particles (using only ``numeric.predict``), without any
    re-Gaussianisation: its particles are i.i.d. draws of the true s_t, so the standard
    error sqrt(Σ_ii / n) is valid at every step. (Re-drawing particles from their own sample
    moments at each step would add fresh sampling error every step and make that standard
    error too small.) The only approximation left is moment matching's Gaussian projection,
    which is accurate when the dynamics are close to linear over the state spread — true for
    a trained expert. Means must agree within 3 standard errors and covariances within 5 %
    (relative to √(Σ_ii Σ_jj)) at every step.

    The model is the committed ``models/paper_full`` (a trained expert with M_f = 50, so the
    dynamics are those the planner sees); the strongly nonlinear case is covered by the
    one-step tests above.
    """
    snap = load_snapshot(MODELS / "paper_full")
    gp = snap.expert()
    step = state_propagation_step(snap)
    T, n = 15, 50_000
    rng = np.random.default_rng(5)
    actions = np.column_stack([rng.uniform(-1.0, 0.5, T), rng.uniform(0.5, 2.5, T)])
    mu, S = np.array([-1.5, -2.5]), np.diag([0.05, 0.02])
    x = rng.multivariate_normal(mu, S, n)
    for t in range(T):
        mu_next, S_next = (np.array(o) for o in step(mu, S, actions[t]))
        mu, S = mu_next.ravel(), S_next
        m, v = _predict_chunked(gp, np.hstack([x, np.tile(actions[t], (n, 1))]))
        f = m + np.sqrt(v) * rng.standard_normal(m.shape)
        eps = np.sqrt(gp.likelihood_variance) * rng.standard_normal(m.shape)
        x = x + f + eps
        mc_mu, mc_S = x.mean(0), np.cov(x.T)
        se = np.sqrt(np.diag(mc_S) / n)
        assert np.all(np.abs(mu - mc_mu) < 3 * se), (t, mu, mc_mu, se)
        scale = np.sqrt(np.outer(np.diag(mc_S), np.diag(mc_S)))
        assert np.all(np.abs(S - mc_S) < 0.05 * scale), (t, S, mc_S)
    # the numpy cascade agrees with the CasADi one
    means, covs = numeric.rollout(snap, [-1.5, -2.5], actions, cov0=np.diag([0.05, 0.02]))
    np.testing.assert_allclose(means[-1], mu, rtol=1e-10)
    # to rounding, relative to the covariance's scale (15 steps of sums of ~10⁴ terms)
    np.testing.assert_allclose(covs[-1], S, rtol=1e-8, atol=1e-8 * np.abs(S).max())


def test_step_with_zero_covariance_adds_predictive_variance_and_noise():
    snap = random_model_snapshot(num_inducing=10, num_inducing_gating=5, seed=1)
    s, a = np.array([0.3, -0.2]), np.array([0.5, 0.1])
    m, S = state_propagation_step(snap, mode=1)(s, np.zeros((2, 2)), a)
    pm, pv = numeric.predict(snap.experts[1], np.concatenate([s, a])[None])
    np.testing.assert_allclose(np.array(m).ravel(), s + pm[0], rtol=1e-12)
    np.testing.assert_allclose(np.array(S), np.diag(pv[0] + snap.experts[1].likelihood_variance),
                               rtol=1e-10, atol=1e-14)  # fmt: skip


@pytest.fixture(scope="module")
def gating_snap():
    snap = random_model_snapshot(num_inducing=8, num_inducing_gating=25, desired_mode=1, seed=2)
    return snap


def test_mode_probability_paper_vs_monte_carlo(gating_snap):
    """Eq. 18b: E_h[Pr(α = k* | h)] with h ~ N(μ_h(s), σ²_h(s)) and Pr(α = 0 | h) = Φ(h)."""
    s = np.array([0.4, -0.7])
    prob = float(mode_probability(gating_snap, "paper")(s, np.eye(2)))
    m, v = numeric.predict(gating_snap.gating, s[None])
    h = m[0, 0] + np.sqrt(v[0, 0]) * np.random.default_rng(0).standard_normal(1_000_000)
    p_mc = 1.0 - ndtr(h)  # k* = 1
    assert abs(prob - p_mc.mean()) < 3 * p_mc.std() / 1e3
    assert gating_snap.gating_sign == -1.0


def test_mode_probability_integrated_vs_monte_carlo(gating_snap):
    """Eq. 15: s ~ N(μ, Σ), h | s from the gating posterior, α | h probit.

    The integrated variant moment matches h over the state distribution, so its E[h] and
    Var[h] must equal the Monte Carlo moments within 3 SE; the probability itself uses a
    Gaussian for h and is compared with the exact MC probability to 0.01.
    """
    mu, S = np.array([0.2, 0.3]), np.array([[0.15, 0.05], [0.05, 0.1]])
    f = mode_probability(gating_snap, "integrated")
    prob = float(f(mu, S))
    mean, mean_se, cov, cov_se, _, _ = _mc_moments(gating_snap.gating, mu, S, 1_000_000, 8)
    mm, vv, _ = numeric.moment_match(gating_snap.gating, mu, S)
    assert abs(mm[0] - mean[0]) < 3 * mean_se[0] and abs(vv[0, 0] - cov[0, 0]) < 3 * cov_se[0, 0]
    assert abs(prob - float(ndtr(-mm[0] / np.sqrt(1 + vv[0, 0])))) < 1e-12
    rng = np.random.default_rng(9)
    x = rng.multivariate_normal(mu, S, 1_000_000)
    m, v = _predict_chunked(gating_snap.gating, x)
    p_exact = np.mean(ndtr(-m[:, 0] / np.sqrt(1 + v[:, 0])))
    assert abs(prob - p_exact) < 0.01
    # with zero covariance the two variants coincide
    z = np.zeros((2, 2))
    paper = mode_probability(gating_snap, "paper")
    assert abs(float(f(mu, z)) - float(paper(mu, z))) < 1e-12


def test_entropies_vs_scipy(gating_snap):
    rng = np.random.default_rng(3)
    N = 16
    S_bar = np.cumsum(rng.uniform(-0.3, 0.3, (N, 2)), axis=0)  # a trajectory (N, Ds)
    _, cov = numeric.predict_joint(gating_snap.gating, S_bar)
    jitter = 1e-6
    joint = float(gating_entropy(gating_snap, "joint", num_points=N, jitter=jitter)(S_bar.T))
    ref = 2.0 * stats.multivariate_normal(mean=np.zeros(N), cov=cov + jitter * np.eye(N)).entropy()
    assert abs(joint - ref) < 1e-9 * abs(ref) + 1e-9
    m, v = numeric.predict(gating_snap.gating, S_bar)
    myopic = float(gating_entropy(gating_snap, "myopic", num_points=N)(S_bar.T))
    assert abs(myopic - np.mean(stats.norm(scale=np.sqrt(v[:, 0])).entropy())) < 1e-12
    aleatoric = float(gating_entropy(gating_snap, "aleatoric", num_points=N)(S_bar.T))
    p = 1.0 - ndtr(m[:, 0] / np.sqrt(1 + v[:, 0]))  # k* = 1
    assert abs(aleatoric - np.mean(stats.bernoulli(p).entropy())) < 1e-12
    for kind, val in (("joint", joint), ("myopic", myopic), ("aleatoric", aleatoric)):
        assert abs(numeric.gating_entropy(gating_snap, S_bar, kind) - val) < 1e-9


def test_joint_entropy_has_exact_derivatives(gating_snap):
    """The Jacobian and Hessian of the joint entropy agree with central finite differences."""
    N = 5
    f = gating_entropy(gating_snap, "joint", num_points=N)
    X = ca.MX.sym("X", 2, N)
    e = f(X)
    grad = ca.Function("g", [X], [ca.gradient(e, X)])
    hess = ca.Function("h", [X], [ca.hessian(e, X)[0]])
    x0 = np.random.default_rng(1).uniform(-1, 1, (2, N))
    g = np.array(grad(x0)).ravel(order="F")
    H = np.array(hess(x0))
    h = 1e-6
    for i in range(2 * N):
        d = np.zeros(2 * N)
        d[i] = h
        D = d.reshape((2, N), order="F")
        fd = (float(f(x0 + D)) - float(f(x0 - D))) / (2 * h)
        assert abs(fd - g[i]) < 1e-5 * max(1, abs(g[i]))
        gd = (np.array(grad(x0 + D)).ravel(order="F") - np.array(grad(x0 - D)).ravel(order="F")) / (
            2 * h
        )
        np.testing.assert_allclose(H[:, i], gd, rtol=1e-4, atol=1e-4)


def test_bad_arguments():
    snap = random_model_snapshot(num_inducing=5, num_inducing_gating=5)
    with pytest.raises(ValueError, match="variant must be one of"):
        mode_probability(snap, "exact")
    with pytest.raises(ValueError, match="kind must be one of"):
        gating_entropy(snap, "renyi")
    with pytest.raises(ValueError, match="num_points must be >= 1"):
        gating_entropy(snap, "joint", num_points=0)
    with pytest.raises(ValueError, match="mode must be an int in 0..1"):
        state_propagation_step(snap, mode=2)
    with pytest.raises(TypeError, match="ModelSnapshot"):
        state_propagation_step(snap.experts[0])
    with pytest.raises(TypeError, match="not a whole ModelSnapshot"):
        moment_matching_function(snap)
    three = ModelSnapshot(
        experts=snap.experts + (snap.experts[0],), gating=snap.gating, desired_mode=0,
        state_dim=2, action_dim=2,
    )  # fmt: skip
    with pytest.raises(ValueError, match="K gating outputs; got K = 3 and 1 gating outputs"):
        mode_probability(three)  # K = 3 needs the softmax gating's K outputs


def test_numeric_wrappers_reject_bad_covariances():
    snap = random_model_snapshot(num_inducing=5, num_inducing_gating=5)
    gp = snap.expert()
    not_psd = np.diag([1.0, -0.5, 0.1, 0.1])
    with pytest.raises(ValueError, match="cov must be positive semi-definite"):
        numeric.moment_match(gp, np.zeros(4), not_psd)
    with pytest.raises(ValueError, match="cov must be symmetric"):
        numeric.propagate(snap, np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]), np.zeros(2))
    with pytest.raises(ValueError, match=r"cov must have shape \(2, 2\)"):
        numeric.mode_probability(snap, np.zeros(2), np.eye(3), "integrated")
    with pytest.raises(ValueError, match="mean must have 4 entries"):
        numeric.moment_match(gp, np.zeros(3), np.eye(4))
