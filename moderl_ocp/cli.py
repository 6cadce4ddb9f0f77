"""The ``moderl-ocp`` command line: run, plot, sweep, solve, export, rollout, demo.

Heavy modules (TensorFlow, CasADi, Ray) are imported only by the command that needs them,
so ``moderl-ocp --help`` is instant.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from typing import Any

from moderl_ocp.words import MODE_PROBABILITY_VARIANTS, RISKS, STRATEGIES


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number; got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number; got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {text}")
    return value


def _horizon(text: str) -> int:
    from moderl_ocp.checks import MAX_HORIZON

    value = _positive_int(text)
    if value > MAX_HORIZON:
        raise argparse.ArgumentTypeError(
            f"must be an integer in [1, {MAX_HORIZON}] (the NLP's memory and derivative cost "
            f"grow with the horizon; the paper uses 15); got {text}"
        )
    return value


def _seed(text: str) -> int:
    from moderl_ocp.checks import MAX_SEED

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer seed; got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}]; got {text}")
    return value


def _unit_interval(text: str) -> float:
    value = _number(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in the open interval (0, 1); got {text}")
    return value


def _non_negative(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0; got {text}")
    return value


def _positive(text: str) -> float:
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0; got {text}")
    return value


def _scenario(text: str) -> str:
    """A shipped scenario name or a valid JSON/TOML scenario file (read and checked now)."""
    from moderl_ocp.envs.scenario_file import resolve_scenario

    try:
        resolve_scenario(text)
    except (TypeError, ValueError) as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def _add_preset(p: argparse.ArgumentParser) -> None:
    from moderl_ocp.agent.presets import DEFAULT_PRESET, PRESET_NAMES

    p.add_argument(
        "--preset", default=None, choices=PRESET_NAMES,
        help=f"the settings to start from (default {DEFAULT_PRESET}: safe exploration; strict "
        "for small δ; paper: the paper's settings); --set changes any field on top",
    )  # fmt: skip


def _add_run_options(p: argparse.ArgumentParser, *, episodes_default: int | None) -> None:
    from moderl_ocp.envs.scenario_file import SHIPPED_SCENARIO_NAMES

    _add_preset(p)
    p.add_argument(
        "--scenario", default=None, type=_scenario, metavar="NAME|PATH",
        help=f"a shipped scenario ({', '.join(SHIPPED_SCENARIO_NAMES)}; default paper) or a "
        "JSON/TOML scenario file (docs/scenarios.md)",
    )  # fmt: skip
    p.add_argument(
        "--strategy", default=None, choices=STRATEGIES, help="planning strategy (default moderl)"
    )
    p.add_argument(
        "--delta", type=_unit_interval, default=None, help="constraint level δ (default 0.3)"
    )
    p.add_argument(
        "--delta-schedule", type=_positive, default=None, metavar="RATE",
        help="tighten δ exponentially: δ_i = δ0 · RATE^(i/10) (default: constant δ)",
    )  # fmt: skip
    p.add_argument(
        "--beta",
        type=_non_negative,
        default=None,
        help="initial exploration weight β0 (default 10)",
    )
    p.add_argument(
        "--episodes", type=_positive_int, default=episodes_default,
        help="total number of episodes of the run (with --resume: continue until this count)",
    )  # fmt: skip
    p.add_argument("--seed", type=_seed, default=None, help="random seed (default 0)")
    p.add_argument(
        "--mpc",
        action="store_true",
        help="execute plans with MPC (the safe and strict presets do; the paper preset runs "
        "open loop; --set plan.mpc_horizon=receding)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="run directory (default runs/<scenario>-<strategy>-d<delta>-s<seed>[-mpc])",
    )
    p.add_argument(
        "--resume", default=None, metavar="DIR", help="continue a killed run from its last episode"
    )
    p.add_argument("--quiet", action="store_true", help="no per-episode lines, only the summary")
    p.add_argument(
        "--set", action="append", default=[], metavar="GROUP.FIELD=VALUE", dest="overrides",
        help="change a setting on top of the preset, e.g. --set model.max_epochs=500 --set "
        "plan.risk=joint (a flat FIELD=VALUE works too); the groups and fields are listed below",
    )  # fmt: skip


def _settings_epilog() -> str:
    """The settings groups and their fields, for ``--help`` (the experimental group is not
    listed)."""
    import textwrap

    from moderl_ocp.agent.setting_groups import PUBLIC_GROUPS, group_fields

    lines = ["settings (--set GROUP.FIELD=VALUE; docs/agent.md says what each does):"]
    for group in PUBLIC_GROUPS:
        lines += textwrap.wrap(
            f"{group}: {', '.join(group_fields(group))}", 88, initial_indent="  ",
            subsequent_indent="    ",
        )  # fmt: skip
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``moderl-ocp``."""
    parser = argparse.ArgumentParser(
        prog="moderl-ocp",
        description="Mode-constrained model-based RL (ModeRL) with GP dynamics exported to CasADi.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "run", help="run the ModeRL loop (Algorithm 1): the main job",
        epilog=_settings_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    _add_run_options(p, episodes_default=None)

    p = sub.add_parser(
        "demo",
        help="the `make demo` job: a short ModeRL run (obstacle scenario, MPC) that stops at "
        "its first success",
        epilog=_settings_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_run_options(p, episodes_default=None)
    for add in (_add_plot, _add_sweep, _add_solve, _add_export, _add_rollout):
        add(sub)
    return parser


def _add_plot(sub: Any) -> None:
    """`moderl-ocp plot`: a run's figures."""
    p = sub.add_parser("plot", help="draw a run's figures (PNG and PDF) into its directory")
    p.add_argument("run_dir", help="a run directory written by `moderl-ocp run`")
    p.add_argument(
        "--episodes", type=int, nargs="+", default=None, help="episodes for the Fig. 2 panels"
    )


def _add_sweep(sub: Any) -> None:
    """`moderl-ocp sweep`: a grid of seeds × δ as Ray tasks."""
    p = sub.add_parser(
        "sweep", help="run a grid of seeds × δ as Ray tasks, then aggregate and plot"
    )
    _add_preset(p)
    p.add_argument("--seeds", type=_seed, nargs="+", default=[1, 2, 3, 4, 5])
    p.add_argument("--delta", type=_unit_interval, nargs="+", default=[0.1, 0.2, 0.3, 0.4, 0.5])
    p.add_argument("--strategy", nargs="+", default=["moderl"], choices=STRATEGIES)
    p.add_argument(
        "--scenario", default="paper", type=_scenario, metavar="NAME|PATH",
        help="a shipped scenario or a JSON/TOML scenario file (docs/scenarios.md)",
    )  # fmt: skip
    p.add_argument("--episodes", type=_positive_int, default=20)
    p.add_argument("--mpc", action="store_true")
    p.add_argument(
        "--out", default="runs/sweep", help="sweep directory (one run directory per cell)"
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address, e.g. ray://host:10001 (default: local)",
    )
    p.add_argument(
        "--num-cpus", type=_positive_int, default=None, help="CPUs for local Ray (default: all)"
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", dest="overrides",
        help="change a setting for every cell (GROUP.FIELD=VALUE or FIELD=VALUE; the fields "
        "are listed by `moderl-ocp run --help`)",
    )  # fmt: skip


def _add_solve(sub: Any) -> None:
    """`moderl-ocp solve`: one trajectory problem on an exported model."""
    p = sub.add_parser(
        "solve", help="solve one mode-constrained trajectory problem and print the result"
    )
    p.add_argument(
        "--model", required=True, help="an exported model directory, e.g. models/paper_d0"
    )
    p.add_argument("--start", type=_number, nargs=2, metavar=("X", "Y"), default=None)
    p.add_argument("--target", type=_number, nargs=2, metavar=("X", "Y"), default=None)
    p.add_argument("--delta", type=_unit_interval, default=0.3)
    p.add_argument("--beta", type=_non_negative, default=0.0)
    p.add_argument("--strategy", default="moderl", choices=STRATEGIES)
    p.add_argument("--horizon", type=_horizon, default=None)
    p.add_argument(
        "--risk", default="per_step", choices=RISKS,
        help="what delta bounds: each step (paper), each step at delta/T, or the summed risk",
    )  # fmt: skip
    p.add_argument(
        "--mode-probability", default="paper", choices=MODE_PROBABILITY_VARIANTS,
        help="paper (Eq. 18b, gating at the state mean) or integrated (Eq. 15)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result record as JSON")


def _add_export(sub: Any) -> None:
    """`moderl-ocp export`: CasADi files, C code and JSON of a model."""
    p = sub.add_parser("export", help="export a trained model to CasADi files, C code and JSON")
    p.add_argument("model_dir", help="a dynamics save directory or a snapshot/export directory")
    p.add_argument("--out", required=True, help="output directory (must not exist, or be empty)")
    p.add_argument("--force", action="store_true", help="replace an existing --out directory")
    p.add_argument(
        "--mpc", action="store_true",
        help="also write the RTI MPC step (greedy_constrained on the model's scenario) as C "
        "into OUT/mpc (moderl_ocp.ocp.rti_export)",
    )  # fmt: skip


def _add_rollout(sub: Any) -> None:
    """`moderl-ocp rollout`: D0 and a naive rollout."""
    p = sub.add_parser("rollout", help="collect D0 and draw a naive rollout (no learning)")
    p.add_argument(
        "--scenario", default="paper", type=_scenario, metavar="NAME|PATH",
        help="a shipped scenario (any system) or a JSON/TOML scenario file (docs/scenarios.md)",
    )  # fmt: skip
    p.add_argument("--out", default="runs/rollout")
    p.add_argument("--seed", type=_seed, default=0)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``moderl-ocp``; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    for noisy in ("matplotlib", "PIL", "ray", "filelock"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    if not args.verbose:  # one line per episode is printed instead
        logging.getLogger("moderl_ocp.dynamics.training").setLevel(logging.WARNING)
    from moderl_ocp.extras import COMMAND_EXTRAS, check_extras, missing_extra_message

    try:
        check_extras(COMMAND_EXTRAS.get(args.command, ()), "this command")
        return _dispatch(args)
    except (ValueError, TypeError, OSError) as err:  # OSError: FileNotFoundError, permissions
        print(f"moderl-ocp {args.command}: error: {err}", file=sys.stderr)  # noqa: T201
        return 2
    except ImportError as err:  # an optional extra is missing: say which and how to install it
        message = missing_extra_message(err)
        if message is None:
            raise
        print(f"moderl-ocp {args.command}: error: {message}", file=sys.stderr)  # noqa: T201
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)  # noqa: T201
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "rollout":
        import json

        from moderl_ocp.rollout import rollout_demo

        print(json.dumps(rollout_demo(args.scenario, args.out, args.seed), indent=2))  # noqa: T201
        return 0
    if args.command in ("run", "demo"):
        from moderl_ocp.agent.cli import run_command

        return run_command(args, demo=args.command == "demo")
    if args.command == "plot":
        from moderl_ocp.agent.cli import plot_command

        return plot_command(args)
    if args.command == "sweep":
        from moderl_ocp.agent.cli import sweep_command

        return sweep_command(args)
    if args.command == "solve":
        from moderl_ocp.ocp.cli import run_solve

        return run_solve(
            model=args.model, start=args.start, target=args.target, delta=args.delta,
            beta=args.beta, strategy=args.strategy, as_json=args.json, horizon=args.horizon,
            risk=args.risk, mode_probability=args.mode_probability,
        )  # fmt: skip
    if args.command == "export":
        from moderl_ocp.export.cli import run_export

        code = run_export(args.model_dir, args.out, force=args.force)
        if code == 0 and args.mpc:
            from moderl_ocp.ocp import OCPProblem, load_model
            from moderl_ocp.ocp.rti_export import write_mpc_c

            model = load_model(args.out)
            if model.scenario is None:
                raise SystemExit("--mpc needs a model with a scenario (start, target, bounds)")
            problem = OCPProblem.from_task(model.scenario, strategy="greedy_constrained")
            write_mpc_c(model, problem, f"{args.out}/mpc")
        return code
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
