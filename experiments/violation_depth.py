"""How deep the executed trajectories of a sweep went into the undesired mode's region.

For every executed state whose true mode was not k*, its distance to the region's edge
(the polygon of the scenario), and where it was::

    .venv/bin/python experiments/violation_depth.py runs/q2-mpc [runs/q2-open ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from moderl_ocp.agent.settings import flat_values
from moderl_ocp.envs import get_scenario


def edge_distance(point: np.ndarray, vertices: np.ndarray) -> float:
    """Distance from ``point`` to the closed polygon's boundary."""
    a, b = vertices, np.roll(vertices, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(point - (a + t[:, None] * ab), axis=1)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", nargs="+", type=Path)
    args = parser.parse_args(argv)
    out = sys.stdout
    out.write(f"{'sweep':<28} {'states':>6} {'median':>7} {'<= 0.1':>7} {'p90':>6} {'max':>6}"
              f" {'x < 0.6':>8}\n")  # fmt: skip
    for sweep in args.sweeps:
        depths, xs = [], []
        for run in sorted(p.parent for p in sweep.glob("*/settings.json")):
            scenario = get_scenario(
                flat_values(json.loads((run / "settings.json").read_text()))["scenario"]
            )
            k_star = scenario.desired_mode
            for path in sorted((run / "episodes").glob("ep_*.npz")):
                with np.load(path) as ep:
                    for state, mode in zip(ep["states"], ep["modes"], strict=True):
                        if mode == k_star:
                            continue
                        region = next(r for r in scenario.regions if r.mode == mode)
                        depths.append(edge_distance(state, np.asarray(region.vertices)))
                        xs.append(state[0])
        if not depths:
            out.write(f"{str(sweep):<28} {0:>6}\n")
            continue
        d = np.array(depths)
        out.write(
            f"{str(sweep):<28} {d.size:>6} {np.median(d):>7.3f} {np.mean(d <= 0.1):>7.0%} "
            f"{np.percentile(d, 90):>6.2f} {d.max():>6.2f} {np.mean(np.array(xs) < 0.6):>8.0%}\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
