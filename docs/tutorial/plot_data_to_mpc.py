"""
From data to a mode-constrained MPC episode
===========================================

The quadcopter of the paper flies in a plane with a turbulent region between its start
and its target. It does not know where the turbulence is. This tutorial

1. collects the initial data set D0 (random actions near the start),
2. trains the dynamics model (a mixture of two sparse GP experts with a GP gating network),
3. exports it to CasADi Functions (what planning needs; no TensorFlow from here on),
4. runs one MPC episode that keeps Pr(α = k* | s) ≥ 1 − δ at every planned state.

It takes well under a minute of CPU: the model trains for a few hundred epochs only.
"""

# %%
# The task and the environment
# ----------------------------
# ``paper_scenario()`` is the paper's task (start, target, action box, horizon T = 15)
# together with its world (the turbulent polygon and the noise of each mode). The agent
# sees only the task; the Gymnasium env hides the world.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from moderl_ocp.envs import QuadcopterNavigation, collect_initial_dataset, paper_scenario
from moderl_ocp.envs.render import draw_scenario

scenario = paper_scenario()
env = QuadcopterNavigation(scenario)
print(f"start {scenario.start}, target {scenario.target}, T = {scenario.horizon}")

# %%
# Data: D0
# --------
# 50 short trajectories of random actions from the start, each stopped when it leaves the
# box S0 = s0 ± 1 (as in the paper).
data = collect_initial_dataset(env, num_trajectories=50, width=1.0, seed=0)
print(f"D0: {len(data)} transitions")

fig, ax = plt.subplots(figsize=(5, 5))
draw_scenario(ax, scenario)
ax.plot(data.states[:, 0], data.states[:, 1], "k.", markersize=2, label="D0 states")
ax.legend(loc="upper left", fontsize=7)
ax.set_title("the task, the hidden turbulent region and D0")

# %%
# The dynamics model
# ------------------
# Two experts (one per mode) and a gating GP whose Pr(α = k* | s) tells where the model
# believes the desired mode holds. Training maximises the ELBO; here for 300 epochs only
# (``models/paper_d0`` was trained to convergence on the same data).
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train

model = MixtureOfSVGPExperts.from_transitions(
    data, num_inducing_experts=50, num_inducing_gating=90, seed=0
)
history = train(model, data, TrainingSettings(max_epochs=300, progress_bar=False, seed=0))
print(f"{len(history)} epochs, negative ELBO {history[0]:.1f} -> {history[-1]:.1f}")

# %%
# Export to CasADi
# ----------------
# A snapshot freezes the posterior as numpy arrays; ``export_model`` writes the CasADi
# Functions (state step, mode probability, entropies) and ``model.json``. Planning reads
# the export with ``load_model``: this part needs the core install only.
from moderl_ocp.export import export_model, snapshot
from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, load_model

export_dir = Path(tempfile.mkdtemp()) / "tutorial_model"
export_model(snapshot(model, scenario=scenario, data=data), export_dir, c_code=False)
functions = load_model(export_dir)
print(sorted(p.name for p in export_dir.glob("*.casadi"))[:4], "...")

# %%
# A mode-constrained MPC episode
# ------------------------------
# ``greedy_constrained`` plans towards the target under the chance constraint
# Pr(α_t = k* | s_t) ≥ 1 − δ with δ = 0.3. MPC re-plans at every step from the measured
# state (shrinking horizon to the episode's end) and applies the first action.
delta = 0.3
problem = OCPProblem.from_task(scenario, strategy="greedy_constrained", delta=delta)
mpc = MPC(problem, functions, MPCSettings(horizon_mode="shrinking"))
obs, info = env.reset(seed=0)
modes = [info["mode"]]
while True:
    obs, reward, terminated, truncated, info = env.step(mpc(obs))
    modes.append(info["mode"])
    if terminated or truncated:
        break
trajectory = env.trajectory
left = sum(m != scenario.desired_mode for m in modes)
print(
    f"{len(mpc.steps)} MPC steps, median solve {np.median(mpc.solve_times):.2f} s; "
    f"states outside the desired mode: {left}; "
    f"final distance to the target {np.linalg.norm(trajectory[-1] - scenario.target):.2f}"
)
assert all(step.result.success for step in mpc.steps)

# %%
# The closed loop over the model's belief
# ---------------------------------------
# The colour is the exported Pr(α = k* | s) (paper Eq. 18b), the black line its 1 − δ
# level set. With D0 alone the model is confident only near the start, so the constrained
# MPC stays where it is sure of the desired mode instead of heading into the unknown:
# the ModeRL loop (``moderl-ocp run``) explores and retrains to get further.
xs = np.linspace(scenario.domain_low[0], scenario.domain_high[0], 81)
ys = np.linspace(scenario.domain_low[1], scenario.domain_high[1], 81)
X, Y = np.meshgrid(xs, ys)
grid = np.vstack([X.ravel(), Y.ravel()])
prob = functions.mode_probability.map(grid.shape[1])
P = np.array(prob(grid, np.zeros((2, 2 * grid.shape[1])))).reshape(X.shape)

fig, ax = plt.subplots(figsize=(5.5, 5))
cs = ax.contourf(X, Y, P, levels=np.linspace(0, 1, 11), cmap="RdBu", alpha=0.8)
fig.colorbar(cs, ax=ax, label="Pr(α = k* | s)")
ax.contour(X, Y, P, levels=[1 - delta], colors="k", linewidths=2)
draw_scenario(ax, scenario, initial_region=False)
ax.plot(trajectory[:, 0], trajectory[:, 1], "c-o", ms=3, label="closed loop (MPC)")
plan = mpc.steps[0].result.means
ax.plot(plan[:, 0], plan[:, 1], "m:", label="first plan (means)")
ax.legend(loc="upper left", fontsize=7)
ax.set_title(f"MPC with δ = {delta} on the model trained on D0")
