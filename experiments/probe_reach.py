"""How far beyond the final state s_T the 1 − δ contour reaches, with more observations at s_T.

The run's checkpoint model is trained again on its data with the last episode's first
terminal probe transition (the one from s_T) repeated n more times, the gating kernel
fixed as in the run. For each n it prints the gating latent at s_T and, along 8 compass
directions from s_T, the distance at which Pr(α = k*) first falls below the level: what a
dwell of ``probe_steps`` = n + 1 adds where the plan meets the frontier::

    .venv/bin/python experiments/probe_reach.py runs/<sweep>/moderl-d0.1-s1-mpc --copies 0 1 4
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from moderl_ocp.agent import AgentSettings, rundir
from moderl_ocp.agent.decisions import probe_count
from moderl_ocp.agent.retrain import training_settings
from moderl_ocp.envs import Transitions


def main() -> None:
    from moderl_ocp.dynamics import load, train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="one seed's run directory (with terminal_probe)")
    ap.add_argument("--copies", type=int, nargs="+", default=[0, 1, 4])
    ap.add_argument("--level", type=float, default=0.9, help="the contour, 1 − δ")
    a = ap.parse_args()
    settings = AgentSettings.from_dict(json.loads((a.run / "settings.json").read_text()))
    if not settings.probe.terminal_probe:
        raise SystemExit(f"{a.run} ran without terminal_probe: its last transition is no probe")
    data = rundir.read_transitions(a.run / "checkpoint" / "data.npz")
    first_probe = len(data) - probe_count(settings)  # the probes come last, s_T's first
    s_T = data.states[first_probe]
    angles = np.linspace(0, 360, 8, endpoint=False)
    dirs = np.stack([np.cos(np.radians(angles)), np.sin(np.radians(angles))], axis=1)
    dist = np.linspace(0.0, 1.0, 41)
    out = sys.stdout
    out.write(f"s_T = {np.round(s_T, 3).tolist()}, level {a.level}\n\n")
    out.write("| extra copies | latent mean at s_T | latent var | reach at " +
              " / ".join(f"{x:.0f}°" for x in angles) + " |\n|---|---|---|---|\n")  # fmt: skip
    for n in a.copies:
        model = load(a.run / "checkpoint" / "model")
        rows = slice(first_probe, first_probe + 1)
        extra = Transitions(
            np.repeat(data.states[rows], n, 0), np.repeat(data.actions[rows], n, 0),
            np.repeat(data.next_states[rows], n, 0),
            None if data.modes is None else np.repeat(data.modes[rows], n, 0),
        )  # fmt: skip
        model.set_fix_gating_kernel(True)
        train(model, data.concatenate(extra) if n else data, training_settings(settings, 0))
        reach = []
        for u in dirs:
            p = model.predict_mode_probability(s_T[None] + dist[:, None] * u[None])
            below = np.nonzero(p[:, model.desired_mode] < a.level)[0]
            reach.append(f"{dist[below[0]]:.3f}" if len(below) else f"> {dist[-1]:.1f}")
        mean, var = model.predict_gating(s_T[None])
        out.write(f"| {n} | {mean.ravel()[0]:.2f} | {var.ravel()[0]:.3f} | {' / '.join(reach)} |\n")


if __name__ == "__main__":
    main()
