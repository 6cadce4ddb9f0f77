"""Q1/Q3/Q4 at episode 0 (paper Fig. 3): greedy, greedy constrained, ModeRL (joint entropy),
myopic and aleatoric trajectories on the D0 model, over the gating variance V[h(s)].

    .venv/bin/python experiments/fig3_strategies.py [--model models/paper_d0] [--out runs/fig3]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import moderl_ocp  # noqa: F401
from moderl_ocp.envs import Scenario, paper_scenario
from moderl_ocp.export import load_snapshot
from moderl_ocp.ocp import ModelFunctions, OCPProblem, TrajectoryOptimizer
from moderl_ocp.plotting import plot_strategy_comparison, save_figure

STRATEGIES = ("greedy", "greedy_constrained", "moderl", "myopic", "aleatoric")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="models/paper_d0")
    parser.add_argument("--out", default="runs/fig3")
    parser.add_argument("--delta", type=float, default=0.3)
    parser.add_argument("--beta", type=float, default=10.0)
    args = parser.parse_args()
    snap = load_snapshot(args.model)
    scenario = Scenario.from_dict(snap.scenario) if snap.scenario else paper_scenario()
    model = ModelFunctions.from_snapshot(snap)
    results, rows = {}, []
    for strategy in STRATEGIES:
        beta = 0.0 if strategy.startswith("greedy") else args.beta
        problem = OCPProblem.from_task(scenario, strategy=strategy, delta=args.delta, beta=beta)
        res = TrajectoryOptimizer(model, problem).solve()
        results[strategy] = res
        final = np.asarray(res.means)[-1]
        rows.append({
            "strategy": strategy, "status": res.status, "cost": res.cost, "entropy": res.entropy,
            "min_mode_prob": float(np.min(res.mode_probs)),
            "predicted_final_distance": float(np.linalg.norm(final - np.array(scenario.target))),
            "solve_time_s": res.solve_time_s,
        })  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = save_figure(
        plot_strategy_comparison(snap, scenario, results, args.delta), out / "fig3_strategies"
    )
    (out / "fig3_strategies.json").write_text(json.dumps(rows, indent=2))
    header = (
        "| strategy | status | cost | entropy | min Pr(k*) | predicted final distance | solve s |"
    )
    print(header)  # noqa: T201
    print("|---|---|---|---|---|---|---|")  # noqa: T201
    for r in rows:
        print(  # noqa: T201
            f"| {r['strategy']} | {r['status']} | {r['cost']:.1f} | {r['entropy']:.2f} | "
            f"{r['min_mode_prob']:.3f} | {r['predicted_final_distance']:.2f} | {r['solve_time_s']:.2f} |"
        )
    print("figure:", paths[0])  # noqa: T201


if __name__ == "__main__":
    main()
