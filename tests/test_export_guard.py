"""Covariance inputs are guarded: finite for indefinite input, unchanged for SPD input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from moderl_ocp.export import (
    mode_probability,
    moment_matching_function,
    numeric,
    state_propagation_step,
)
from moderl_ocp.export.moments import moment_matching_expr
from moderl_ocp.export.psd import psd_guard
from moderl_ocp.testing.sparse_gps import random_model_snapshot

INDEFINITE = [
    np.array([[1.0, 2.0], [2.0, 1.0]]),
    np.array([[-1.0, 0.0], [0.0, 0.5]]),
    np.array([[-3.0, 0.2], [0.2, -0.1]]),
    np.array([[0.0, 1.0], [1.0, 0.0]]),
    np.array([[50.0, -80.0], [-80.0, 50.0]]),
]
SPD = [np.array([[0.04, 0.01], [0.01, 0.02]]), np.eye(2) * 0.3, np.diag([1e-6, 0.5])]


@pytest.fixture(scope="module")
def snap():
    return random_model_snapshot(num_inducing=12, num_inducing_gating=15, seed=5)


def _covariance_functions(snap):
    return {
        "state_step_mode0": (state_propagation_step(snap, 0), lambda c: ([0.1, -0.2], c, [0.3, 0.1])),
        "state_step_mode1": (state_propagation_step(snap, 1), lambda c: ([0.1, -0.2], c, [0.3, 0.1])),
        "moment_matching": (
            moment_matching_function(snap.experts[0]),
            lambda c: ([0.1, -0.2, 0.3, 0.1], np.block([[c, np.zeros((2, 2))], [np.zeros((2, 4))]])),
        ),
        "mode_probability_integrated": (mode_probability(snap, "integrated"), lambda c: ([0.2, 0.4], c)),
        "mode_probability_paper": (mode_probability(snap, "paper"), lambda c: ([0.2, 0.4], c)),
    }  # fmt: skip


@pytest.mark.parametrize("cov", INDEFINITE, ids=range(len(INDEFINITE)))
def test_finite_for_indefinite_covariances(snap, cov):
    assert np.linalg.eigvalsh(cov).min() < 0
    for name, (f, args) in _covariance_functions(snap).items():
        outs = f(*args(cov))
        outs = outs if isinstance(outs, tuple) else (outs,)
        for o in outs:
            assert np.isfinite(np.array(o)).all(), name
        if name.startswith("state_step"):
            # the "covariance" out is a covariance again
            assert np.linalg.eigvalsh(np.array(outs[1])).min() > 0, name
        if name.startswith("mode_probability"):
            assert 0.0 <= float(outs[0]) <= 1.0


@pytest.mark.parametrize("cov", SPD, ids=range(len(SPD)))
def test_spd_values_match_numpy_references(snap, cov):
    mu, a = np.array([0.1, -0.2]), np.array([0.3, 0.1])
    for k in range(2):
        m, S = state_propagation_step(snap, k)(mu, cov, a)
        m_ref, S_ref = numeric.propagate(snap, mu, cov, a, mode=k)
        np.testing.assert_allclose(np.array(m).ravel(), m_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.array(S), S_ref, rtol=1e-9, atol=1e-12)
    p = float(mode_probability(snap, "integrated")(mu, cov))
    p_ref = numeric.mode_probability(snap, mu, cov, variant="integrated")
    assert p == pytest.approx(p_ref, abs=1e-11)


def _unguarded_step(snap, k):
    gp = snap.experts[k]
    mu, S_in, a = ca.MX.sym("m", 2, 1), ca.MX.sym("S", 2, 2), ca.MX.sym("a", 2, 1)
    S = 0.5 * (S_in + S_in.T)
    m, C, Csd = moment_matching_expr(gp, ca.vertcat(mu, a), S)
    cov = S + C + Csd + Csd.T + ca.DM(np.diag(gp.likelihood_variance))
    return ca.Function("raw", [mu, S_in, a], [mu + m, cov])


def test_spd_values_and_derivatives_are_bitwise_unchanged(snap):
    guarded, raw = state_propagation_step(snap, 0), _unguarded_step(snap, 0)
    x = ca.MX.sym("x", 8)
    args = (x[:2], ca.reshape(x[2:6], 2, 2), x[6:])
    outs = []
    for f in (guarded, raw):
        y = ca.vertcat(*[ca.vec(o) for o in f(*args)])
        lam = ca.DM(np.linspace(0.5, 1.5, 6))
        outs.append(ca.Function("j", [x], [y, ca.jacobian(y, x), ca.hessian(ca.dot(lam, y), x)[0]]))
    for cov in SPD:
        xv = np.concatenate([[0.1, -0.2], cov.ravel(order="F"), [0.3, 0.1]])
        for g_out, r_out in zip(outs[0](xv), outs[1](xv), strict=True):
            np.testing.assert_allclose(np.array(g_out), np.array(r_out), rtol=1e-14, atol=1e-15)


def test_guard_is_psd_and_identity_on_psd():
    rng = np.random.default_rng(0)
    for n in (2, 3, 4):
        g = psd_guard(n)
        for _ in range(20):
            A = rng.normal(size=(n, n)) * rng.uniform(0.1, 10)
            out = np.array(g(A))
            assert np.allclose(out, out.T)
            assert np.linalg.eigvalsh(out).min() >= -1e-12 * np.abs(out).max()
            B = A @ A.T  # PD: bitwise identical
            np.testing.assert_array_equal(np.array(g(B)), B)
            D = np.diag(rng.uniform(0, 1, n) * (rng.uniform(size=n) > 0.5))  # diagonal PSD
            np.testing.assert_array_equal(np.array(g(D)), D)
        np.testing.assert_array_equal(np.array(g(np.zeros((n, n)))), np.zeros((n, n)))
        # finite first and second derivatives everywhere, including zero and indefinite input
        X = ca.SX.sym("X", n, n)
        y = ca.sum1(ca.sum2(g(X) ** 2))
        H = ca.Function("H", [X], [ca.hessian(y, X)[0], ca.gradient(y, X)])
        for A in (np.zeros((n, n)), rng.normal(size=(n, n)), -np.eye(n)):
            assert all(np.isfinite(np.array(o)).all() for o in H(A))
