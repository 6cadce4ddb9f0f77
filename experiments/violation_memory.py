"""How well the retrained model remembers where an episode left the desired mode.

For every episode that left the desired mode and has a next episode, reads the model the
next episode was planned with (its snapshot, trained on the violating episode's data) and
prints Pr(α = k*) at the states the env recorded in another mode (the gating at the
state itself, Eq. 18b), and whether that next episode left the mode too.

    python experiments/violation_memory.py runs/final-safe/safe-d0.3/point_mass-s1 \\
        runs/var9-screen/safe-d0.3/point_mass-s1

Measured on the shipped point mass, agent seed 1 (docs/results/safety_suite.md): with the
gating variance 1, the model after the first violating episode still put its 5 turbulent
states at a median Pr = 0.27 (0.17–0.65), and each of the next 6 episodes left the mode
too (two only in the dwell); with the gating variance 9 its first violating episode's 8
turbulent states sat at a median 0.12 (0.03–0.33), and no later episode left it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from moderl_ocp.ocp.model import load_model
from moderl_ocp.runfiles import METRICS_FILE, episode_file, snapshot_dir


def memory_rows(run: Path) -> list[tuple[int, int, float, float, float, bool]]:
    """(episode, turbulent states, median, min, max Pr(k*) under the next episode's model,
    next episode violated) for every violating episode of ``run`` with a next snapshot."""
    metrics = [json.loads(line) for line in (run / METRICS_FILE).read_text().splitlines()]
    rows = []
    for m, nxt in zip(metrics, metrics[1:], strict=False):
        i = int(m["episode"])
        ep = episode_file(run, i)
        snap = snapshot_dir(run, i + 1)
        if not (m["violated"] and ep.exists() and snap.exists()):
            continue
        with np.load(ep) as d:
            states, modes = np.asarray(d["states"]), np.asarray(d["modes"])
        model = load_model(snap, mode_probability="paper")
        bad = states[modes != model.desired_mode]
        if len(bad) == 0:  # left the mode only in the dwell: no recorded state
            continue
        zero = np.zeros((model.state_dim, model.state_dim))
        p = np.array([float(model.mode_probability(s.reshape(-1, 1), zero)) for s in bad])
        rows.append((i, len(bad), float(np.median(p)), float(p.min()), float(p.max()),
                     bool(nxt["violated"])))  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run directories")
    for run in ap.parse_args().runs:
        print(f"{run}")
        print("  episode  turbulent states  Pr(k*) median [min, max]  next violated")
        for i, n, med, lo, hi, again in memory_rows(run):
            print(
                f"  {i:7d}  {n:16d}  {med:.2f} [{lo:.2f}, {hi:.2f}]{'':>14}{'yes' if again else 'no'}"
            )


if __name__ == "__main__":
    main()
