"""What δ promises: the per-episode risk budget across MPC re-plans (its ledger, and a Monte
Carlo of the closed loop), and the ``episode`` risk against Monte Carlo on a model whose
mode probability is an exact marginal."""

from __future__ import annotations

import numpy as np
import pytest

from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, TrajectoryOptimizer
from moderl_ocp.ocp.problem import RISKS, constraint_level
from moderl_ocp.testing.models import linear_gaussian_model

# the target lies beyond the boundary x = 1 of the desired half-plane: the constraint binds
PROB = OCPProblem(start=(-2.0, -1.0), target=(2.5, 2.0), action_low=(-5, -5),
                  action_high=(5, 5), horizon=6, strategy="greedy_constrained", delta=0.3)  # fmt: skip


def _closed_loop(mpc: MPC, steps: int, noise: float = 0.0, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    s = np.array(PROB.start)
    mpc.reset()
    for _ in range(steps):
        s = s + 0.2 * mpc(s) + noise * rng.standard_normal(2)


@pytest.mark.parametrize("horizon_mode", ["shrinking", "receding"])
@pytest.mark.parametrize("risk", ["joint", "episode"])
def test_mpc_spends_one_risk_budget_per_episode(risk, horizon_mode):
    """Under the union bound, the risks committed over an episode's re-plans add up to ≤ δ,
    with either horizon mode (before the fix, a shrinking horizon re-split δ every step)."""
    length = 6
    model = linear_gaussian_model(boundary_offset=1.0)
    settings = MPCSettings(horizon_mode=horizon_mode, episode_length=length)
    mpc = MPC(PROB.with_(risk=risk), model, settings)
    _closed_loop(mpc, length)
    committed = np.array([st.committed_risk for st in mpc.steps])
    assert len(committed) == length and np.all(committed >= 0)
    assert committed.sum() <= PROB.delta + 1e-6
    assert mpc.risk_spent == pytest.approx(committed.sum())
    if risk == "joint":
        # every state of the episode is bounded at 1 − δ/T_episode, whatever the re-plan's horizon
        level = 1 - PROB.delta / length
        for st in mpc.steps:
            assert st.result.mode_probs[1:].min() >= level - 1e-6
        assert committed == pytest.approx(np.full(length, PROB.delta / length))
    else:
        # each re-plan gets what is left, and its plan keeps within it
        spent = 0.0
        for st in mpc.steps:
            assert st.risk_budget == pytest.approx(PROB.delta - spent)
            assert st.result.summed_risk <= st.risk_budget + 1e-6
            spent += st.committed_risk
        if horizon_mode == "shrinking":  # the plans end with the episode: the budget is used
            assert committed.sum() > 0.5 * PROB.delta


@pytest.mark.parametrize("horizon_mode", ["shrinking", "receding"])
@pytest.mark.parametrize("risk", ["joint", "episode"])
def test_closed_loop_leaves_the_mode_in_at_most_delta_of_the_episodes(risk, horizon_mode):
    """A Monte Carlo of the closed loop, independent of the MPC's ledger: episodes of the
    linear-Gaussian system the model describes exactly (s' = s + 0.2 a + ε, ε ~ N(0, 10⁻³ I)),
    driven by the MPC from the measured state; at every visited state the mode is drawn
    from the model's gating (latent h = 1 − x + g, g ~ N(0, ½), α = k* iff h + ε > 0). The
    fraction of episodes that ever leave the desired mode is at most δ (3 standard errors);
    with a shrinking horizon the budget is spent, so the bound is not vacuous."""
    length, episodes, draws = 6, 8, 25_000
    model = linear_gaussian_model(boundary_offset=1.0)
    settings = MPCSettings(horizon_mode=horizon_mode, episode_length=length)
    mpc = MPC(PROB.with_(risk=risk), model, settings)
    rng = np.random.default_rng(7)
    left = []
    for _ in range(episodes):
        s, xs = np.array(PROB.start), []
        mpc.reset()
        for _ in range(length):
            s = s + 0.2 * mpc(s) + np.sqrt(1e-3) * rng.standard_normal(2)
            xs.append(s[0])
        h = 1.0 - np.array(xs)[None, :] + np.sqrt(0.5) * rng.standard_normal((draws, length))
        left.append(np.any(h + rng.standard_normal((draws, length)) <= 0, axis=1))
    p = float(np.concatenate(left).mean())
    se = np.sqrt(PROB.delta * (1 - PROB.delta) / (episodes * draws))
    assert p <= PROB.delta + 3 * se, p
    if horizon_mode == "shrinking":
        assert p > 0.5 * PROB.delta, p


def test_a_state_pushed_past_the_level_is_a_recorded_overspend():
    """With noise, a measured state can fall below the level the plan had for it; the
    step is then solved with a lowered level, marked ``recovered``, and what it commits is
    counted as it is (the ledger never hides an overspend)."""
    length = 6
    model = linear_gaussian_model(boundary_offset=1.0)
    settings = MPCSettings(horizon_mode="shrinking", episode_length=length)
    mpc = MPC(PROB.with_(risk="joint"), model, settings)
    _closed_loop(mpc, length, noise=0.2, seed=3)
    for st in mpc.steps:
        if st.recovered:
            assert st.committed_risk > PROB.delta / length
        else:
            assert st.committed_risk == pytest.approx(PROB.delta / length)
    assert any(st.recovered for st in mpc.steps)


def _sample_leave_probability(result, n: int, seed: int) -> float:
    """Monte Carlo of the linear-Gaussian model: states from its exact dynamics, the mode at
    each state from its gating latent h = b − wᵀs + g, g ~ N(0, v), α = k* iff h + ε > 0."""
    rng = np.random.default_rng(seed)
    T = len(result.actions)
    s = np.tile(np.array(PROB.start), (n, 1))
    left = np.zeros(n, dtype=bool)
    W = 1e-3 * np.eye(2)
    L = np.linalg.cholesky(W)
    for t in range(T):
        s = s + 0.2 * result.actions[t] + rng.standard_normal((n, 2)) @ L.T
        h = 1.0 - s[:, 0] + np.sqrt(0.5) * rng.standard_normal(n)
        left |= h + rng.standard_normal(n) <= 0
    return float(left.mean())


@pytest.mark.parametrize("delta", [0.1, 0.3])
def test_episode_risk_holds_against_monte_carlo(delta):
    """A plan under risk='episode' leaves the desired mode in at most δ of its sampled
    trajectories; the paper's per-step level with the same δ does not keep that promise."""
    model = linear_gaussian_model(boundary_offset=1.0)
    n = 200_000
    episode = TrajectoryOptimizer(model, PROB.with_(risk="episode", delta=delta)).solve()
    assert episode.success and episode.summed_risk == pytest.approx(delta, abs=1e-5)
    p = _sample_leave_probability(episode, n, seed=1)
    se = np.sqrt(delta * (1 - delta) / n)
    assert p <= delta + 3 * se
    assert p > 0.5 * delta  # the budget is spent, so the bound is not vacuous
    per_step = TrajectoryOptimizer(model, PROB.with_(risk="per_step", delta=delta)).solve()
    assert _sample_leave_probability(per_step, n, seed=2) > delta + 3 * se


def test_risk_words_and_levels():
    assert RISKS == ("per_step", "joint", "episode")
    assert constraint_level(0.3, 15, "per_step") == pytest.approx(0.7)
    assert constraint_level(0.3, 15, "joint") == pytest.approx(0.98)
    assert constraint_level(0.3, 15, "episode") == pytest.approx(0.7)  # the cap per step
    assert PROB.with_(risk="episode").risk_budget == 0.3
    assert PROB.risk_budget is None
    with pytest.raises(ValueError, match="risk"):
        PROB.with_(risk="episodic")
    opt = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=1.0), PROB)
    with pytest.raises(ValueError, match="risk_budget"):
        opt.solve(risk_budget=0.2)  # per_step has no summed budget
    ep = TrajectoryOptimizer(linear_gaussian_model(boundary_offset=1.0), PROB.with_(risk="episode"))
    with pytest.raises(ValueError, match="risk_budget"):
        ep.solve(risk_budget=float("nan"))
    # a larger budget buys a plan closer to the target
    tight, loose = ep.solve(risk_budget=0.05), ep.solve(risk_budget=0.6)
    assert tight.summed_risk <= 0.05 + 1e-6 and loose.summed_risk <= 0.6 + 1e-6
    assert loose.cost < tight.cost


