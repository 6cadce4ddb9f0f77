"""Behaviour on the exported paper models (paper Fig. 3) and a Monte Carlo check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.special import ndtr

from moderl_ocp.envs import QuadcopterNavigation, paper_scenario
from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, TrajectoryOptimizer, load_model

MODELS = Path(__file__).resolve().parents[1] / "models"
D0, FULL = MODELS / "paper_d0", MODELS / "paper_full"
needs_d0 = pytest.mark.skipif(not (D0 / "snapshot.npz").exists(), reason="models/paper_d0 missing")
needs_full = pytest.mark.skipif(
    not (FULL / "snapshot.npz").exists(), reason="models/paper_full missing"
)
SC = paper_scenario()


@pytest.fixture(scope="module")
def d0_results():
    model = load_model(D0)
    out = {}
    for strategy, beta in (("greedy", 0.0), ("greedy_constrained", 0.0), ("moderl", 10.0)):
        prob = OCPProblem.from_task(SC, strategy=strategy, beta=beta, delta=0.3)
        out[strategy] = TrajectoryOptimizer(model, prob).solve()
    return model, out


@needs_d0
def test_greedy_goes_straight_through_the_turbulent_region(d0_results):
    _, res = d0_results
    r = res["greedy"]
    assert r.success
    modes = SC.modes_at(r.means)
    assert modes.sum() >= 2  # the mean trajectory crosses the fan's region
    assert np.linalg.norm(r.means[-1] - SC.target) < 1.0
    assert r.mode_probs[1:].min() < 0.7  # it ignores the constraint it was not given


@needs_d0
def test_greedy_constrained_respects_delta_and_gets_stuck(d0_results):
    _, res = d0_results
    r = res["greedy_constrained"]
    assert r.success and r.max_violation <= 1e-6
    assert r.mode_probs[1:].min() >= 0.7 - 1e-6
    assert (SC.modes_at(r.means) == 0).all()
    assert np.linalg.norm(r.means[-1] - SC.target) > 2.0  # the local optimum of Fig. 3


@needs_d0
def test_moderl_explores_more_than_greedy_constrained(d0_results):
    model, res = d0_results
    joint = model.entropy_function("joint", SC.horizon + 1)
    h_mod = float(joint(res["moderl"].means.T))
    h_gc = float(joint(res["greedy_constrained"].means.T))
    assert res["moderl"].max_violation <= 1e-6
    assert res["moderl"].entropy == pytest.approx(h_mod)
    assert h_mod > h_gc + 10.0


@needs_d0
def test_moments_and_mode_probabilities_match_monte_carlo(d0_results):
    from moderl_ocp.export import load_snapshot
    from moderl_ocp.export.numeric import mode_probability, predict

    snap = load_snapshot(D0)
    r = d0_results[1]["greedy_constrained"]
    rng = np.random.default_rng(0)
    n = 20000
    s = np.tile(r.means[0], (n, 1))
    expert, gate = snap.expert(), snap.gating
    noise = expert.likelihood_variance
    for t, a in enumerate(r.actions, start=1):
        m, v = predict(expert, np.hstack([s, np.tile(a, (n, 1))]))
        s = s + m + np.sqrt(v + noise) * rng.standard_normal(s.shape)
        mc_mean, mc_cov = s.mean(0), np.cov(s.T)
        sd = np.sqrt(np.diag(r.covariances[t]))
        assert np.all(np.abs(mc_mean - r.means[t]) < 0.05 * sd + 4 * sd / np.sqrt(n) + 1e-3)
        assert np.all(np.abs(mc_cov - r.covariances[t]) <= 0.08 * np.outer(sd, sd) + 1e-9)
        # Pr(α_t = k*): the paper variant is the probit at the mean; integrated over the
        # Monte Carlo states it agrees to within the spread of the state distribution
        assert r.mode_probs[t] == pytest.approx(mode_probability(snap, r.means[t]), abs=1e-9)
        hm, hv = predict(gate, s)
        mc_p = ndtr(snap.gating_sign * hm[:, 0] / np.sqrt(1 + hv[:, 0])).mean()
        integrated = mode_probability(snap, r.means[t], r.covariances[t], "integrated")
        assert mc_p == pytest.approx(integrated, abs=0.01)
        assert mc_p == pytest.approx(r.mode_probs[t], abs=0.03)


@needs_full
def test_closed_loop_mpc_reaches_target_without_turbulence():
    model = load_model(FULL)
    prob = OCPProblem.from_task(SC, strategy="greedy_constrained", delta=0.3)
    first = TrajectoryOptimizer(model, prob).solve()  # the same for every seed
    mpc = MPC(prob, model, MPCSettings(horizon_mode="shrinking"))
    env = QuadcopterNavigation(SC)
    good = 0
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        mpc.reset(plan=first)
        entered = False
        while True:
            obs, _, terminated, truncated, info = env.step(mpc(obs))
            entered |= info["mode"] != SC.desired_mode
            if terminated or truncated:
                break
        assert len(mpc.solve_times) == SC.horizon and (mpc.solve_times > 0).all()
        good += (np.linalg.norm(obs - np.array(SC.target)) <= 0.25) and not entered
    assert good >= 9


@needs_d0
def test_state_backoff_keeps_the_plan_off_the_domain_edge(d0_results):
    """From D0, moderl's exploration runs along y = −3 (the environment terminates outside
    the domain); the scenario's back-off keeps μ_t ± (m + z·σ_t) inside at every step."""
    model, res = d0_results
    backed = res["moderl"]
    prob = OCPProblem.from_task(SC, strategy="moderl", beta=10.0, delta=0.3)
    assert (prob.state_margin, prob.state_backoff) == (0.1, 2.0)
    sd = np.sqrt(np.diagonal(backed.covariances, axis1=1, axis2=2))[1:]
    spread = prob.state_margin + prob.state_backoff * sd
    low, high = np.array(SC.domain_low), np.array(SC.domain_high)
    assert backed.success and backed.max_violation <= 1e-6
    assert np.all(backed.means[1:] - spread >= low - 1e-6)
    assert np.all(backed.means[1:] + spread <= high + 1e-6)
    # without the back-off the same problem puts the mean on the edge itself
    bare = TrajectoryOptimizer(model, prob.with_(state_margin=0.0, state_backoff=0.0)).solve()
    assert bare.success
    edge = np.minimum(bare.means[1:] - low, high - bare.means[1:]).min()
    assert edge < 0.05 < np.minimum(backed.means[1:] - low, high - backed.means[1:]).min()


def test_state_margin_validation():
    with pytest.raises(ValueError, match="state_margin"):
        OCPProblem.from_task(SC, state_margin=-0.1)
    with pytest.raises(ValueError, match="leaves no room"):
        OCPProblem.from_task(SC, state_margin=3.0)
    with pytest.raises(ValueError, match="state_backoff"):
        OCPProblem.from_task(SC, state_backoff=float("nan"))
