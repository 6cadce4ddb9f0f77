"""Where in the episode the violations happened: only at the final state s_T, or before.

No transition is ever observed *from* s_T unless the agent probes it
(``--set terminal_probe=true``), so without the probe a violation at s_T alone teaches the
model nothing, and the terminal cost pulls s_T to the same place again. This prints, per
sweep, the violating episodes, those at s_T alone, and the longest run of consecutive
episodes that violated at s_T alone::

    .venv/bin/python experiments/terminal_violations.py "no probe=runs/x" "probe=runs/y"
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from moderl_ocp.agent.settings import flat_values
from moderl_ocp.envs import get_scenario


def _episode_kinds(run: Path) -> list[str]:
    """Per episode: ``ok``, ``final`` (only s_T left the desired mode) or ``mid``."""
    scenario = flat_values(json.loads((run / "settings.json").read_text()))["scenario"]
    k_star = get_scenario(scenario).desired_mode
    kinds = []
    for path in sorted((run / "episodes").glob("ep_*.npz")):
        with np.load(path) as ep:
            bad = np.asarray(ep["modes"]) != k_star
        kinds.append("ok" if not bad.any() else ("final" if not bad[:-1].any() else "mid"))
    return kinds


def _longest(kinds: list[str], kind: str) -> int:
    best = cur = 0
    for k in kinds:
        cur = cur + 1 if k == kind else 0
        best = max(best, cur)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="+", metavar="LABEL=DIR")
    args = parser.parse_args(argv)
    out = sys.stdout
    out.write("| group | runs | episodes | violating | at s_T alone | longest s_T-alone streak |\n")
    out.write("|---|---|---|---|---|---|\n")
    for item in args.groups:
        label, sep, path = item.rpartition("=")
        if not sep:
            label, path = item, item
        runs = sorted(p.parent for p in Path(path).glob("**/settings.json"))
        if not runs:
            parser.error(f"no run directories under {path}")
        kinds = [_episode_kinds(r) for r in runs]
        flat = [k for ks in kinds for k in ks]
        streak = max(_longest(ks, "final") for ks in kinds)
        out.write(
            f"| {label} | {len(runs)} | {len(flat)} | {sum(k != 'ok' for k in flat)} | "
            f"{flat.count('final')} | {streak} |\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