def test_terminal_delta_holds_the_final_state_tighter():
    model = linear_gaussian_model(boundary_offset=1.0)
    loose = TrajectoryOptimizer(model, PROB).solve()
    tight = TrajectoryOptimizer(model, PROB.with_(terminal_delta=0.01)).solve()
    assert loose.mode_probs[-1] == pytest.approx(0.7, abs=1e-4)  # the target pulls s_T onto it
    assert tight.mode_probs[-1] >= 0.99 - 1e-6
    assert tight.mode_probs[1:-1].min() >= 0.7 - 1e-6 and tight.cost > loose.cost
    with pytest.raises(ValueError, match="delta"):
        PROB.with_(terminal_delta=1.5)


def test_terminal_delta_does_not_hold_the_start_state_to_it():
    """A one-step MPC re-plan from a state between the two levels is solved, not refused."""
    opt = TrajectoryOptimizer(
        linear_gaussian_model(boundary_offset=1.0), PROB.with_(horizon=1, terminal_delta=0.01)
    )
    start = np.array([-0.9, 0.0])  # Pr ≈ 0.94: above 1 − δ = 0.7, below 1 − 0.01
    assert 0.7 < opt.start_probability(start) < 0.99
    res = opt.solve(start=start)
    assert res.mode_probs[-1] >= 0.99 - 1e-6


