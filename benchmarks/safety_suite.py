"""The presets on generated tasks: what δ promised against what happened.

Draws tasks from the seeded generator (moderl_ocp.envs.generator: random polygons with sharp
corners and thin tips, some from a domain edge; the quadcopter and the 4-state point mass;
some worlds with 3 modes), writes each as a scenario file, runs every (task, preset, δ,
seed) cell for a fixed budget of episodes on local Ray, and prints per task and pooled: the
runs that succeed within the budget, the violating fraction [Wilson 95 %], the fraction
while exploring, the violations after the first success, how many of the episodes after it
succeeded again, and the held episodes.

    python benchmarks/safety_suite.py --task-seeds 0-7 --presets safe --delta 0.3 \\
        --episodes 25 --seeds 1 --out runs/suite-dev
    python benchmarks/safety_suite.py --shipped paper obstacle tip --out runs/suite-shipped
    python benchmarks/safety_suite.py --task-seeds 0-7 --out runs/suite-dev --report-only

A finished cell is not run again; an interrupted one resumes from its checkpoint; a cell
directory that holds a run of other settings is refused before any work.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import moderl_ocp  # noqa: F401  (environment variables before TensorFlow)
from moderl_ocp.agent.presets import PRESET_NAMES
from moderl_ocp.agent.suite import format_rows, run_suite, suite_cells, suite_rows
from moderl_ocp.envs.generator import describe_task, generate_task
from moderl_ocp.envs.scenario_file import (
    SHIPPED_SCENARIO_NAMES,
    load_scenario_file,
    save_scenario_file,
)


def _seed_list(items: list[str]) -> list[int]:
    out: list[int] = []
    for item in items:
        lo, sep, hi = item.partition("-")
        try:
            out += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
        except ValueError:
            raise SystemExit(
                f"safety_suite: error: --task-seeds takes N or N-M; got {item!r}"
            ) from None
    return out


def _draw(tasks, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from moderl_ocp.envs.render import draw_scenario
    from moderl_ocp.plotting.figures import save_figure

    cols = min(4, len(tasks))
    rows = (len(tasks) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[len(tasks) :]:
        ax.axis("off")
    for ax, g in zip(axes.ravel(), tasks, strict=False):
        draw_scenario(ax, g.spec.task, world=g.spec.world, label_regions=False)
        ax.set_title(f"{g.spec.name}: {g.spec.system}, {g.spec.world.num_modes} modes, {g.kind}, "
                     f"detour {g.detour:.1f}", fontsize=7)  # fmt: skip
    save_figure(fig, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task-seeds", nargs="*", default=[], help="generator seeds: N or N-M")
    p.add_argument("--shipped", nargs="*", default=[], choices=SHIPPED_SCENARIO_NAMES)
    p.add_argument("--presets", nargs="+", default=["safe"], choices=PRESET_NAMES)
    p.add_argument("--delta", nargs="+", type=float, default=[0.3])
    p.add_argument("--seeds", nargs="+", type=int, default=[1], help="agent seeds per task")
    p.add_argument("--episodes", type=int, default=25, help="the fixed budget of every run")
    p.add_argument("--out", default="runs/suite")
    p.add_argument("--num-cpus", type=int, default=None)
    p.add_argument("--set", action="append", default=[], dest="overrides",
                   metavar="FIELD=VALUE", help="a change to every cell's settings")  # fmt: skip
    p.add_argument("--report-only", action="store_true", help="print the table, run nothing")
    args = p.parse_args(argv)
    out = Path(args.out)
    generated = [generate_task(s) for s in _seed_list(args.task_seeds)]
    if not generated and not args.shipped:
        p.error("give --task-seeds and/or --shipped")
    tasks: dict[str, str] = {name: name for name in args.shipped}
    info = {name: "shipped" for name in args.shipped}
    (out / "tasks").mkdir(parents=True, exist_ok=True)
    for g in generated:
        path = out / "tasks" / f"{g.spec.name}.json"
        if not path.exists():
            save_scenario_file(g.spec, path)
        spec = load_scenario_file(path)  # the suite's own file (an older generator's, maybe)
        kind, detour, _ = describe_task(spec)
        tasks[g.spec.name] = str(path)
        info[g.spec.name] = (f"{'pm' if spec.system == 'point_mass' else 'quad'} "
                             f"{spec.world.num_modes}m {kind} {detour:.1f}")  # fmt: skip
    try:
        cells = suite_cells(tasks, args.presets, args.delta, args.seeds, args.episodes, out,
                            args.overrides)  # fmt: skip
    except ValueError as err:
        p.error(str(err))
    if generated and not (out / "tasks.png").exists():
        _draw(generated, out / "tasks")
    if not args.report_only:
        run_suite(cells, num_cpus=args.num_cpus)
    text = "\n".join(format_rows(k, rows, info) for k, rows in suite_rows(cells).items())
    (out / "suite.md").write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
