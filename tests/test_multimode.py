"""K = 3 modes through export and the OCP: the softmax gating's desired-mode probability and
exploration terms against Monte Carlo and closed forms, and a mode-constrained solve."""

from __future__ import annotations

import numpy as np
import pytest

from moderl_ocp.envs import BoxRegion, ModeRegion, Scenario, paper_scenario
from moderl_ocp.export import gating_entropy, mode_probability
from moderl_ocp.export.multimode import gauss_hermite_rule
from moderl_ocp.export.numeric import predict, predict_joint


def _three_mode_scenario() -> Scenario:
    """The paper's square world with a second turbulent mode: a box on the left."""
    base = paper_scenario()
    return Scenario(
        **{
            **base.to_dict(),
            "name": "three",
            "regions": (
                ModeRegion(1, ((0.5, -0.5), (2.5, -0.5), (2.5, 1.0), (0.5, 1.0))),
                BoxRegion(2, (-3.0, -1.0), (-1.0, 1.5)),
            ),
            "noise_mean": (*base.noise_mean, (0.3, 0.0)),
            "noise_var": (*base.noise_var, (0.1, 0.1)),
        }
    )


def three_mode_snapshot():
    """Experts fitted in closed form; a 3-output softmax gating regressed on ±2.5 one-hot
    targets of the true modes (Titsias posterior, fixed hyperparameters)."""
    from dataclasses import replace

    from moderl_ocp.export.from_gpflow import precompute_posterior
    from moderl_ocp.export.snapshots import SparseGPSnapshot
    from moderl_ocp.testing.models import _titsias_posterior, synthetic_snapshot

    sc = _three_mode_scenario()
    base = synthetic_snapshot(sc, num_inducing=20, num_gating_inducing=40, coverage="full")
    rng = np.random.default_rng(7)
    S = rng.uniform(-3, 3, size=(300, 2))
    modes = sc.modes_at(S)
    Z = S[rng.choice(300, 40, replace=False)]
    K, ls = 3, np.full((3, 2), 0.8)
    q_mu, q_sqrt = np.zeros((40, K)), np.zeros((K, 40, 40))
    for k in range(K):
        y = np.where(modes == k, 2.5, -2.5)
        q_mu[:, k], q_sqrt[k] = _titsias_posterior(S, y, Z, 1.0, ls[k], 0.5)
    alpha, B = precompute_posterior(np.ones(K), ls, Z, q_mu, q_sqrt, False, 1e-6)
    gating = SparseGPSnapshot(
        variance=np.ones(K), lengthscales=ls, Z=Z, mean_constant=np.zeros(K), alpha=alpha,
        B=B, q_mu=q_mu, q_sqrt=q_sqrt, likelihood_variance=None, likelihood="softmax",
        whiten=False, jitter=1e-6,
    )  # fmt: skip
    return sc, replace(base, gating=gating, gating_sign=1.0)


@pytest.fixture(scope="module")
def snap3():
    return three_mode_snapshot()


def _softmax_mc(m: np.ndarray, v: np.ndarray, rng, n: int = 400_000) -> np.ndarray:
    """(K,) E[softmax(h)] for h ~ N(m, diag v), by Monte Carlo."""
    h = m + np.sqrt(v) * rng.standard_normal((n, len(m)))
    e = np.exp(h - h.max(1, keepdims=True))
    return (e / e.sum(1, keepdims=True)).mean(0)


STATES = [(2.0, -2.5), (1.5, 0.2), (-2.0, 0.0), (-0.8, 0.9), (0.0, 2.9)]


