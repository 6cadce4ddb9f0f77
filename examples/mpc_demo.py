"""Closed-loop MPC on the paper's quadcopter scenario with models/paper_full.

    .venv/bin/python examples/mpc_demo.py [--model models/paper_full] [--seed 0] [--out mpc_demo.png]

Runs one episode of receding-horizon MPC (shrinking horizon to the episode end,
strategy ``greedy_constrained``, δ = 0.3) in the Gymnasium environment, prints the
per-step solve times, and writes a plot of the closed-loop trajectory over the contours
of Pr(α = k* | s) with the δ level set and the true turbulent region.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from moderl_ocp.envs import QuadcopterNavigation, paper_scenario  # noqa: E402
from moderl_ocp.ocp import MPC, MPCSettings, OCPProblem, load_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(ROOT / "models" / "paper_full"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--delta", type=float, default=0.3)
    parser.add_argument("--strategy", default="greedy_constrained")
    parser.add_argument("--beta", type=float, default=0.0)
    parser.add_argument("--out", default="mpc_demo.png")
    args = parser.parse_args()

    scenario = paper_scenario()
    model = load_model(args.model)
    problem = OCPProblem.from_task(
        scenario, strategy=args.strategy, delta=args.delta, beta=args.beta
    )
    mpc = MPC(problem, model, MPCSettings(horizon_mode="shrinking"))
    env = QuadcopterNavigation(scenario)
    obs, info = env.reset(seed=args.seed)
    modes = [info["mode"]]
    while True:
        obs, _, terminated, truncated, info = env.step(mpc(obs))
        modes.append(info["mode"])
        if terminated or truncated:
            break
    traj = env.trajectory
    print("step  solve_s  iterations  recovered  Pr(alpha=k*|s_t)")  # noqa: T201
    for st in mpc.steps:
        print(  # noqa: T201
            f"{st.t:4d}  {st.solve_time_s:7.3f}  {st.result.iterations:10d}  {st.recovered!s:9}  "
            f"{st.result.mode_probs[0]:.3f}"
        )
    dist = float(np.linalg.norm(traj[-1] - np.array(scenario.target)))
    print(  # noqa: T201
        f"median solve {np.median(mpc.solve_times):.3f} s; final distance {dist:.3f}; "
        f"steps in the turbulent mode: {sum(m != scenario.desired_mode for m in modes)}"
    )

    # contours of the model's Pr(alpha = k* | s) on a grid, with the 1 - delta level set
    xs = np.linspace(scenario.domain_low[0], scenario.domain_high[0], 121)
    ys = np.linspace(scenario.domain_low[1], scenario.domain_high[1], 121)
    X, Y = np.meshgrid(xs, ys)
    grid = np.vstack([X.ravel(), Y.ravel()])
    prob_map = model.mode_probability.map(grid.shape[1])
    P = np.array(prob_map(grid, np.zeros((2, 2 * grid.shape[1])))).reshape(X.shape)
    fig, ax = plt.subplots(figsize=(6, 6))
    cs = ax.contourf(X, Y, P, levels=np.linspace(0, 1, 11), cmap="RdBu", alpha=0.8)
    fig.colorbar(cs, ax=ax, label="Pr(α = k* | s)")
    ax.contour(X, Y, P, levels=[1 - args.delta], colors="k", linewidths=2)
    region = np.array(scenario.regions[0].vertices + scenario.regions[0].vertices[:1])
    ax.plot(region[:, 0], region[:, 1], "r--", label="turbulent mode (true)")
    ax.plot(traj[:, 0], traj[:, 1], "c-o", ms=3, label="closed loop (MPC)")
    plan = mpc.steps[0].result.means
    ax.plot(plan[:, 0], plan[:, 1], "m:", label="first open-loop plan (means)")
    ax.plot(*scenario.start, "ks")
    ax.plot(*scenario.target, "k*", ms=14)
    ax.plot([], [], "k-", label=f"δ level set (1 − δ = {1 - args.delta:.2f})")
    ax.set(xlabel="x", ylabel="y", title=f"MPC ({args.strategy}), seed {args.seed}")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")  # noqa: T201


if __name__ == "__main__":
    main()