def test_mode_margin_keeps_the_plan_its_closed_form_distance_from_the_boundary():
    """With the ``integrated`` probability and margin r, the binding final state sits where
    Φ((b − x_T)/√(1 + v + Σ_xx + r²)) = 1 − δ: r further back than without the margin."""
    import dataclasses

    from scipy.stats import norm

    base = linear_gaussian_model(boundary_offset=1.0)
    model = dataclasses.replace(base, mode_probability_variant="integrated")
    model._cache.update(base._cache)
    prob = PROB.with_(mode_probability="integrated")
    finals = {}
    for r in (0.0, 0.5):
        res = TrajectoryOptimizer(model, prob.with_(mode_margin=r)).solve()
        assert res.success
        var_x = np.asarray(res.covariances)[-1][0, 0]
        expected = 1.0 - norm.ppf(0.7) * np.sqrt(1.0 + 0.5 + var_x + r * r)
        finals[r] = np.asarray(res.means)[-1][0]
        assert finals[r] == pytest.approx(expected, abs=1e-4)
    assert finals[0.5] < finals[0.0] - 0.04
    with pytest.raises(ValueError, match="mode_margin"):
        PROB.with_(mode_margin=0.5)  # the 'paper' variant has no state distribution to widen


def test_agent_settings_hand_the_mode_margin_to_every_plan():
    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs.scenario import SCENARIOS

    with pytest.raises(ValueError, match=r"mode_margin=0.2 needs mode_probability='integrated'"):
        AgentSettings.from_preset("paper", mode_margin=0.2)
    with pytest.raises(
        ValueError, match=r"mode_margin must be a finite number in \[0, 10\]; got -1"
    ):
        AgentSettings.from_preset("paper", mode_margin=-1.0, mode_probability="integrated")
    settings = AgentSettings.from_preset("paper", mode_margin=0.2, mode_probability="integrated")
    planner = Planner(SCENARIOS["paper"](), settings)
    assert planner._problem(beta=1.0, delta=0.3).mode_margin == 0.2


def test_the_exploit_phase_plans_with_its_own_margin():
    """``exploit_margin`` replaces ``mode_margin`` only once the agent exploits, and the
    episode's levels carry the exploit phase's β = 0 and δ."""
    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.decisions import beta_for, episode_levels
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs.scenario import SCENARIOS

    with pytest.raises(ValueError, match=r"exploit_margin=0.4 needs mode_probability='integrated'"):
        AgentSettings.from_preset("paper", exploit_margin=0.4)
    with pytest.raises(ValueError, match=r"exploit_margin must be a finite number in \[0, 10\]"):
        AgentSettings.from_preset("paper", exploit_margin=-0.1, mode_probability="integrated")
    settings = AgentSettings(
        mode_margin=0.2, exploit_margin=0.4, mode_probability="integrated",
        exploit_after="reached", exploit_delta=0.1,
    )  # fmt: skip
    kw = {"agent_succeeded": False, "log_offset": 0.0, "horizon": 15}
    explore = episode_levels(settings, 3, reached_before=False, **kw)
    exploit = episode_levels(settings, 3, reached_before=True, **kw)
    assert (explore.exploit, explore.margin, explore.delta) == (False, 0.2, 0.3)
    assert explore.beta == pytest.approx(beta_for(settings, 3, False)) and explore.beta > 0
    assert (exploit.exploit, exploit.margin, exploit.delta, exploit.beta) == (True, 0.4, 0.1, 0.0)
    planner = Planner(SCENARIOS["paper"](), settings)
    assert planner._problem(0.0, 0.1, exploit.margin).mode_margin == 0.4
    assert planner._problem(1.0, 0.3).mode_margin == 0.2  # None: the exploring margin


