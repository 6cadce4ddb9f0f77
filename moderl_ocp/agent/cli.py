"""``moderl-ocp run | demo | plot | sweep``: the agent side of the command line."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from moderl_ocp.agent.settings import AgentSettings

log = logging.getLogger(__name__)

#: `make demo`: a short run that finishes in minutes on a 2-core machine.
DEMO_EPISODES = 12


def _settings_from_args(args: argparse.Namespace, demo: bool) -> AgentSettings:
    s = AgentSettings()
    changes = {
        "scenario": args.scenario or s.scenario,
        "strategy": args.strategy or s.strategy,
        "use_mpc": bool(args.mpc),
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
        args.episodes if args.episodes is not None else (DEMO_EPISODES if demo else s.episodes)
    )
    changes["episodes"] = episodes
    return s.replace(**changes).with_overrides(args.overrides)


def _episode_line(m: dict) -> str:
    return (
        f"episode {m['episode']:3d} | return {m['return']:10.1f} | "
        f"violated {'yes' if m['violated'] else 'no ':3s} | distance {m['final_distance']:5.2f} | "
        f"min Pr(k*) {m['min_pred_mode_prob']:.3f} | train {m['train_time_s']:5.1f}s | "
        f"solve {m['solve_time_s']:5.2f}s ({m['solver_status']}) | data {m['dataset_size']}"
    )


def run_command(args: argparse.Namespace, demo: bool = False) -> int:
    """``moderl-ocp run`` (and ``demo``): start or resume a run, print progress and a summary."""
    from moderl_ocp.agent.loop import ModeRLRun, default_run_dir

    t0 = time.perf_counter()
    if args.resume:
        fixed = {
            "--scenario": args.scenario, "--strategy": args.strategy, "--delta": args.delta,
            "--delta-schedule": args.delta_schedule, "--beta": args.beta, "--seed": args.seed,
            "--mpc": args.mpc or None, "--out": args.out,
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
    print(f"run directory: {run.run_dir}  ({run.settings.strategy}, δ0={run.settings.delta}, "  # noqa: T201
          f"{'MPC' if run.settings.use_mpc else 'open loop'}, {run.settings.episodes} episodes)")  # fmt: skip
    quiet = args.quiet or not run.settings.progress
    run.run(callback=None if quiet else lambda m: print(_episode_line(m), flush=True))  # noqa: T201
    from moderl_ocp.agent.sweep import summarise
    from moderl_ocp.plotting import plot_run

    figures = plot_run(run.run_dir)
    summary = summarise(run.state.metrics, run.settings.solved_distance)
    print(  # noqa: T201
        f"\nsummary: {summary['episodes']} episodes in {time.perf_counter() - t0:.0f}s, "
        f"first reached target: {summary['first_reached']}, violating episodes: "
        f"{summary['violating_episodes']} ({100 * summary['violation_fraction']:.0f}%), "
        f"final distance {summary['final_distance_last']:.2f}\nfigures: "
        + ", ".join(str(p) for p in figures if p.suffix == ".png")
    )
    return 0


def plot_command(args: argparse.Namespace) -> int:
    """``moderl-ocp plot DIR``."""
    from moderl_ocp.plotting import plot_run

    for p in plot_run(args.run_dir, args.episodes):
        print(p)  # noqa: T201
    return 0


def sweep_command(args: argparse.Namespace) -> int:
    """``moderl-ocp sweep``."""
    from moderl_ocp.agent.sweep import run_sweep

    base = AgentSettings(scenario=args.scenario, episodes=args.episodes, use_mpc=args.mpc)
    base = base.with_overrides(args.overrides)
    md = run_sweep(
        args.seeds, args.delta, args.strategy, base=base, out=args.out,
        address=args.address, num_cpus=args.num_cpus,
    )  # fmt: skip
    print(Path(md).read_text())  # noqa: T201
    return 0
