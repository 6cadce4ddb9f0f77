"""How far each violation lies from where the run had already left the desired mode.

For every episode of a run that left the desired mode (not a held one), the distance from
its states in another mode (the env's record, ``episodes/ep_XXX.npz``) to the nearest such
state of an earlier episode that the agent itself judged violating (``inferred_violation``):
a small distance is a repeat of a spot the run had seen, which ``plan.violation_marks`` is
for. Also says which violations came after the run's first success, and which of those in
the very next episode after a success found while exploring (the first exploit plan). Prints
one line per violating episode and a summary over the run directories given::

    python experiments/repeat_violations.py runs/final-safe5/safe-d0.3/gen5005-s1

Measured on the fresh 5000 block (safe, seeds 1 and 2, docs/results/safety_suite.md): of
its 64 violating episodes, 3 left the mode in the dwell only, 16 were a run's first, 29
lay within 0.5 of an earlier one (15 within 0.3) and 16 farther.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from moderl_ocp.runfiles import METRICS_FILE, episode_file


def repeat_distances(run: Path) -> list[tuple[int, str, float]]:
    """(episode, when, distance) for every violating episode of ``run``: ``when`` is
    ``exploring``, ``right after`` (the episode after a first success found while
    exploring) or ``after`` (a later one after the first success); the distance is NaN when
    its violation was in the dwell only (no recorded state), inf when no earlier inferred
    episode recorded a state in another mode."""
    metrics = [json.loads(line) for line in (run / METRICS_FILE).read_text().splitlines()]
    first = next((int(m["episode"]) for m in metrics if m["success"]), None)
    explored = first is not None and not metrics[first].get("exploit")
    seen: list[np.ndarray] = []
    rows = []
    for m in metrics:
        i, ep = int(m["episode"]), episode_file(run, int(m["episode"]))
        if m.get("held") or not ep.exists():
            continue
        with np.load(ep) as d:
            states, modes = np.asarray(d["states"]), np.asarray(d["modes"])
        bad = states[modes != modes[0]]  # s_0 is in the desired mode (D0 was collected there)
        if m["violated"]:
            if len(bad) == 0:
                dist = float("nan")
            elif not seen:
                dist = float("inf")
            else:
                earlier = np.vstack(seen)
                dist = float(min(np.linalg.norm(earlier - b, axis=1).min() for b in bad))
            when = "exploring" if first is None or i < first else "after"
            when = "right after" if explored and i == first + 1 else when
            rows.append((i, when, dist))
        if len(bad) and m.get("inferred_violation"):
            seen.append(bad)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run directories")
    total = {"dwell only": 0, "first": 0, "< 0.3": 0, "0.3-0.5": 0, ">= 0.5": 0}
    after = {"right after": 0, "after": 0}
    for run in ap.parse_args().runs:
        print(run)
        for i, when, dist in repeat_distances(run):
            print(f"  episode {i:3d} ({when}): nearest earlier {dist:.2f}")
            after[when] = after.get(when, 0) + 1
            key = ("dwell only" if np.isnan(dist) else "first" if np.isinf(dist)
                   else "< 0.3" if dist < 0.3 else "0.3-0.5" if dist < 0.5 else ">= 0.5")  # fmt: skip
            total[key] += 1
    print("violating episodes: " + ", ".join(f"{k}: {v}" for k, v in total.items()))
    print(
        f"after the first success: {after['right after'] + after['after']}, of them "
        f"{after['right after']} in the episode right after a success found while exploring"
    )


if __name__ == "__main__":
    main()