def test_gauss_hermite_rule_integrates_gaussian_moments():
    nodes, w = gauss_hermite_rule(3, 5)
    assert w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w @ nodes, 0.0, atol=1e-12)
    np.testing.assert_allclose((nodes * w[:, None]).T @ nodes, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(w @ nodes[:, 0] ** 4, 3.0)  # E[ξ⁴] = 3


def test_three_mode_probability_against_monte_carlo(snap3):
    _, snap = snap3
    rng = np.random.default_rng(0)
    fn = mode_probability(snap, "paper")
    probs = []
    for s in STATES:
        m, v = predict(snap.gating, np.array([s]))
        ref = _softmax_mc(m[0], v[0], rng)[snap.desired_mode]
        got = float(fn(np.array(s), np.zeros((2, 2))))
        assert got == pytest.approx(ref, abs=2e-3), s  # MC standard error < 1e-3
        probs.append(got)
    assert probs[0] > 0.8 and probs[2] < 0.3  # the start is operable, the box is mode 2

    # integrated: s ~ N(mean, cov), h | s ~ N(μ_h(s), diag σ²_h(s)); the export moment matches
    # h over s, then integrates the softmax over the Gaussian it assumes
    fn_i = mode_probability(snap, "integrated")
    cov = np.array([[0.04, 0.01], [0.01, 0.03]])
    for s in STATES:
        xs = rng.multivariate_normal(s, cov, size=20_000)
        m, v = predict(snap.gating, xs)
        h = m + np.sqrt(v) * rng.standard_normal(m.shape)
        e = np.exp(h - h.max(1, keepdims=True))
        ref = (e / e.sum(1, keepdims=True)).mean(0)[snap.desired_mode]
        got = float(fn_i(np.array(s), cov))
        assert got == pytest.approx(ref, abs=8e-3), s  # MC standard error < 2.5e-3
    # the state covariance matters: near the box's corner it lowers Pr(k*) by ~0.05
    s = np.array(STATES[3])
    assert float(fn(s, cov)) - float(fn_i(s, cov)) > 0.03


def test_three_mode_entropies_against_references(snap3):
    _, snap = snap3
    X = np.array(STATES)
    N = len(X)
    m, v = predict(snap.gating, X)
    myopic = float(gating_entropy(snap, "myopic", N)(X.T))
    assert myopic == pytest.approx(np.mean(np.sum(0.5 * np.log(2 * np.pi * np.e * v), 1)))
    joint = float(gating_entropy(snap, "joint", N)(X.T))
    ref = 0.0
    for k in range(3):
        _, C = predict_joint(snap.gating, X, k)
        ref += N * np.log(2 * np.pi * np.e) + np.linalg.slogdet(C + 1e-6 * np.eye(N))[1]
    assert joint == pytest.approx(ref, rel=1e-8)
    rng = np.random.default_rng(1)
    p = np.array([_softmax_mc(m[t], v[t], rng) for t in range(N)])
    ref = np.mean(-(p * np.log(p)).sum(1))
    assert float(gating_entropy(snap, "aleatoric", N)(X.T)) == pytest.approx(ref, abs=5e-3)


def test_three_mode_ocp_keeps_the_constraint(snap3):
    from moderl_ocp.ocp import ModelFunctions, OCPProblem, TrajectoryOptimizer

    sc, snap = snap3
    fns = ModelFunctions.from_snapshot(snap)
    problem = OCPProblem.from_task(sc, strategy="moderl", delta=0.3, beta=1.0)
    result = TrajectoryOptimizer(fns, problem).solve()
    assert result.success, result.status
    assert np.min(result.mode_probs[1:]) >= 0.7 - 1e-6
    # the solver's probabilities are the softmax expectation at the planned means (MC)
    rng = np.random.default_rng(2)
    for t in (1, len(result.means) // 2, len(result.means) - 1):
        m, v = predict(snap.gating, result.means[t][None, :])
        ref = _softmax_mc(m[0], v[0], rng)[snap.desired_mode]
        assert result.mode_probs[t] == pytest.approx(ref, abs=4e-3)


def test_three_mode_gating_maps_match_the_export(snap3):
    from moderl_ocp.plotting.maps import gating_maps

    sc, snap = snap3
    maps = gating_maps(snap, sc.domain_low, sc.domain_high, resolution=5)
    fn = mode_probability(snap, "paper")
    for i, j in ((0, 0), (2, 3), (4, 1)):
        s = np.array([maps.x[j], maps.y[i]])
        assert maps.mode_prob[i, j] == pytest.approx(float(fn(s, np.zeros((2, 2)))), abs=1e-9)


def test_three_mode_export_files_and_contract(snap3, tmp_path):
    import casadi as ca
    import jsonschema

    from moderl_ocp.export import export_model
    from moderl_ocp.export.contract import model_schema

    _, snap = snap3
    out = export_model(snap, tmp_path / "m3", c_code=False)
    meta = __import__("json").loads((out / "model.json").read_text())
    jsonschema.validate(meta, model_schema())
    assert meta["num_experts"] == 3 and "softmax" in meta["mode_probability"]["formula"]
    saved = ca.Function.load(str(out / "mode_probability_paper.casadi"))
    s = np.array([-0.8, 0.9])
    ref = float(mode_probability(snap, "paper")(s, np.zeros((2, 2))))
    assert float(saved(s, np.zeros((2, 2)))) == pytest.approx(ref, abs=1e-12)
    assert "categorical" in meta["functions"]["gating_entropy_aleatoric"]["meaning"]


def test_three_mode_pessimism_lowers_the_desired_latent(snap3):
    _, snap = snap3
    s = np.array(STATES[3])
    m, v = predict(snap.gating, s[None, :])
    k = snap.desired_mode
    shifted = m[0].copy()
    shifted[k] -= 1.5 * np.sqrt(v[0, k])  # κ = 1.5 epistemic standard deviations
    ref = _softmax_mc(shifted, v[0], np.random.default_rng(3))[k]
    got = float(mode_probability(snap, "paper", pessimism=1.5)(s, np.zeros((2, 2))))
    assert got == pytest.approx(ref, abs=2e-3)
    assert got < float(mode_probability(snap, "paper")(s, np.zeros((2, 2)))) - 0.05
