"""Why a retrained 4-state model can stop believing its own start is safe.

Trains a model on a run's D0 as its episode 0 did, then retrains it on all of the run's
data four ways and prints Pr(α = k* | s0) and the share of D0 it still assigns to the
desired mode: plain; with the gating's inducing refresh and a fresh (zeroed) Adam, as the
loop did before; the refresh with Adam's state kept, as the loop does now; and a fresh Adam
without the refresh.

    python experiments/start_collapse.py runs/suite-dev/safe-d0.3/gen0-s1

Measured on a generated point-mass task (generator seed 0 of the first generator version,
782 D0 transitions plus one 21-step episode): 0.9998 plain, 0.0003 refresh + fresh Adam,
0.9997 refresh with Adam kept, 0.0004 fresh Adam alone: the fresh Adam is the cause.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import moderl_ocp  # noqa: F401  (environment variables before TensorFlow)
from moderl_ocp.agent import rundir
from moderl_ocp.agent.retrain import new_model, start_probability, training_settings
from moderl_ocp.agent.settings import AgentSettings


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a run directory with d0.npz and a checkpoint")
    a = p.parse_args()
    from moderl_ocp.dynamics import refresh_gating_inducing, reset_optimizer_state, train

    settings = AgentSettings.from_dict(json.loads((a.run / "settings.json").read_text()))
    d0 = rundir.read_transitions(a.run / "d0.npz")
    data = rundir.read_transitions(a.run / "checkpoint" / "data.npz")
    start = np.array(json.loads((a.run / "scenario.json").read_text())["task"]["start"])
    print(f"{len(d0)} D0 transitions, {len(data)} in all; start {start}")
    for variant in ("plain", "refresh + fresh Adam", "refresh, Adam kept", "fresh Adam"):
        model = new_model(settings, d0)
        train(model, d0, training_settings(settings, 0))
        p0 = start_probability(model, start)
        if "refresh" in variant:
            visited = np.vstack([data.states, data.next_states])
            refresh_gating_inducing(model, visited, seed=settings.run.seed + 1)
        if "fresh" in variant:
            reset_optimizer_state(model)
        train(model, data, training_settings(settings, 1))
        resp = model.predict_responsibilities(d0.states, d0.actions, d0.next_states)
        share = float(np.mean(resp[:, model.desired_mode] > 0.5))
        print(f"{variant:22s}: Pr(start) {p0:.4f} after D0 -> {start_probability(model, start):.4f}"
              f" after all data; D0 assigned to the desired mode: {share:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
