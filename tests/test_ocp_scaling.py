"""Derivative paths, transcriptions and propagation options agree."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from moderl_ocp.ocp import ModelFunctions, OCPProblem, SolverSettings, TrajectoryOptimizer
from moderl_ocp.ocp.rollout_callback import CachedRollout
from moderl_ocp.testing.models import synthetic_snapshot


@pytest.fixture(scope="module")
def model() -> ModelFunctions:
    return ModelFunctions.from_snapshot(synthetic_snapshot(num_inducing=20, num_gating_inducing=30))


def _problem(model: ModelFunctions, **kw) -> OCPProblem:
    sc = model.scenario
    base = dict(horizon=8, strategy="moderl", beta=1.0, delta=0.3)
    base.update(kw)
    return OCPProblem.from_task(sc, **base)


def test_cholesky_step_equals_the_step_on_cholesky_factors(model):
    from moderl_ocp.ocp.stage_functions import cholesky_step, with_stage_jacobian

    rng = np.random.default_rng(5)
    ds, du = model.state_dim, model.action_dim
    rows, cols = np.tril_indices(ds)
    staged = with_stage_jacobian(cholesky_step(model.step, ds, du))
    for _ in range(3):
        m, a = rng.uniform(-1, 1, ds), rng.uniform(-1, 1, du)
        B = rng.normal(size=(ds, ds))
        S = 0.05 * (B @ B.T) + 0.01 * np.eye(ds)
        L = np.linalg.cholesky(S)
        z1 = np.array(staged(np.concatenate([m, L[rows, cols]]), a)).reshape(-1)
        m_ref, S_ref = (np.array(v) for v in model.step(m, S, a))
        np.testing.assert_allclose(z1[:ds], m_ref.reshape(-1), rtol=0, atol=1e-12)
        L1 = np.linalg.cholesky(0.5 * (S_ref + S_ref.T))  # numpy's factor of the next Σ
        np.testing.assert_allclose(z1[ds:], L1[rows, cols], rtol=0, atol=1e-12)
    # its custom Jacobian is CasADi's own (the derivatives IPOPT gets are exact)
    z, u = ca.MX.sym("z", staged.size1_in(0)), ca.MX.sym("u", du)
    plain = cholesky_step(model.step, ds, du)
    j_new = ca.Function("j", [z, u], [ca.jacobian(staged(z, u), ca.vertcat(z, u))])
    j_ref = ca.Function("j", [z, u], [ca.jacobian(plain(z, u), ca.vertcat(z, u))])
    x0 = np.concatenate([m, L[rows, cols]])
    np.testing.assert_allclose(np.array(j_new(x0, a)), np.array(j_ref(x0, a)), atol=1e-12)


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


def test_stagewise_rollout_jacobian_in_triangle_coordinates_equals_casadi_chain():
    """Above Ds = 2 the stage Jacobians take the covariances' lower triangles only; the
    chained Jacobian of every vec(cov) entry (both (i, j) and (j, i)) equals CasADi's."""
    from moderl_ocp.testing.models import point_mass_snapshot

    step = ModelFunctions.from_snapshot(point_mass_snapshot(2)).step  # Ds = 4, Du = 2
    T = 4
    chain = CachedRollout(step, T, jacobian="chain")
    stage = CachedRollout(step, T, jacobian="stagewise")
    assert len(stage._cov_coordinates(4)[0]) == 10
    rng = np.random.default_rng(4)
    A, s0 = rng.uniform(-1, 1, (2, T)), rng.uniform(-0.5, 0.5, 4)
    j1, j2 = np.array(chain.jacobian(A, s0)), np.array(stage.jacobian(A, s0))
    assert np.abs(j1[4 * T :]).max() > 1e-6  # the covariances do depend on the actions
    np.testing.assert_allclose(j2, j1, rtol=1e-9, atol=1e-12 * np.abs(j1).max())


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


@pytest.mark.parametrize("risk,backoff", [("per_step", 2.0), ("episode", 0.0)])
def test_multiple_shooting_stage_jacobians_equal_plain_casadi(model, risk, backoff, monkeypatch):
    import moderl_ocp.ocp.shooting as shooting

    prob = _problem(model, risk=risk, state_backoff=backoff)
    settings = SolverSettings(transcription="multiple")
    new = TrajectoryOptimizer(model, prob, settings)
    assert type(new.transcription).__name__ == "StagewiseMultipleShooting"
    monkeypatch.setattr(shooting, "with_stage_jacobian", lambda fn, name=None: fn)
    ref = TrajectoryOptimizer(model, prob, settings)  # the same NLP on CasADi's own AD
    f_new, f_ref = _nlp_functions(new), _nlp_functions(ref)
    p = np.array(new.opti.value(new.opti.p)).reshape(-1)
    rng = np.random.default_rng(1)
    for _ in range(2):
        x = rng.uniform(0.05, 0.8, new.opti.nx)  # Cholesky diagonals > 0
        for a, b in zip(f_new(x, p), f_ref(x, p), strict=True):
            a, b = np.array(a), np.array(b)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10 * max(1.0, np.abs(b).max()))


