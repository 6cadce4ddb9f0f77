"""The real-time iteration MPC (``MPCSettings.scheme="rti"``) against the IPOPT MPC.

* convex case: on a linear-Gaussian model with a half-plane mode boundary the mean
  dynamics are linear and the probit of the mode probability is linear in the mean, so one
  Gauss–Newton step of the condensed QP is the optimum: every RTI plan equals the IPOPT
  plan from the same state (the noise is tiny there, so that the zero-order covariances
  of the shifted plan equal the exact ones to ~1e-7);
* the promise: every executed RTI plan on ``models/paper_full``, rolled out again by the
  optimizer's own evaluator, meets its levels to 1e-3 or the step is marked;
* Monte Carlo: closed-loop episodes sampled from the exported model itself (next state
  from the moment-matched one-step prediction of the desired expert, the mode from the
  gating probability there): the fraction of steps that leave the mode is at most δ (with
  a binomial 3σ allowance);
* closed loop on the env: return and success on a few seeds equal the IPOPT MPC's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from moderl_ocp.envs import QuadcopterNavigation, paper_scenario
from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, SolverSettings, load_model
from moderl_ocp.ocp.rti import RTISettings
from moderl_ocp.testing.models import linear_gaussian_model

ROOT = Path(__file__).resolve().parents[1]
A = np.array([[1.0, 0.1], [0.0, 0.95]])
B = np.array([[0.2, 0.0], [0.05, 0.2]])
C = np.array([0.02, -0.1])


@pytest.fixture(scope="module")
def paper_full():
    return load_model(ROOT / "models" / "paper_full")


@pytest.mark.parametrize("qp_solver", ["daqp", "qpoases", "qrqp"])
def test_rti_plan_equals_ipopt_plan_on_convex_case(qp_solver):
    w, b = np.array([1.0, 0.0]), 1.5
    model = linear_gaussian_model(A=A, B=B, c=C, W=1e-8 * np.eye(2), boundary_normal=w,
                                  boundary_offset=b, gating_variance=0.5)  # fmt: skip
    prob = OCPProblem(start=(-1.0, -1.0), target=(2.0, 2.0), action_low=(-3, -3),
                      action_high=(3, 3), horizon=8, strategy="greedy_constrained",
                      delta=0.3)  # fmt: skip
    tight = SolverSettings(tol=1e-10, constr_viol_tol=1e-10)
    rti = MPC(prob, model, MPCSettings(scheme="rti", rti=RTISettings(qp_solver=qp_solver)), tight)
    ref = MPC(prob, model, MPCSettings(scheme="ipopt"), tight)
    rng = np.random.default_rng(0)
    s = np.array(prob.start)
    rti.reset(), ref.reset()
    active = 0
    for _ in range(6):
        a = rti(s)
        ref(s)
        p_rti, p_ref = rti.steps[-1].result, ref.steps[-1].result
        np.testing.assert_allclose(p_rti.actions, p_ref.actions, atol=2e-5)
        assert p_rti.max_violation <= 1e-6 and not rti.steps[-1].marked
        active += int(np.isclose(p_ref.mode_probs[1:], 0.7, atol=1e-5).any())
        s = A @ s + B @ a + C + 0.05 * rng.standard_normal(2)  # a disturbed linear plant
    assert active >= 3  # the constraint binds: the comparison is not of unconstrained plans
    steps = rti.steps[1:]
    assert all(st.result.stats["scheme"] == "rti" and st.result.iterations == 1 for st in steps)


def test_every_executed_rti_plan_meets_its_levels_or_is_marked(paper_full):
    sc = paper_scenario()
    prob = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=0.3)
    mpc = MPC(prob, paper_full, MPCSettings(scheme="rti"))
    env = QuadcopterNavigation(sc)
    checked = 0
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        mpc.reset()
        for _ in range(sc.horizon):
            obs, _, term, trunc, _ = env.step(mpc(obs))
            if term or trunc:
                break
        for st in mpc.steps:
            ev = mpc.optimizer(st.horizon).evaluate(st.result.actions, start=st.state)
            # the step's own level (lower than 1 − δ after a recovery from outside)
            gap = float(np.max(st.result.probability_level - ev["mode_probs"][1:]))
            assert gap <= 1e-3 or st.marked
            np.testing.assert_allclose(st.result.mode_probs, ev["mode_probs"], atol=1e-9)
            checked += 1
    assert checked >= 20
    assert sum(st.result.stats.get("scheme") == "rti" for st in mpc.steps) >= 10


def _sampled_episode(mpc, model, prob, rng, steps, plan):
    """One closed-loop episode on the model itself; returns the sampled modes (1 = left k*)."""
    s = np.array(prob.start)
    mpc.reset(plan=plan)
    left = []
    for _ in range(steps):
        a = mpc(s)
        mean, cov = (np.array(x) for x in model.step(s, np.zeros((2, 2)), a))
        s = rng.multivariate_normal(mean.reshape(-1), 0.5 * (cov + cov.T))
        p = float(model.mode_probability(s, np.zeros((2, 2))))
        left.append(int(rng.random() > p))
        if p < mpc._full_level():  # the plan cannot restart from outside the δ-region
            break
    return left


def test_monte_carlo_mode_violations_consistent_with_delta(paper_full):
    sc = paper_scenario()
    delta = 0.3
    prob = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=delta, horizon=10)
    mpc = MPC(prob, paper_full, MPCSettings(scheme="rti"))
    plan = mpc.optimizer(prob.horizon).solve().actions
    rng = np.random.default_rng(3)
    left = []
    for _ in range(12):
        left += _sampled_episode(mpc, paper_full, prob, rng, 10, plan)
    n, frac = len(left), float(np.mean(left))
    assert n >= 60
    assert frac <= delta + 3 * np.sqrt(delta * (1 - delta) / n)


def test_closed_loop_return_and_success_equal_ipopt_mpc(paper_full):
    sc = paper_scenario()
    prob = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=0.3)
    env = QuadcopterNavigation(sc)
    out = {}
    for scheme in ("ipopt", "rti"):
        mpc = MPC(prob, paper_full, MPCSettings(scheme=scheme))
        rets, ok = [], []
        for seed in (0, 1):
            obs, _ = env.reset(seed=seed)
            mpc.reset()
            total = 0.0
            for _ in range(sc.horizon):
                obs, r, term, trunc, _ = env.step(mpc(obs))
                total += float(r)
                if term or trunc:
                    break
            rets.append(total)
            ok.append(bool(np.linalg.norm(obs - np.array(sc.target)) <= 0.5))
        out[scheme] = (np.array(rets), ok)
    np.testing.assert_allclose(out["rti"][0], out["ipopt"][0], rtol=0.02)
    assert out["rti"][1] == out["ipopt"][1]


def test_rti_settings_reject_bad_input():
    with pytest.raises(ValueError, match="qp_solver"):
        RTISettings(qp_solver="nope")
    with pytest.raises(ValueError, match="damping"):
        RTISettings(damping=-1.0)
    with pytest.raises(ValueError, match="max_iterations"):
        RTISettings(max_iterations=0)
    with pytest.raises(ValueError, match="trust_region"):
        RTISettings(trust_region=2.0)
    with pytest.raises(ValueError, match="fallback"):
        RTISettings(fallback="retry")
    with pytest.raises(ValueError, match="scheme"):
        MPCSettings(scheme="sqp")
    with pytest.raises(TypeError, match="rti"):
        MPCSettings(rti={"qp_solver": "qrqp"})


def test_generated_c_controller_matches_python_rti(paper_full, tmp_path):
    import shutil
    import subprocess

    import casadi as ca

    from moderl_ocp.ocp.rti_export import pack_memory, write_mpc_c

    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    sc = paper_scenario()
    prob = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=0.3)
    src = write_mpc_c(paper_full, prob, tmp_path)
    lib = tmp_path / "librti_mpc.so"
    subprocess.run(["gcc", "-O0", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"],
                   check=True, capture_output=True)  # fmt: skip
    c_step = ca.external("rti_mpc", str(lib))
    assert np.loadtxt(tmp_path / "rti_mpc_memory0.txt").size > 0
    rti = RTISettings(qp_solver="qrqp", max_iterations=1, fallback="none")
    mpc = MPC(prob, paper_full, MPCSettings(scheme="rti", rti=rti, recovery=False))
    mpc.reset()
    s = np.array(prob.start)
    mpc(s)  # the IPOPT step both start from: the C memory is its linearisation
    fns = mpc._rti.functions(mpc.optimizer(prob.horizon))
    memory = pack_memory(mpc._rti._lin, None, prob, fns.n_rows)
    s = np.array(paper_full.step(s, np.zeros((2, 2)), mpc.steps[0].action)[0]).reshape(-1)
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(6):
        if mpc.optimizer(prob.horizon).start_probability(s) < prob.probability_level:
            break  # the C step has the fixed levels, no recovery
        a_py = mpc(s)
        a_c, memory, viol = (np.array(x).reshape(-1) for x in c_step(s, memory))
        np.testing.assert_allclose(a_c, a_py, atol=1e-6)
        assert float(viol[0]) <= mpc.steps[-1].result.max_violation + 1e-9
        mean = np.array(paper_full.step(s, np.zeros((2, 2)), a_py)[0]).reshape(-1)
        s = mean + 0.01 * rng.standard_normal(2)
        compared += 1
    assert compared >= 3


def test_a_plan_that_fails_the_check_is_resolved_by_ipopt(paper_full):
    """With check_tol = 0, RTI plans on the paper model's curved boundary (linearisation
    error ~1e-6 where the level is active) fail the check: those steps are IPOPT solves from
    the shifted plan, which meet the levels to IPOPT's 1e-6."""
    sc = paper_scenario()
    prob = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=0.3)
    strict = RTISettings(check_tol=0.0, max_iterations=1, halve=False)
    mpc = MPC(prob, paper_full, MPCSettings(rti=strict))
    env = QuadcopterNavigation(sc)
    obs, _ = env.reset(seed=0)
    mpc.reset()
    for _ in range(sc.horizon):
        obs, _, term, trunc, _ = env.step(mpc(obs))
        if term or trunc:
            break
    fell = [st for st in mpc.steps if st.result.stats.get("fallback") == "ipopt"]
    passed = [st for st in mpc.steps[1:] if st.result.stats.get("check_passed")]
    assert len(fell) >= 1 and len(passed) >= 1
    for st in fell:
        assert st.result.stats["check_passed"] is False
        assert st.result.stats["rti_violation"] > 0
        assert st.result.success and st.result.max_violation <= 1e-6
        assert st.marked == (st.result.max_violation > 0.0)  # marked against check_tol = 0
    assert all(st.result.max_violation == 0.0 for st in passed)
