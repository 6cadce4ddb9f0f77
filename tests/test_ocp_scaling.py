"""Derivative paths, transcriptions and propagation options agree (issue 12)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from moderl_ocp.ocp import ModelFunctions, OCPProblem, SolverSettings, TrajectoryOptimizer
from moderl_ocp.ocp.cached import CachedRollout
from moderl_ocp.ocp.testing import synthetic_snapshot


@pytest.fixture(scope="module")
def model() -> ModelFunctions:
    return ModelFunctions.from_snapshot(synthetic_snapshot(num_inducing=20, num_gating_inducing=30))


def _problem(model: ModelFunctions, **kw) -> OCPProblem:
    sc = model.scenario
    base = dict(horizon=8, strategy="moderl", beta=1.0, delta=0.3)
    base.update(kw)
    return OCPProblem.from_scenario(sc, **base)


def test_stagewise_rollout_jacobian_equals_casadi_chain(model):
    rng = np.random.default_rng(3)
    T = 7
    chain = CachedRollout(model.step, T, jacobian="chain")
    stage = CachedRollout(model.step, T, jacobian="stagewise")
    for _ in range(2):
        A, s0 = rng.uniform(-1, 1, (2, T)), rng.uniform(-1, 1, 2)
        j1, j2 = np.array(chain.jacobian(A, s0)), np.array(stage.jacobian(A, s0))
        assert np.abs(j1).max() > 1e-3
        np.testing.assert_allclose(j2, j1, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="jacobian"):
        CachedRollout(model.step, T, jacobian="reverse")


def _nlp_functions(opt: TrajectoryOptimizer) -> ca.Function:
    o = opt.opti
    return ca.Function("nlp", [o.x, o.p], [o.f, o.g, ca.gradient(o.f, o.x), ca.jacobian(o.g, o.x)])


@pytest.mark.parametrize("risk,backoff", [("per_step", 2.0), ("episode", 0.0)])
def test_stagewise_nlp_equals_plain_casadi(model, risk, backoff):
    prob = _problem(model, risk=risk, state_backoff=backoff)
    new = TrajectoryOptimizer(model, prob)  # the default: stagewise
    ref = TrajectoryOptimizer(model, prob, SolverSettings(derivatives="casadi"))
    assert new.settings.derivatives == "stagewise" and new._stagewise is not None
    assert new.opti.ng == ref.opti.ng and new._constraint_blocks() == ref._constraint_blocks()
    f_new, f_ref = _nlp_functions(new), _nlp_functions(ref)
    p_new = np.array(new.opti.value(new.opti.p)).reshape(-1)
    p_ref = np.array(ref.opti.value(ref.opti.p)).reshape(-1)
    rng = np.random.default_rng(0)
    for _ in range(2):
        x = rng.uniform(-0.8, 0.8, new.opti.nx)
        for a, b in zip(f_new(x, p_new), f_ref(x, p_ref), strict=True):
            a, b = np.array(a), np.array(b)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10 * max(1.0, np.abs(b).max()))