def _monte_carlo(snapshot, s0, actions, n=40000, seed=0):
    """Particles through the desired expert: s' = s + f(s, a) + ε, f ~ GP marginal."""
    from moderl_ocp.export.numeric import predict

    gp, rng = snapshot.expert(None), np.random.default_rng(seed)
    S = np.tile(s0, (n, 1))
    out = [S.copy()]
    for a in actions:
        m, v = predict(gp, np.hstack([S, np.tile(a, (n, 1))]))
        S = S + m + np.sqrt(v + gp.likelihood_variance) * rng.standard_normal(S.shape)
        out.append(S.copy())
    X = np.array(out)
    return X.mean(1), np.array([np.cov(x.T) for x in X])


@pytest.fixture(scope="module")
def snapshot():
    return synthetic_snapshot(num_inducing=20, num_gating_inducing=30)


# the documented errors against Monte Carlo (docs/ocp.md, "Propagation"), on this problem:
# largest |mean error| over t and dims in units of the MC standard deviation, and largest
# relative error of the standard deviations
MEAN_ERROR = {"exact": 0.01, "linearized": 0.06, "mean": 0.06}
SD_ERROR = {"exact": 0.02, "linearized": 0.08, "mean": 0.1}


@pytest.mark.parametrize("kind", ["exact", "linearized", "mean"])
def test_propagation_error_against_monte_carlo(snapshot, kind):
    model = ModelFunctions.from_snapshot(snapshot)
    prob = _problem(model, horizon=10, strategy="greedy_constrained")
    actions = TrajectoryOptimizer(model, prob).solve().actions
    ev = TrajectoryOptimizer(model, prob, SolverSettings(propagation=kind)).evaluate(actions)
    mean_mc, cov_mc = _monte_carlo(snapshot, np.array(prob.start), actions)
    sd_mc = np.sqrt(np.diagonal(cov_mc, axis1=1, axis2=2))[1:]
    sd = np.sqrt(np.diagonal(ev["covariances"], axis1=1, axis2=2))[1:]
    mean_err = np.max(np.abs(ev["means"][1:] - mean_mc[1:]) / sd_mc)
    rel = np.max(np.abs(sd - sd_mc) / sd_mc)
    assert mean_err <= MEAN_ERROR[kind]
    assert rel <= SD_ERROR[kind]
    if kind != "exact":  # the cheap ones must actually be worse, or the test is vacuous
        assert max(mean_err / MEAN_ERROR["exact"], rel / SD_ERROR["exact"]) > 1


@pytest.mark.parametrize(
    "settings",
    [
        SolverSettings(derivatives="cached"),
        SolverSettings(derivatives="casadi"),
        SolverSettings(transcription="multiple"),
        SolverSettings(transcription="multiple", derivatives="casadi"),
        SolverSettings(lbfgs_history=50, warm_start_tol=1e-2),
        SolverSettings(transcription="multiple", lbfgs_history=50, warm_start_tol=1e-2),
    ],
    ids=[
        "cached",
        "casadi",
        "multiple",
        "multiple-casadi",
        "large-size-auto-values",
        "multiple-large-size-auto-values",
    ],
)
def test_every_transcription_gives_the_same_plan(model, settings):
    prob = _problem(model, strategy="greedy_constrained")
    tight = dict(tol=1e-9, acceptable_iter=0)
    ref = TrajectoryOptimizer(model, prob, SolverSettings(**tight)).solve()
    res = TrajectoryOptimizer(model, prob, settings.with_(**tight)).solve()
    assert ref.success and res.success
    assert res.objective == pytest.approx(ref.objective, rel=1e-6)
    np.testing.assert_allclose(res.actions, ref.actions, atol=1e-3)


@pytest.mark.parametrize("kind,cost_error", [("linearized", 0.01), ("mean", 0.01)])
def test_cheaper_propagation_plans_cost_little_more(model, kind, cost_error):
    prob = _problem(model, strategy="greedy_constrained")
    exact = TrajectoryOptimizer(model, prob)
    ref = exact.solve()
    res = TrajectoryOptimizer(model, prob, SolverSettings(propagation=kind)).solve()
    assert res.success
    ev = exact.evaluate(res.actions)  # its plan, judged by exact moment matching
    assert ev["cost"] == pytest.approx(ref.cost, rel=cost_error)
    assert ev["mode_probs"][1:].min() >= prob.probability_level - 0.02


