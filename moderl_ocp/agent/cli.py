"""``moderl-ocp run | demo | plot | sweep``: the agent side of the command line."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from moderl_ocp.agent.decisions import violation_allowance
from moderl_ocp.agent.presets import DEFAULT_PRESET
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.runfiles import FIGURES_DIR

log = logging.getLogger(__name__)

#: `make demo`: the safe preset's fixed budget at δ = 0.3 (its violation budget then allows
#: ⌊0.3 · 25⌋ = 7 violating episodes); the run stops at its first success.
DEMO_EPISODES = 25

#: What `moderl-ocp demo` changes from its preset (default safe; any flag or --set wins):
#: the obstacle scenario, stopping at the first success.
DEMO_SETTINGS = {"scenario": "obstacle", "solved_consecutive": 1}


def _settings_from_args(args: argparse.Namespace, demo: bool) -> AgentSettings:
    s = AgentSettings.from_preset(args.preset or DEFAULT_PRESET)
    if demo:
        s = s.replace(**DEMO_SETTINGS)
    changes = {
        "scenario": args.scenario or s.run.scenario,
        "strategy": args.strategy or s.run.strategy,
        "use_mpc": bool(args.mpc) or s.plan.use_mpc,
        "progress": not args.quiet,
    }
    if args.delta is not None:
        changes["delta"] = args.delta
    if args.delta_schedule is not None:
        changes["delta_rate"] = args.delta_schedule
    if args.beta is not None:
        changes["beta"] = args.beta
    if args.seed is not None:
        changes["seed"] = args.seed
    episodes = (
        args.episodes if args.episodes is not None else (DEMO_EPISODES if demo else s.run.episodes)
    )
    changes["episodes"] = episodes
    return s.replace(**changes).with_overrides(args.overrides)


def _yes_no(value: bool | None) -> str:
    return "?" if value is None else ("yes" if value else "no")


def _episode_line(m: dict) -> str:
    return (
        f"episode {m['episode']:3d} | return {m['return']:10.1f} | "
        f"violated {_yes_no(m['violated']):3s} | distance {m['final_distance']:5.2f} | "
        f"{'SUCCESS' if m.get('success') else ('held' if m.get('held') else ('exploit' if m.get('exploit') else 'explore'))} | "
        f"min Pr(k*) {m['min_pred_mode_prob']:.3f} | train {m['train_time_s']:5.1f}s | "
        f"solve {m['solve_time_s']:5.2f}s ({m['solver_status']}) | data {m['dataset_size']}"
    )


def run_command(args: argparse.Namespace, demo: bool = False) -> int:
    """``moderl-ocp run`` (and ``demo``): start or resume a run, print progress and a summary."""
    from moderl_ocp.agent.loop import ModeRLRun
    from moderl_ocp.agent.rundir import default_run_dir

    t0 = time.perf_counter()
    if args.resume:
        fixed = {
            "--scenario": args.scenario, "--strategy": args.strategy, "--delta": args.delta,
            "--delta-schedule": args.delta_schedule, "--beta": args.beta, "--seed": args.seed,
            "--mpc": args.mpc or None, "--out": args.out, "--preset": args.preset,
        }  # fmt: skip
        given = [flag for flag, value in fixed.items() if value is not None]
        if given:
            raise ValueError(
                f"{', '.join(given)} cannot be combined with --resume: the run's settings.json "
                "holds them; change a setting with --set FIELD=VALUE instead"
            )
        run = ModeRLRun.resume(args.resume, episodes=args.episodes, overrides=args.overrides)
    else:
        settings = _settings_from_args(args, demo)
        out = args.out or (time.strftime("runs/demo-%Y%m%d-%H%M%S") if demo else None)
        run_dir = Path(out) if out else default_run_dir(settings)
        run = ModeRLRun.start(settings, run_dir)
    print(f"run directory: {run.run_dir}  (preset {run.settings.preset}, {run.settings.run.strategy}, δ0={run.settings.schedule.delta}, "  # noqa: T201
          f"{'MPC' if run.settings.plan.use_mpc else 'open loop'}, {run.settings.run.episodes} episodes)")  # fmt: skip
    if (
        run.settings.guard.budget_guard
        and violation_allowance(run.settings.schedule.delta, run.settings.run.episodes) == 0
    ):
        print(  # noqa: T201
            f"note: δ0 · episodes = {run.settings.schedule.delta * run.settings.run.episodes:.2g} < 1, so the "
            "violation budget allows no episode that leaves the desired mode: every episode "
            "holds at the start (give more --episodes, or --set budget_guard=false)"
        )
    quiet = args.quiet or not run.settings.run.progress
    run.run(callback=None if quiet else lambda m: print(_episode_line(m), flush=True))  # noqa: T201
    from moderl_ocp.agent.sweep import summarise
    from moderl_ocp.plotting import plot_run

    figures = plot_run(run.run_dir)
    summary = summarise(run.state.metrics, run.settings.run.solved_distance)
    first = summary["first_success"]
    print(  # noqa: T201
        f"\nsummary: {summary['episodes']} episodes in {time.perf_counter() - t0:.0f}s; "
        + (
            f"first success (target reached without leaving the desired mode) in episode {first}"
            if first is not None
            else "no success yet (no episode reached the target without leaving the desired mode)"
        )
        + f"; successes: {summary['successes']}; first reached the target: "
        f"{summary['first_reached']}; violating episodes: {summary['violating_episodes']} "
        f"({100 * summary['violation_fraction']:.0f}%); final distance "
        f"{summary['final_distance_last']:.2f}"
    )
    held = next((m for m in run.state.metrics if m.get("held")), None)
    if held is not None:
        print(  # noqa: T201
            f"stopped exploring at episode {held['episode']} and held at the start from then on "
            f"({summary['held_episodes']} episodes): {held['hold_reason']}"
        )
    print(f"figures in {run.run_dir / FIGURES_DIR}:")  # noqa: T201
    for p in figures:
        if p.suffix == ".png":
            print(f"  {p.name}: {_FIGURES.get(p.stem, '')}")  # noqa: T201
    return 0


_FIGURES = {
    "fig2_episodes": "executed and planned trajectories over Pr(α = k* | s) of a few episodes",
    "fig5_returns": "return per episode (Fig. 5 style)",
    "fig8_violations": "accumulated episodes that left the desired mode (Fig. 8 style)",
    "fig4_entropies": "maps of the exploration terms (gating entropies) of the last model",
}


def plot_command(args: argparse.Namespace) -> int:
    """``moderl-ocp plot DIR``."""
    from moderl_ocp.plotting import plot_run

    for p in plot_run(args.run_dir, args.episodes):
        print(p)  # noqa: T201
    return 0


def sweep_command(args: argparse.Namespace) -> int:
    """``moderl-ocp sweep``."""
    from moderl_ocp.agent.sweep import run_sweep

    preset = AgentSettings.from_preset(args.preset or DEFAULT_PRESET)
    base = preset.replace(  # at the grid's δ, so that δ-dependent checks see a real cell
        scenario=args.scenario,
        episodes=args.episodes,
        use_mpc=args.mpc or preset.plan.use_mpc,
        delta=args.delta[0],
    ).with_overrides(args.overrides)
    md = run_sweep(
        args.seeds, args.delta, args.strategy, base=base, out=args.out,
        address=args.address, num_cpus=args.num_cpus,
    )  # fmt: skip
    print(Path(md).read_text())  # noqa: T201
    return 0
