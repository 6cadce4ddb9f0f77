"""The core install (casadi, numpy, scipy, gymnasium): plan, run MPC and read an export of
models/paper_d0 without TensorFlow, GPflow, Ray or matplotlib.

``.ci/run`` runs these tests (``-m "core or core_only"``) in a fresh virtual environment that
has only the core (``pip install .`` plus pytest), on Python 3.11 and 3.12; ``make test`` runs
the ``core`` ones with everything installed, where the work still imports none of the extras.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "paper_d0"
#: the top-level modules of the optional extras (moderl_ocp.extras.EXTRAS, written out here
#: so that a change there is a change the test sees)
OPTIONAL = ("tensorflow", "tf_keras", "tensorflow_probability", "gpflow", "ray", "matplotlib")

# what a user of the core does, in a fresh interpreter: prints the numbers and what it imported
SCRIPT = r"""
import json, sys
import numpy as np
from moderl_ocp.envs import QuadcopterNavigation, paper_scenario
from moderl_ocp.export import load_functions, load_snapshot
from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, TrajectoryOptimizer, load_model

model_dir, steps = sys.argv[1], int(sys.argv[2])
sc = paper_scenario()
model = load_model(model_dir)
problem = OCPProblem.from_task(sc, strategy="greedy_constrained", delta=0.3)
plan = TrajectoryOptimizer(model, problem).solve()
mpc = MPC(problem, model, MPCSettings(horizon_mode="shrinking"))
env = QuadcopterNavigation(sc)
obs, info = env.reset(seed=0)
mpc_steps = []
for _ in range(steps):
    state = obs.copy()
    action = mpc(obs)
    obs, _, terminated, truncated, info = env.step(action)
    r = mpc.steps[-1].result
    mpc_steps.append({"state": state.tolist(), "action": np.asarray(action).tolist(),
                      "plan_start": r.means[0].tolist(), "success": bool(r.success),
                      "min_mode_prob": float(np.min(r.mode_probs)), "level": r.probability_level,
                      "marked": bool(mpc.steps[-1].marked), "scheme": mpc.settings.scheme,
                      "check_tol": mpc.settings.rti.check_tol})
    if terminated or truncated:
        break
snap = load_snapshot(model_dir)
fns = load_functions(model_dir)
points = np.random.default_rng(0).uniform(sc.domain_low, sc.domain_high, size=(20, 2))
probs = [float(fns["mode_probability_paper"](p, np.zeros((2, 2)))) for p in points]
print(json.dumps({
    "plan": {"actions": plan.actions.tolist(), "means": plan.means.tolist(),
             "covariances": plan.covariances.tolist(), "mode_probs": plan.mode_probs.tolist(),
             "success": bool(plan.success), "level": plan.probability_level},
    "mpc": mpc_steps, "points": points.tolist(), "casadi_probs": probs,
    "export": {"state_dim": snap.state_dim, "num_experts": snap.num_experts,
               "functions": sorted(fns)},
    "start": list(sc.start), "action_low": list(sc.action_low),
    "action_high": list(sc.action_high),
    "modules": sorted({m.split(".")[0] for m in sys.modules}),
    "package": __import__("moderl_ocp").__file__,
}))
"""


@pytest.fixture(scope="module")
def core_run(tmp_path_factory) -> dict:
    """The script's output (a fresh interpreter: nothing imported by other tests; run away
    from the work tree, so that an installed package is the one imported)."""
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(MODEL), "3"],
        check=True, capture_output=True, text=True, timeout=300,
        cwd=tmp_path_factory.mktemp("core"),
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.core
def test_planning_mpc_and_export_import_no_optional_module(core_run):
    imported = [m for m in OPTIONAL if m in core_run["modules"]]
    assert imported == [], f"the core work imported {imported}"
    assert {"casadi", "numpy", "moderl_ocp"} <= set(core_run["modules"])  # the list is real
    import moderl_ocp

    assert core_run["package"] == moderl_ocp.__file__  # the same install as the tests


@pytest.mark.core
def test_plan_on_paper_d0_matches_the_numpy_reference(core_run):
    """The plan's means and covariances are the numpy moment-matching cascade of its own
    actions (export.numeric, an implementation independent of CasADi), and its mode
    probabilities keep the chance constraint under the numpy probit of the gating GP."""
    from moderl_ocp.export import load_snapshot, numeric

    plan = core_run["plan"]
    assert plan["success"]
    snap = load_snapshot(MODEL)
    means, covs = numeric.rollout(snap, core_run["start"], np.array(plan["actions"]))
    np.testing.assert_allclose(plan["means"], means, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(plan["covariances"], covs, rtol=1e-7, atol=1e-10)
    ref = [numeric.mode_probability(snap, m) for m in means]  # Pr(α_t = k*), t = 0..T
    np.testing.assert_allclose(plan["mode_probs"], ref, rtol=1e-7, atol=1e-9)
    assert min(ref[1:]) >= plan["level"] - 1e-6 and plan["level"] == pytest.approx(0.7)
    lo, hi = np.array(core_run["action_low"]), np.array(core_run["action_high"])
    assert np.all(np.array(plan["actions"]) >= lo - 1e-9)
    assert np.all(np.array(plan["actions"]) <= hi + 1e-9)


@pytest.mark.core
def test_mpc_steps_plan_from_the_measured_state_within_the_constraint(core_run):
    steps = core_run["mpc"]
    assert len(steps) == 3
    lo, hi = np.array(core_run["action_low"]), np.array(core_run["action_high"])
    for st in steps:
        assert st["success"]
        np.testing.assert_allclose(st["plan_start"], st["state"], atol=1e-12)
        # the default real-time scheme checks its plans to check_tol (1e-3) and marks a
        # step that misses; IPOPT's plans meet the level to its tolerance
        tol = st["check_tol"] if st["scheme"] == "rti" else 1e-6
        assert not st["marked"] and st["min_mode_prob"] >= st["level"] - tol
        assert np.all(np.array(st["action"]) >= lo - 1e-9)
        assert np.all(np.array(st["action"]) <= hi + 1e-9)
    # the closed loop moves: each step measures a new state
    assert not np.allclose(steps[0]["state"], steps[1]["state"])


@pytest.mark.core
def test_exported_casadi_files_match_the_numpy_probability(core_run):
    from moderl_ocp.export import load_snapshot, numeric

    snap = load_snapshot(MODEL)
    assert core_run["export"] == {
        "state_dim": 2,
        "num_experts": 2,
        "functions": core_run["export"]["functions"],
    }
    assert "mode_probability_paper" in core_run["export"]["functions"]
    ref = [numeric.mode_probability(snap, p) for p in core_run["points"]]
    np.testing.assert_allclose(core_run["casadi_probs"], ref, rtol=1e-9, atol=1e-12)
    assert max(ref) - min(ref) > 0.4  # the points see the data and beyond: the check has teeth


@pytest.mark.core_only
def test_the_core_install_has_no_optional_package():
    """In the core-only venv of .ci/run: the extras are not installed at all."""
    installed = [m for m in OPTIONAL if importlib.util.find_spec(m) is not None]
    assert installed == [], f"the core install brought {installed}"


@pytest.mark.core_only
def test_commands_of_a_missing_extra_say_how_to_install_it(capsys):
    """With the core alone, `moderl-ocp run` names the extras and the pip command."""
    from moderl_ocp.cli import main

    assert main(["run", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "moderl-ocp run: error: this command needs the 'learn' and 'plot' extras "
        "(tensorflow, matplotlib are not installed): pip install 'moderl_ocp[learn,plot]'"
    )
