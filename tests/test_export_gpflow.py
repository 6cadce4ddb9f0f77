"""Export vs GPflow: sparse-GP predictions, uncertain_conditional, snapshots of the mixture."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)

gpflow = pytest.importorskip("gpflow")
import tensorflow as tf  # noqa: E402
from scipy.special import ndtr  # noqa: E402

from moderl_ocp.export import (  # noqa: E402
    from_gpflow_svgp,
    mode_probability,
    moment_matching_function,
    numeric,
    snapshot,
    sparse_gp_function,
    sparse_gp_joint_function,
)

gpflow.config.set_default_float(np.float64)
SE = gpflow.kernels.SquaredExponential
IP = gpflow.inducing_variables.InducingPoints
SHARED_IV = gpflow.inducing_variables.SharedIndependentInducingVariables


def _q_sqrt(rng, P, M, scale=0.3):
    return np.stack(
        [np.tril(0.1 * rng.normal(size=(M, M)), -1) + scale * np.eye(M) for _ in range(P)]
    )


def make_svgp(layout: str, mean: str = "constant", whiten: bool = True, seed: int = 0, D: int = 3):
    """A random GPflow SVGP of one of the supported layouts (M = 12 inducing points)."""
    rng = np.random.default_rng(seed)
    M = 12
    Z = rng.uniform(-2, 2, (M, D))
    if layout == "single":
        P, kern, iv = 1, SE(variance=1.3, lengthscales=rng.uniform(0.8, 1.6, D)), IP(Z)
    elif layout == "shared_kernel":  # one SE kernel reused for P latent GPs
        P, kern, iv = 2, SE(variance=0.9, lengthscales=rng.uniform(0.8, 1.6, D)), IP(Z)
    elif layout == "shared":
        P = 2
        kern = gpflow.kernels.SharedIndependent(
            SE(variance=1.1, lengthscales=rng.uniform(0.8, 1.6, D)), P
        )
        iv = SHARED_IV(IP(Z))
    elif layout == "separate":
        P = 2
        kern = gpflow.kernels.SeparateIndependent(
            [SE(variance=0.7 + 0.5 * p, lengthscales=rng.uniform(0.8, 1.6, D)) for p in range(P)]
        )
        iv = SHARED_IV(IP(Z))
    else:
        raise AssertionError(layout)
    mf = (
        gpflow.functions.Constant(rng.normal(size=P))
        if mean == "constant"
        else gpflow.functions.Zero()
    )
    return gpflow.models.SVGP(
        kern,
        gpflow.likelihoods.Gaussian(variance=0.05),
        iv,
        num_latent_gps=P,
        mean_function=mf,
        whiten=whiten,
        q_mu=rng.normal(size=(M, P)),
        q_sqrt=_q_sqrt(rng, P, M),
    )


CASES = [
    ("single", "zero", True),
    ("single", "constant", False),
    ("shared_kernel", "constant", True),
    ("shared", "constant", True),
    ("shared", "zero", False),
    ("separate", "constant", True),
    ("separate", "zero", False),
]


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.maximum(np.abs(np.asarray(b)), 1e-300))


@pytest.mark.parametrize("layout,mean,whiten", CASES)
def test_sparse_gp_matches_predict_f(layout, mean, whiten):
    svgp = make_svgp(layout, mean, whiten)
    snap = from_gpflow_svgp(svgp)
    X = np.random.default_rng(1).uniform(-2.5, 2.5, (6, 3))
    ref_m, ref_v = (t.numpy() for t in svgp.predict_f(X))
    f = sparse_gp_function(snap)
    for i in range(len(X)):
        m, v = f(X[i])
        assert _rel(np.array(m).ravel(), ref_m[i]) < 1e-9
        assert _rel(np.array(v).ravel(), ref_v[i]) < 1e-9
    ref_m, ref_c = (t.numpy() for t in svgp.predict_f(X, full_cov=True))
    for p in range(snap.output_dim):
        fj = sparse_gp_joint_function(snap, num_points=len(X), output=p)
        m, c = fj(X.T)
        assert _rel(np.array(m).ravel(), ref_m[:, p]) < 1e-9
        # relative to the covariance scale (off-diagonal entries may be near zero)
        scale = np.sqrt(np.outer(np.diag(ref_c[p]), np.diag(ref_c[p])))
        assert np.max(np.abs(np.array(c) - ref_c[p]) / scale) < 1e-9


@pytest.mark.parametrize("layout,mean,whiten", CASES)
def test_numeric_predict_matches_predict_f(layout, mean, whiten):
    """The numpy reference the Monte Carlo tests build on (``numeric.predict`` and
    ``predict_joint``) equals GPflow's ``predict_f``, marginal and full covariance."""
    svgp = make_svgp(layout, mean, whiten, seed=3)
    snap = from_gpflow_svgp(svgp)
    X = np.random.default_rng(2).uniform(-3.0, 3.0, (40, 3))
    ref_m, ref_v = (t.numpy() for t in svgp.predict_f(X))
    m, v = numeric.predict(snap, X)
    assert m.shape == ref_m.shape and v.shape == ref_v.shape
    assert _rel(m, ref_m) < 1e-9 and _rel(v, ref_v) < 1e-9
    ref_m, ref_c = (t.numpy() for t in svgp.predict_f(X, full_cov=True))
    for p in range(snap.output_dim):
        mj, cj = numeric.predict_joint(snap, X, output=p)
        assert _rel(mj, ref_m[:, p]) < 1e-9
        scale = np.sqrt(np.outer(np.diag(ref_c[p]), np.diag(ref_c[p])))
        assert np.max(np.abs(cj - ref_c[p]) / scale) < 1e-9


