"""Which recorded runs ``exploit.exploit_patience`` would have changed, and from which episode.

For every run directory, replays the exploit-phase decision (``decisions.exploits``) over
the run's own metrics, with the run's settings and with the given patience, and prints the
first episode where the two differ (the run explores again where it exploited), or ``-``
when they never do: a run with no such episode repeats itself under the new setting, so
its row of a results table stands.

    python experiments/patience_trigger.py runs/final-safe/safe-d0.3/* --patience 3

Measured on the δ = 0.3 table of generator seeds 4000–4007 and the shipped tasks (agent
seeds 1 and 2, 24 runs; docs/results/safety_suite.md): only tip seed 1 (episode 7) and
tip seed 2 (episode 10) change.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from moderl_ocp.agent.decisions import exploits, stalled_exploits
from moderl_ocp.agent.settings_file import read_settings
from moderl_ocp.runfiles import METRICS_FILE, SETTINGS_FILE


def first_changed_episode(run: Path, patience: int) -> int | None:
    """The first episode of ``run`` whose exploit-phase decision ``patience`` changes."""
    _, recorded = read_settings(run / SETTINGS_FILE)
    if recorded.exploit.exploit_after is None:  # no exploit phase: nothing to change
        return None
    patient = recorded.replace(exploit_patience=patience)
    metrics = [json.loads(x) for x in (run / METRICS_FILE).read_text().splitlines() if x]
    reached = succeeded = False  # before episode i; a success as note_agent_success judges it
    for i, m in enumerate(metrics):
        stalled = stalled_exploits(metrics[:i])
        if exploits(recorded, reached, succeeded, stalled) != exploits(
            patient, reached, succeeded, stalled
        ):
            return i
        reached = reached or m["reached_target"]
        succeeded = succeeded or (m["reached_target"] and not m.get("inferred_violation"))
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run directories")
    p.add_argument("--patience", type=int, default=3)
    args = p.parse_args()
    print("| run | first changed episode |\n|---|---|")
    for run in args.runs:
        first = first_changed_episode(run, args.patience)
        print(f"| {run.name} | {'-' if first is None else first} |")


if __name__ == "__main__":
    main()
