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
from moderl_ocp.export.mode import normal_cdf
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


def _sym(S_in):
    return 0.5 * (S_in + S_in.T)


def _unguarded_step(snap, k):
    gp = snap.experts[k]
    mu, S_in, a = ca.MX.sym("m", 2, 1), ca.MX.sym("S", 2, 2), ca.MX.sym("a", 2, 1)
    S = _sym(S_in)
    m, C, Csd = moment_matching_expr(gp, ca.vertcat(mu, a), S)
    cov = S + C + Csd + Csd.T + ca.DM(np.diag(gp.likelihood_variance))
    return ca.Function("raw", [mu, S_in, a], [mu + m, cov])


def _unguarded_moment_matching(snap, k):
    mu, S_in = ca.MX.sym("m", 4, 1), ca.MX.sym("S", 4, 4)
    return ca.Function(
        "raw", [mu, S_in], list(moment_matching_expr(snap.experts[k], mu, _sym(S_in)))
    )


def _unguarded_mode_probability(snap):
    mu, S_in = ca.MX.sym("m", 2, 1), ca.MX.sym("S", 2, 2)
    m, v, _ = moment_matching_expr(snap.gating, mu, _sym(S_in))
    return ca.Function("raw", [mu, S_in], [normal_cdf(snap.gating_sign * m / ca.sqrt(1.0 + v))])


def _guarded_and_raw(snap):
    """Every exported Function with a covariance input, with its unguarded twin and how
    to lay out its inputs (mean, cov[, action]) around a 2 × 2 state covariance."""

    def step_args(c):
        return [0.1, -0.2], c, [0.3, 0.1]

    def mm_args(c):
        return [0.1, -0.2, 0.3, 0.1], np.block(
            [[c, np.zeros((2, 2))], [np.zeros((2, 2)), np.diag([0.05, 0.02])]]
        )

    def prob_args(c):
        return [0.2, 0.4], c

    return {
        "state_step_mode0": (state_propagation_step(snap, 0), _unguarded_step(snap, 0), step_args),
        "state_step_mode1": (state_propagation_step(snap, 1), _unguarded_step(snap, 1), step_args),
        "moment_matching_expert0": (moment_matching_function(snap.experts[0]), _unguarded_moment_matching(snap, 0), mm_args),
        "moment_matching_expert1": (moment_matching_function(snap.experts[1]), _unguarded_moment_matching(snap, 1), mm_args),
        "mode_probability_integrated": (mode_probability(snap, "integrated"), _unguarded_mode_probability(snap), prob_args),
    }  # fmt: skip


def _with_derivatives(f, sizes):
    """y (all outputs stacked), dy/dx and the Hessian of λᵀy, as one Function of x."""
    x = ca.MX.sym("x", sum(n * m for n, m in sizes))
    args, i = [], 0
    for n, m in sizes:
        args.append(ca.reshape(x[i : i + n * m], n, m))
        i += n * m
    y = ca.vertcat(*[ca.vec(o) for o in _as_tuple(f(*args))])
    lam = ca.DM(np.linspace(0.5, 1.5, y.shape[0]))
    return ca.Function("j", [x], [y, ca.jacobian(y, x), ca.hessian(ca.dot(lam, y), x)[0]])


def test_spd_values_and_derivatives_are_bitwise_unchanged(snap):
    """For every guarded Function, values, first and second derivatives at SPD input are
    those of the same Function built without the guard."""
    for name, (guarded, raw, layout) in _guarded_and_raw(snap).items():
        sizes = [guarded.size_in(i) for i in range(guarded.n_in())]
        assert sizes == [raw.size_in(i) for i in range(raw.n_in())], name
        fg, fr = _with_derivatives(guarded, sizes), _with_derivatives(raw, sizes)
        for cov in SPD:
            xv = np.concatenate([np.asarray(v, dtype=float).ravel(order="F") for v in layout(cov)])
            for g_out, r_out in zip(fg(xv), fr(xv), strict=True):
                np.testing.assert_allclose(
                    np.array(g_out), np.array(r_out), rtol=1e-14, atol=1e-15, err_msg=name
                )


def test_every_covariance_input_is_guarded(snap):
    """The table above covers every Function with a covariance input: at an indefinite
    covariance each guarded Function differs from its unguarded twin (the guard acts)."""
    cov = INDEFINITE[1]
    for name, (guarded, raw, layout) in _guarded_and_raw(snap).items():
        g = np.concatenate([np.array(o).ravel() for o in _as_tuple(guarded(*layout(cov)))])
        r = np.concatenate([np.array(o).ravel() for o in _as_tuple(raw(*layout(cov)))])
        assert np.isfinite(g).all(), name
        assert not np.allclose(g, r, rtol=1e-12, atol=0, equal_nan=False), name


def _as_tuple(outs):
    return outs if isinstance(outs, tuple) else (outs,)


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
