"""Overlay the Fig. 5/8 curves (mean, 95 % interval over seeds) of several sweeps or runs.

    .venv/bin/python experiments/compare_runs.py "open loop=runs/q2-open" "MPC=runs/q2-mpc" \
        --out runs/compare
Each LABEL=DIR is a sweep directory (all run directories below it are one group) or a
single run directory.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from moderl_ocp.agent.loop import read_metrics
from moderl_ocp.agent.sweep import summarise, wilson_interval
from moderl_ocp.plotting import plot_training_curves, save_figure


def _runs(directory: Path) -> list[list[dict]]:
    if (directory / "metrics.jsonl").exists():
        return [read_metrics(directory)]
    return [read_metrics(d) for d in sorted(directory.iterdir()) if (d / "metrics.jsonl").exists()]


def _fmt(value) -> str:
    return "–" if value is None else str(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="+", metavar="LABEL=DIR")
    parser.add_argument("--out", default="runs/compare")
    parser.add_argument(
        "--within", type=int, default=20, help="count seeds whose first success is earlier"
    )
    args = parser.parse_args()
    groups = {}
    for item in args.groups:
        label, sep, path = item.rpartition("=")  # labels may contain "="
        if not sep or not Path(path).is_dir():
            parser.error(f"expected LABEL=DIR with an existing directory; got {item!r}")
        groups[label] = _runs(Path(path))
    out = Path(args.out)
    fig_r, fig_v = plot_training_curves(groups)
    save_figure(fig_r, out / "fig5_returns")
    save_figure(fig_v, out / "fig8_violations")
    print(
        "| group | seeds with a success (within "
        f"{args.within}) | first success per seed | solved (3 in a row) by | violating "
        "episodes [Wilson 95 %] | violations after the first success (episodes after) | "
        "median wall time per episode |"
    )  # noqa: T201
    print("|---|---|---|---|---|---|---|")  # noqa: T201
    for label, runs in groups.items():
        sums = [summarise(r) for r in runs]
        firsts = [s["first_success"] for s in sums]
        within = sum(f is not None and f < args.within for f in firsts)
        succeeded = sum(f is not None for f in firsts)
        viol = sum(s["violating_episodes"] for s in sums)
        total = sum(s["episodes"] for s in sums)
        lo, hi = wilson_interval(viol, total)
        after = [
            s["violations_after_first_success"] for s in sums if s["first_success"] is not None
        ]
        after_n = [
            s["episodes_after_first_success"] for s in sums if s["first_success"] is not None
        ]
        solved = [s["solved_by"] for s in sums if s["solved_by"] is not None]
        wall = np.median([m["train_time_s"] + m["solve_time_s"] for r in runs for m in r])
        print(  # noqa: T201
            f"| {label} | {succeeded}/{len(runs)} ({within}) | {', '.join(_fmt(f) for f in firsts)} "
            f"| {', '.join(map(str, solved)) or '–'} | {viol}/{total} = {viol / max(total, 1):.2f} "
            f"[{lo:.2f}, {hi:.2f}] | {sum(after)} ({sum(after_n)}) | {wall:.1f} s |"
        )
    print("figures:", out / "fig5_returns.png", out / "fig8_violations.png")  # noqa: T201


if __name__ == "__main__":
    main()
