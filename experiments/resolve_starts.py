"""Re-solve saved episodes of a run from the last plan and from the §5.1 warm start.

For each episode given, the planner is rebuilt from that episode's model snapshot and
levels (β, δ, mode margin from ``metrics.jsonl``) and solved twice: warm-started by the
previous episode's plan, and from the §5.1 fake-target warm start. It prints each plan's
final distance to the target, objective and smallest mode probability: what
``exploit_starts=both`` chooses between::

    .venv/bin/python experiments/resolve_starts.py \\
        runs/s9-tip-exploit-margin-repeat-learned_after_reached/moderl-d0.3-s3-mpc 16 17 21 25
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from moderl_ocp.agent import AgentSettings
from moderl_ocp.agent.decisions import probe_count
from moderl_ocp.agent.planning import Planner
from moderl_ocp.agent.system import build_system
from moderl_ocp.runfiles import read_snapshot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="one seed's run directory")
    ap.add_argument("episodes", type=int, nargs="+", help="episodes to re-solve (≥ 1)")
    a = ap.parse_args()
    settings = AgentSettings.from_dict(json.loads((a.run / "settings.json").read_text()))
    task = build_system(settings.run.scenario, probe_count(settings), None, None, None).task
    metrics = [json.loads(x) for x in (a.run / "metrics.jsonl").read_text().splitlines() if x]
    planner, target = Planner(task, settings), np.asarray(task.target)
    out = sys.stdout
    out.write("| episode | start | final distance | objective | min Pr(k*) | status |\n")
    out.write("|---|---|---|---|---|---|\n")
    for ep in a.episodes:
        if not 1 <= ep < len(metrics):
            raise SystemExit(f"episode {ep} is not in 1..{len(metrics) - 1} of {a.run}")
        m = metrics[ep]
        snap = read_snapshot(a.run / "snapshots" / f"ep_{ep:03d}")
        last = np.load(a.run / "episodes" / f"ep_{ep - 1:03d}.npz")["actions"]
        kw = {"beta": m["beta"], "delta": m["delta"], "margin": m["mode_margin"]}
        for name, guess in (("last plan", last), ("§5.1 warm start", None)):
            p = planner.plan(snap, warm_start=guess, **kw).result
            dist = float(np.linalg.norm(p.means[-1] - target))
            out.write(f"| {ep} | {name} | {dist:.2f} | {p.objective:.1f} | "
                      f"{float(p.mode_probs.min()):.3f} | {p.status} |\n")  # fmt: skip


if __name__ == "__main__":
    main()