def test_agent_settings_hand_the_pessimism_to_every_plan():
    """``mode_pessimism`` κ reaches the planner's mode probability: at a state the
    snapshot's gating has not pinned down, the plan's probability is the closed-form LCB."""
    from scipy.stats import norm

    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs.scenario import SCENARIOS
    from moderl_ocp.export import sparse_gp_function
    from moderl_ocp.testing.models import synthetic_snapshot

    with pytest.raises(ValueError, match=r"mode_pessimism must be a finite number in \[0, 10\]"):
        AgentSettings.from_preset("paper", mode_pessimism=-0.5)
    snap = synthetic_snapshot()
    s = np.array([0.4, -0.3])
    plain = Planner(SCENARIOS["paper"](), AgentSettings.from_preset("paper"))._optimizer(
        snap, 0.0, 0.3
    )
    lcb = Planner(
        SCENARIOS["paper"](), AgentSettings.from_preset("paper", mode_pessimism=1.5)
    )._optimizer(snap, 0.0, 0.3)
    m, v = (float(x) for x in sparse_gp_function(snap.gating)(s))
    sign = snap.gating_sign
    p0 = float(plain.model.mode_probability(s, np.zeros((2, 2))))
    p1 = float(lcb.model.mode_probability(s, np.zeros((2, 2))))
    assert p0 == pytest.approx(norm.cdf(sign * m / np.sqrt(1 + v)), abs=1e-12)
    assert p1 == pytest.approx(norm.cdf((sign * m - 1.5 * np.sqrt(v)) / np.sqrt(1 + v)), abs=1e-12)
    assert p1 < p0 - 0.01  # the state is not pinned down: σ_h > 0 there


def test_calibrated_delta_moves_per_step_levels_only():
    from moderl_ocp.agent.risk import MAX_CALIBRATED_DELTA, calibrated_delta

    assert calibrated_delta("per_step", 0.3, np.log(0.5), False) == pytest.approx(0.15)
    assert calibrated_delta("joint", 0.1, np.log(2.0), False) == pytest.approx(0.2)
    assert calibrated_delta("per_step", 0.3, 5.0, False) == MAX_CALIBRATED_DELTA  # capped
    assert calibrated_delta("per_step", 0.3, -1.0, True) == 0.3  # exploiting: as set
    assert calibrated_delta("episode", 0.3, -1.0, False) == 0.3  # the budget carries it


def test_a_start_state_below_the_level_is_planned_with_the_recovery_level(caplog):
    """When the retrained model puts s0 itself below 1 − δ, the episode is planned at
    Pr(s0) − 10⁻³ (as the MPC recovers) instead of aborting the run."""
    import dataclasses

    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.testing.models import synthetic_snapshot

    snap = synthetic_snapshot()  # Pr(k*) is high near D0 around (2, −2.5), ½ far away
    far = dataclasses.replace(paper_scenario(), start=(-2.5, 2.0))
    planner = Planner(far, AgentSettings.from_preset("paper", strategy="greedy_constrained"))
    opt = planner._optimizer(snap, 0.0, 0.3)
    p0 = opt.start_probability(far.start)
    assert 0.0 < p0 < 0.7  # the plain solve would refuse this start
    with caplog.at_level("WARNING", logger="moderl_ocp.agent.planning"):
        plan = planner.plan(snap, beta=0.0, delta=0.3)
    assert "below the level" in caplog.text
    assert plan.result.mode_probs[1:].min() >= p0 - 1e-3 - 1e-6


