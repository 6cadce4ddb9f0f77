"""Your own system: from logged transitions (numpy arrays) to closed-loop MPC on your env.

    PYTHONPATH=. .venv/bin/python examples/own_system.py

Here "your env" is the shipped 4-state point mass (gym id moderl_ocp/PointMass-v0:
position and velocity, a hidden turbulent disc); any Gymnasium env with Box spaces
works the same way. Nothing below uses the env's true mode except the final report.
"""

import gymnasium as gym
import numpy as np

import moderl_ocp  # noqa: F401  (registers the environments)
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
from moderl_ocp.envs import POINT_MASS_ID, Task, Transitions
from moderl_ocp.export import snapshot
from moderl_ocp.ocp import MPC, ModelFunctions, MPCSettings, OCPProblem

env = gym.make(POINT_MASS_ID)

# 1. Your data: (N, Ds) states, (N, Du) actions, (N, Ds) next states. Here: short bursts
#    of random accelerations from states all over the plane, as logged experiments would be.
rng = np.random.default_rng(0)
S, A, S2 = [], [], []
for i in range(60):
    s0 = np.concatenate([rng.uniform(-2.5, 2.5, 2), rng.uniform(-0.5, 0.5, 2)])
    s, _ = env.reset(seed=i, options={"state": s0})
    for _ in range(5):
        a = rng.uniform(-1.0, 1.0, size=2)
        s2, _, term, trunc, _ = env.step(a)
        S.append(s), A.append(a), S2.append(s2)
        s = s2
        if term or trunc:
            break
data = Transitions(np.array(S), np.array(A), np.array(S2))  # no modes: you don't know them

# 2. Your task: what you want the system to do.
task = Task(
    name="reach", horizon=20, start=(0.0, -2.0, 0.0, 0.0), target=(0.0, 2.0, 0.0, 0.0),
    action_low=(-2.0, -2.0), action_high=(2.0, 2.0),
    domain_low=(-3.0,) * 4, domain_high=(3.0,) * 4,
    Q=(1.0, 1.0, 0.1, 0.1), R=(0.1, 0.1), H=(100.0, 100.0, 10.0, 10.0),
    state_names=("x", "y", "vx", "vy"),
)  # fmt: skip

# 3. Learn the two-mode dynamics model and export it (numpy, then CasADi).
model = MixtureOfSVGPExperts.from_transitions(
    data, num_experts=2, num_inducing_experts=30, num_inducing_gating=30, seed=0
)
train(model, data, TrainingSettings(max_epochs=500, progress_bar=False))
fns = ModelFunctions.from_snapshot(snapshot(model, scenario=task, data=data))

# 4. A mode-constrained problem (stay in the mode most of the data is in, with
#    Pr >= 0.7 at every step; no exploration bonus) and its MPC policy, shrinking the horizon to the episode end.
problem = OCPProblem.from_task(
    task, strategy="greedy_constrained", delta=0.3, state_margin=0.1, state_backoff=1.0
)
mpc = MPC(problem, fns, MPCSettings(horizon_mode="shrinking"))

# 5. Closed loop on your env.
obs, info = env.reset(seed=123)
mpc.reset()
modes = [info.get("mode")]
for _ in range(task.horizon):
    obs, _, term, trunc, info = env.step(mpc(obs))
    modes.append(info.get("mode"))
    if term or trunc:
        break
print(
    f"{len(data)} transitions -> {len(mpc.steps)} MPC steps, median solve "
    f"{np.median(mpc.solve_times) * 1e3:.0f} ms; final state {np.round(obs, 2)}, distance "
    f"to target {np.linalg.norm(obs - task.target):.2f}; true modes visited {sorted(set(modes))}"
)