def test_propagation_settings_are_checked(model):
    from moderl_ocp.testing.models import linear_gaussian_model

    with pytest.raises(ValueError, match="propagation"):
        SolverSettings(propagation="unscented")
    with pytest.raises(ValueError, match="lbfgs_history"):
        SolverSettings(lbfgs_history=0)
    with pytest.raises((ValueError, TypeError), match="warm_start_tol"):
        SolverSettings(warm_start_tol="fast")
    with pytest.raises(ValueError, match="cannot switch"):
        linear_gaussian_model().with_propagation("linearized")
    assert model.with_propagation("mean").propagation == "mean"
    small = SolverSettings().resolved(15, 2)
    large = SolverSettings().resolved(60, 2)
    assert (small.warm_start_tol, small.lbfgs_history) == (None, 6)
    assert (large.warm_start_tol, large.lbfgs_history) == (1e-2, 50)
    assert "limited_memory_max_history" not in small.ipopt_dict()
    assert large.ipopt_dict()["limited_memory_max_history"] == 50


@pytest.mark.slow
def test_four_state_round_trip_train_export_solve_mpc():
    """A 4-state point mass with a drag disc: train (GPflow) → export → solve → MPC."""
    import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
    from moderl_ocp import export
    from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
    from moderl_ocp.envs import Transitions
    from moderl_ocp.ocp import MPC, MPCSettings
    from moderl_ocp.testing.models import POINT_MASS_DT, point_mass_problem, point_mass_transitions

    d = point_mass_transitions(2, 300, seed=0)
    data = Transitions(d["states"], d["actions"], d["next_states"], d["modes"])
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=20, num_inducing_gating=40, seed=0
    )
    train(model, data, TrainingSettings(batch_size=300, learning_rate=0.02, max_epochs=150,
                                        progress_bar=False))  # fmt: skip
    snap = export.snapshot(model)
    assert (snap.state_dim, snap.action_dim) == (4, 2)
    fns = ModelFunctions.from_snapshot(snap)
    prob = point_mass_problem(2, horizon=10, desired_mode=snap.desired_mode)
    opt = TrajectoryOptimizer(fns, prob)
    res = opt.solve()
    assert res.success and res.max_violation <= 1e-6
    assert res.mode_probs[1:].min() >= prob.probability_level - 1e-6
    start, target = np.array(prob.start), np.array(prob.target)
    # the plan moves towards the target (the horizon is too short to reach it)
    assert np.linalg.norm(res.means[-1] - target) < np.linalg.norm(start - target) - 1.0
    # the same plan through the exported functions: rollout matches the result
    np.testing.assert_allclose(opt.evaluate(res.actions)["means"], res.means, atol=1e-10)
    mpc = MPC(opt, settings=MPCSettings(horizon_mode="receding"))
    s = start.copy()
    for _ in range(3):
        u = np.asarray(mpc(s))
        assert u.shape == (2,) and np.all(np.abs(u) <= 2.0 + 1e-6)  # IPOPT relaxes bounds 1e-8
        v = s[2:] + POINT_MASS_DT * (u - 0.2 * s[2:])  # free-space dynamics, no noise
        s = np.concatenate([s[:2] + POINT_MASS_DT * v, v])
    assert s[0] > start[0] + 0.05  # it moved towards the target
    assert all(step.result.success for step in mpc.steps)


def test_auto_transcription_chooses_by_size_and_keeps_explicit_choices(model):
    """``transcription="auto"`` (the default) is multiple shooting from
    ``multiple_min_horizon`` steps on for Ds ≤ ``multiple_max_state_dim``, single shooting
    below (the paper's T = 15 plans are the single-shooting ones), and explicit choices and
    the settings multiple shooting does not serve keep single shooting."""
    short = TrajectoryOptimizer(model, _problem(model, horizon=8), SolverSettings())
    assert short.settings.transcription == "single"
    assert type(short.transcription).__name__ == "StagewiseShooting"
    auto = SolverSettings(multiple_min_horizon=8)
    chosen = TrajectoryOptimizer(model, _problem(model, horizon=8), auto)
    assert type(chosen.transcription).__name__ == "StagewiseMultipleShooting"
    explicit = TrajectoryOptimizer(
        model, _problem(model, horizon=8), SolverSettings(transcription="multiple")
    )
    a, b = chosen.solve(), explicit.solve()
    assert a.success and b.success
    np.testing.assert_allclose(a.actions, b.actions, rtol=0, atol=1e-12)  # the same NLP
    assert SolverSettings().auto_transcription(30, 2) == "multiple"
    assert SolverSettings().auto_transcription(29, 2) == "single"
    assert SolverSettings().auto_transcription(60, 4) == "single"
    for other in (dict(hessian="exact"), dict(solver="sqpmethod"), dict(jit=True),
                  dict(derivatives="cached"), dict(transcription="single")):  # fmt: skip
        assert SolverSettings(**other).resolved(60, 2).transcription == "single", other
    with pytest.raises(ValueError, match="multiple_min_horizon"):
        SolverSettings(multiple_min_horizon=0)