def test_builders_accept_gpflow_models_directly():
    svgp = make_svgp("separate")
    X = np.array([[0.1, -0.2, 0.3]])
    m, _ = sparse_gp_function(svgp)(X.T)
    assert _rel(np.array(m).ravel(), svgp.predict_f(X)[0].numpy()[0]) < 1e-9


def test_q_diag_is_supported():
    rng = np.random.default_rng(3)
    Z = rng.uniform(-1, 1, (8, 2))
    svgp = gpflow.models.SVGP(
        SE(lengthscales=[0.7, 1.2]), gpflow.likelihoods.Gaussian(), IP(Z), q_diag=True, whiten=False
    )
    svgp.q_sqrt.assign(rng.uniform(0.2, 0.6, (8, 1)))
    svgp.q_mu.assign(rng.normal(size=(8, 1)))
    X = rng.uniform(-1, 1, (4, 2))
    ref_m, ref_v = (t.numpy() for t in svgp.predict_f(X))
    f = sparse_gp_function(from_gpflow_svgp(svgp))
    for i in range(4):
        m, v = f(X[i])
        assert (
            _rel(np.array(m).ravel(), ref_m[i]) < 1e-9
            and _rel(np.array(v).ravel(), ref_v[i]) < 1e-9
        )


@pytest.mark.parametrize("mean,whiten", [("zero", True), ("constant", False), ("constant", True)])
def test_moment_matching_matches_uncertain_conditional(mean, whiten):
    """gpflow.conditionals.uncertain_conditional applies to one SE kernel shared by all outputs
    with plain InducingPoints; with full_output_cov=True it returns the latent (noise-free)
    covariance of f, and adds E[mean function] to the mean."""
    svgp = make_svgp("shared_kernel", mean, whiten, seed=5)
    snap = from_gpflow_svgp(svgp)
    mm = moment_matching_function(snap)
    rng = np.random.default_rng(7)
    for _ in range(3):
        mu = rng.uniform(-1, 1, 3)
        A = 0.4 * rng.normal(size=(3, 3))
        S = A @ A.T + 0.01 * np.eye(3)
        ref_m, ref_c = gpflow.conditionals.uncertain_conditional(
            tf.constant(mu[None, :]),
            tf.constant(S[None, :, :]),
            svgp.inducing_variable,
            svgp.kernel,
            svgp.q_mu,
            svgp.q_sqrt,
            mean_function=svgp.mean_function,
            full_output_cov=True,
            white=whiten,
        )
        m, c, _ = mm(mu, S)
        np.testing.assert_allclose(np.array(m).ravel(), ref_m.numpy()[0], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(np.array(c), ref_c.numpy()[0], rtol=1e-7, atol=1e-12)


def test_unsupported_kernels_and_likelihoods_raise_type_error():
    Z = np.zeros((3, 2))
    matern = gpflow.models.SVGP(gpflow.kernels.Matern52(), gpflow.likelihoods.Gaussian(), IP(Z))
    with pytest.raises(TypeError, match="Matern52.*SquaredExponential"):
        moment_matching_function(matern)
    with pytest.raises(TypeError, match="Matern52.*SquaredExponential"):
        from_gpflow_svgp(matern)
    poisson = gpflow.models.SVGP(SE(), gpflow.likelihoods.Poisson(), IP(Z))
    with pytest.raises(TypeError, match="Poisson.*Gaussian.*Bernoulli"):
        from_gpflow_svgp(poisson)
    linear_mean = gpflow.models.SVGP(
        SE(),
        gpflow.likelihoods.Gaussian(),
        IP(Z),
        mean_function=gpflow.functions.Linear(np.ones((2, 1))),
    )
    with pytest.raises(TypeError, match="Linear.*Zero.*Constant"):
        from_gpflow_svgp(linear_mean)
    with pytest.raises(TypeError, match="SparseGPSnapshot or a gpflow.models.SVGP"):
        sparse_gp_function("not a gp")


class _FakeMixture:
    """The attribute contract of moderl_ocp.dynamics.MixtureOfSVGPExperts (docs/architecture.md)."""

    def __init__(self, desired_mode):
        self.experts = [make_svgp("separate", seed=10 + k, D=4) for k in range(2)]
        rng = np.random.default_rng(4)
        Zh = rng.uniform(-2, 2, (10, 2))
        self.gating = gpflow.models.SVGP(
            SE(lengthscales=[0.8, 0.8]),
            gpflow.likelihoods.Bernoulli(),
            IP(Zh),
            q_mu=rng.normal(size=(10, 1)),
            q_sqrt=_q_sqrt(rng, 1, 10, 0.5),
        )
        self.desired_mode, self.num_experts, self.state_dim, self.action_dim = desired_mode, 2, 2, 2


@pytest.mark.parametrize("desired_mode", [0, 1])
def test_snapshot_of_mixture_and_gating_sign(desired_mode):
    model = _FakeMixture(desired_mode)
    snap = snapshot(model, scenario={"name": "x"})
    assert snap.num_experts == 2 and snap.desired_mode == desired_mode
    assert snap.gating_sign == (1.0 if desired_mode == 0 else -1.0)
    assert snap.scenario == {"name": "x"}
    s = np.array([0.3, -0.4])
    mu, var = (t.numpy()[0, 0] for t in model.gating.predict_f(s[None, :]))
    # Pr(α = 0 | s) = Φ(μ_h / √(1 + σ²_h)) from GPflow's moments (GPflow's own inv_probit
    # squashes Φ into [1e-3, 1 − 1e-3], which the model contract does not use)
    p0 = float(ndtr(mu / np.sqrt(1.0 + var)))
    expected = p0 if desired_mode == 0 else 1.0 - p0
    prob = float(mode_probability(snap, "paper")(s, np.zeros((2, 2))))
    assert abs(prob - expected) < 1e-12
    # the lower confidence bound: sign · μ_h − κ σ_h in place of sign · μ_h
    sign = 1.0 if desired_mode == 0 else -1.0
    for kappa in (0.5, 2.0):
        lcb = float(ndtr((sign * mu - kappa * np.sqrt(var)) / np.sqrt(1.0 + var)))
        got = float(mode_probability(snap, "paper", pessimism=kappa)(s, np.zeros((2, 2))))
        assert abs(got - lcb) < 1e-12 and got < prob
    with pytest.raises(ValueError, match=r"pessimism must be .*>= 0.*got -1"):
        mode_probability(snap, "paper", pessimism=-1.0)


def test_snapshot_of_real_mixture():
    dyn = pytest.importorskip("moderl_ocp.dynamics")
    from moderl_ocp.envs import Transitions

    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (40, 2))
    a = rng.uniform(-1, 1, (40, 2))
    data = Transitions(s, a, s + 0.2 * a, np.zeros(40, dtype=int))
    model = dyn.MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=10, num_inducing_gating=12, desired_mode=0
    )
    snap = snapshot(model)
    X = rng.uniform(-1, 1, (5, 2))
    ref = model.predict_mode_probability(X)[:, snap.desired_mode]
    f = mode_probability(snap, "paper")
    got = [float(f(x, np.zeros((2, 2)))) for x in X]
    np.testing.assert_allclose(got, ref, rtol=1e-9)
    ref_m, ref_v = model.predict_experts_f(np.hstack([X, X]))
    m, v = sparse_gp_function(snap.experts[1])(np.hstack([X, X])[2])
    np.testing.assert_allclose(np.array(m).ravel(), ref_m[1, 2], rtol=1e-9)
    np.testing.assert_allclose(np.array(v).ravel(), ref_v[1, 2], rtol=1e-9)


def test_a_scenario_snapshot_carries_its_signal_names_in_the_metadata():
    """The quadcopter scenario's names travel in the snapshot's metadata (not guessed from
    its dimension on export); given metadata wins."""
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.export.contract import signal_names

    model = _FakeMixture(0)
    snap = snapshot(model, scenario=paper_scenario())
    assert [e["name"] for e in snap.metadata["state"]] == ["x", "y"]
    assert [(e["name"], e["unit"]) for e in snap.metadata["action"]] == [
        ("vx", "m/s"),
        ("vy", "m/s"),
    ]
    assert snap.metadata["time_unit"] == "s"
    state, action, unit = signal_names(dataclasses.replace(snap, scenario=None))
    assert [e["name"] for e in state] == ["x", "y"] and unit == "s"  # from the metadata alone
    mine = snapshot(model, scenario=paper_scenario(), metadata={"state": [{"name": "p"}] * 2})
    assert mine.metadata["state"] == [{"name": "p"}] * 2  # the caller's names are kept
    assert (
        snapshot(model, scenario={"name": "x"}).metadata.get("state") is None
    )  # a dict names nothing