def test_exploit_plans_from_both_starts_keep_the_better_one():
    """``exploit_starts="both"``: an exploit-phase plan that repeats no success is also
    solved from the §5.1 warm start, and the better local optimum is kept; from a poor last
    plan that is the fresh start's, with its objective and its source in the plan."""
    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.testing.models import synthetic_snapshot

    s = AgentSettings.from_preset("paper", exploit_starts="both", exploit_after="reached")
    from moderl_ocp.agent.decisions import plans_both_starts

    assert plans_both_starts(s, exploit=True, repeat=False)
    assert not plans_both_starts(s, exploit=True, repeat=True)  # a repeat keeps its plan
    assert not plans_both_starts(s, exploit=False, repeat=False)
    assert not plans_both_starts(AgentSettings.from_preset("paper"), exploit=True, repeat=False)
    with pytest.raises(ValueError, match="exploit_starts"):
        AgentSettings.from_preset("paper", exploit_starts="all")
    # without an exploit phase the exploit settings would do nothing: refused, named
    for field, value in (("exploit_starts", "both"), ("exploit_model", "success"),
                         ("exploit_delta", 0.1)):  # fmt: skip
        with pytest.raises(ValueError, match=rf"{field}=.*needs exploit_after"):
            AgentSettings.from_preset("paper", **{field: value})
    snap = synthetic_snapshot()
    planner = Planner(paper_scenario(), AgentSettings.from_preset("paper"))
    poor = np.random.default_rng(0).uniform(-3.0, 3.0, size=(15, 2))  # a poor last plan
    kw = {"beta": 10.0, "delta": 0.3}
    from_last = planner.plan(snap, warm_start=poor, **kw).result
    fresh = planner.plan(snap, **kw).result
    both = planner.plan(snap, warm_start=poor, both_starts=True, **kw).result
    assert from_last.success and fresh.success and both.success
    assert from_last.warm_start == "given" and both.warm_start == fresh.warm_start != "given"
    assert fresh.objective < from_last.objective - 10.0  # two different local optima
    assert both.objective == pytest.approx(fresh.objective, rel=1e-9)
    np.testing.assert_allclose(both.actions, fresh.actions, atol=1e-8)


def test_frontier_target_steers_exploring_plans_to_where_the_optimistic_route_leaves():
    """``explore_target="frontier"``: an exploring plan (β > 0) and its MPC steer to the
    first state of the optimistic route (greedy, level ``frontier_level``) below 1 − δ,
    computed here independently from a greedy_constrained plan at that level; an exploit
    plan (β = 0) steers to the task's target."""
    from moderl_ocp.agent import AgentSettings
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.testing.models import synthetic_snapshot

    snap, task = synthetic_snapshot(), paper_scenario()
    settings = AgentSettings.from_preset("paper", explore_target="frontier", progress=False)
    planner = Planner(task, settings)
    plan = planner.plan(snap, beta=10.0, delta=0.3)
    route = Planner(
        task, AgentSettings.from_preset("paper", strategy="greedy_constrained", progress=False)
    ).plan(snap, beta=0.0, delta=1 - settings.experimental.frontier_level)
    route = route.result
    assert route.success and plan.result.success and plan.target is not None
    below = np.nonzero(route.mode_probs[1:] < 0.7 - 1e-6)[0]
    assert len(below) > 0  # the route leaves the 0.7 region of this model
    np.testing.assert_allclose(plan.target, route.means[1 + below[0]], atol=1e-5)
    assert min(route.mode_probs) >= settings.experimental.frontier_level - 1e-6
    # the plan steers to it (its problem's target), and ends by it, not by the task's target
    np.testing.assert_allclose(planner._last[1].problem.target, plan.target)
    end = plan.result.means[-1]
    gap = float(np.linalg.norm(end - np.asarray(plan.target)))
    assert gap < 0.5 * float(np.linalg.norm(end - np.asarray(task.target)))
    mpc = planner.mpc_policy(snap, plan, beta=10.0, delta=0.3)
    np.testing.assert_allclose(mpc.problem.target, plan.target)
    assert planner.plan(snap, beta=0.0, delta=0.3).target is None  # exploiting: the target
    # an episode level (0.4) below the route's: the whole route is known, so the target
    assert planner.plan(snap, beta=10.0, delta=0.6).target is None
    with pytest.raises(ValueError, match=r"frontier_level=0.75 must lie below .* 0.7"):
        AgentSettings.from_preset("paper", explore_target="frontier", frontier_level=0.75)
    with pytest.raises(ValueError, match="explore_target"):
        AgentSettings.from_preset("paper", explore_target="edge")
