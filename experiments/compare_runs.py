"""Overlay the Fig. 5/8 curves (mean, 95 % interval over seeds) of several sweeps or runs.

    .venv/bin/python experiments/compare_runs.py "open loop=runs/q2-open" "MPC=runs/q2-mpc" \
        --out runs/compare
Each LABEL=DIR is a sweep directory (all run directories below it are one group) or a
single run directory.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from moderl_ocp.agent.loop import read_metrics
from moderl_ocp.agent.sweep import summarise
from moderl_ocp.plotting import plot_training_curves, save_figure


def _runs(directory: Path) -> list[list[dict]]:
    if (directory / "metrics.jsonl").exists():
        return [read_metrics(directory)]
    return [read_metrics(d) for d in sorted(directory.iterdir()) if (d / "metrics.jsonl").exists()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="+", metavar="LABEL=DIR")
    parser.add_argument("--out", default="runs/compare")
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
        "| group | seeds | reached target (≤ 0.25) | first reached (median) | violating episodes |"
    )  # noqa: T201
    print("|---|---|---|---|---|")  # noqa: T201
    for label, runs in groups.items():
        sums = [summarise(r) for r in runs]
        firsts = sorted(s["first_reached"] for s in sums if s["first_reached"] is not None)
        med = firsts[len(firsts) // 2] if firsts else "–"
        viol = sum(s["violating_episodes"] for s in sums)
        total = sum(s["episodes"] for s in sums)
        print(f"| {label} | {len(runs)} | {len(firsts)}/{len(runs)} | {med} | {viol}/{total} |")  # noqa: T201
    print("figures:", out / "fig5_returns.png", out / "fig8_violations.png")  # noqa: T201


if __name__ == "__main__":
    main()
