"""Grids of runs (seeds × δ × strategies) as Ray tasks, then an aggregate table and figures."""

from __future__ import annotations

import csv
import itertools
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from moderl_ocp.agent.settings import AgentSettings, flat_values
from moderl_ocp.runfiles import SETTINGS_FILE

log = logging.getLogger(__name__)


def cell_name(settings: AgentSettings) -> str:
    """Directory name of one grid cell."""
    mpc = "-mpc" if settings.plan.use_mpc else ""
    sch, run = settings.schedule, settings.run
    sched = f"-sched{sch.delta_rate:g}" if sch.delta_rate != 1.0 else ""
    return f"{run.strategy}-d{sch.delta:g}{sched}-s{run.seed}{mpc}"


def _check_distinct_cells(cells: list[AgentSettings]) -> None:
    """ValueError when two cells of the grid would share a run directory (a repeated seed,
    δ or strategy, or two δ equal to the 6 digits of the directory name)."""
    seen: dict[str, AgentSettings] = {}
    for c in cells:
        name = cell_name(c)
        if name in seen:
            o, n = seen[name].flat(), c.flat()
            raise ValueError(
                f"two cells of the sweep grid share the run directory {name!r}: (strategy "
                f"{o['strategy']!r}, delta {o['delta']!r}, seed {o['seed']}) and "
                f"({n['strategy']!r}, {n['delta']!r}, {n['seed']}); give each seed, delta and "
                "strategy once (deltas "
                "must differ in their first 6 significant digits)"
            )
        seen[name] = c


def run_cell(settings_dict: dict, run_dir: str) -> list[dict]:
    """Run (or resume) one cell to completion; returns its metrics. Executed in a Ray worker."""
    import moderl_ocp  # noqa: F401  (environment variables before TensorFlow)
    from moderl_ocp.agent.loop import ModeRLRun
    from moderl_ocp.agent.rundir import checkpoint_dir, completed_episodes

    settings = AgentSettings.from_dict(settings_dict)
    run_dir_p = Path(run_dir)
    ckpt = checkpoint_dir(run_dir_p)
    if (run_dir_p / SETTINGS_FILE).exists() and ckpt is not None:
        episodes = max(settings.run.episodes, completed_episodes(ckpt))  # never shortened
        run = ModeRLRun.resume(run_dir_p, episodes=episodes)
    else:
        run = ModeRLRun.start(settings, run_dir_p)
    return run.run()


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval (95 % for z = 1.96) of a binomial proportion."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def summarise(metrics: list[dict], solved_distance: float = 0.25) -> dict:
    """Per-run summary. A *success* is an episode that reached the target without leaving
    the desired mode (``success`` in metrics.jsonl; older runs: reached and not violated)."""
    n = len(metrics)
    success = [bool(m.get("success", m["reached_target"] and not m["violated"])) for m in metrics]
    reached = [m["episode"] for m in metrics if m["reached_target"]]
    first_s = next((m["episode"] for m, ok in zip(metrics, success, strict=True) if ok), None)
    solved_by = None
    for j in range(2, n):
        if all(success[j - 2 : j + 1]):
            solved_by = metrics[j]["episode"]
            break
    violated = [bool(m["violated"]) for m in metrics]
    after = sum(violated[first_s + 1 :]) if first_s is not None else None
    walls = [m["train_time_s"] + m["solve_time_s"] for m in metrics]
    return {
        "episodes": n,
        "first_success": first_s,
        "solved_by": solved_by,
        "successes": int(sum(success)),
        "first_reached": reached[0] if reached else None,
        "violating_episodes": int(sum(violated)),
        "violation_fraction": float(np.mean(violated)) if n else float("nan"),
        "violations_after_first_success": after,
        "episodes_after_first_success": (n - 1 - first_s) if first_s is not None else None,
        "held_episodes": sum(bool(m.get("held")) for m in metrics),
        "final_distance_last": metrics[-1]["final_distance"] if n else float("nan"),
        "median_episode_time_s": float(np.median(walls)) if n else float("nan"),
        "mean_train_time_s": float(np.mean([m["train_time_s"] for m in metrics]))
        if n
        else float("nan"),
        "mean_solve_time_s": float(np.mean([m["solve_time_s"] for m in metrics]))
        if n
        else float("nan"),
    }


def run_sweep(
    seeds: Sequence[int],
    deltas: Sequence[float],
    strategies: Sequence[str] = ("moderl",),
    *,
    base: AgentSettings | None = None,
    out: str | Path = "runs/sweep",
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
) -> Path:
    """Run every (strategy, δ, seed) cell as a Ray task; write ``aggregate.csv``/``.md`` and
    the Fig. 5/8 plots into ``out``. Cells already complete in ``out`` are resumed, not redone.

    Args:
        seeds: random seeds.
        deltas: constraint levels δ0.
        strategies: planning strategies.
        base: settings shared by all cells (episodes, MPC, schedules, ...).
        out: sweep directory; one run directory per cell.
        address: Ray address (``ray://host:10001`` or ``auto``); None starts local Ray.
        num_cpus: CPUs for local Ray (None = all).
        progress: tqdm bar over finished cells.

    Returns:
        The path of ``aggregate.md``.
    """
    import ray
    from tqdm.auto import tqdm

    base = base or AgentSettings()
    cells = [
        base.replace(strategy=s, delta=float(d), seed=int(seed), progress=False)
        for s, d, seed in itertools.product(strategies, deltas, seeds)
    ]  # validates every cell before any work starts
    if not cells:
        raise ValueError("the sweep grid is empty: give at least one seed, delta and strategy")
    _check_distinct_cells(cells)
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                 or num_cpus < 1):  # fmt: skip
        raise ValueError(f"num_cpus must be None or an integer >= 1; got {num_cpus!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_existing_cells(out, cells)
    if address is None:
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            ignore_reinit_error=True,
            log_to_driver=False,
        )
    else:
        ray.init(address=address, ignore_reinit_error=True)
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(run_cell)
        futures = {remote.remote(c.to_dict(), str(out / cell_name(c))): c for c in cells}
        results: dict[str, list[dict]] = {}
        pending = list(futures)
        # disable=None: no bar when stderr is not a terminal (files, CI)
        with tqdm(
            total=len(pending), desc="sweep cells", disable=None if progress else True
        ) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    cell = futures[ref]
                    try:
                        results[cell_name(cell)] = ray.get(ref)
                    except Exception as err:  # a failed cell is reported, the sweep goes on
                        log.error("cell %s failed: %s", cell_name(cell), err)
                        results[cell_name(cell)] = []
                    bar.update(1)
    finally:
        ray.shutdown()
    return write_aggregate(out, cells, results)


def _check_existing_cells(out: Path, cells: Sequence[AgentSettings]) -> None:
    """Refuse to resume a cell whose saved settings differ from the requested ones."""
    for c in cells:
        refuse_other_settings(out / cell_name(c), c)


def refuse_other_settings(run_dir: Path, wanted: AgentSettings) -> None:
    """ValueError naming the fields when ``run_dir`` holds a run whose saved settings differ
    from ``wanted`` (the episode total and the progress bar aside; fields an older version
    did not write count with the values of its time), so that a sweep or suite never
    resumes, and pools, a run of other settings under the requested name."""
    import json

    path = Path(run_dir) / SETTINGS_FILE
    if not path.exists():
        return
    ignored = {"episodes", "progress", "format_version"}
    raw = json.loads(path.read_text())
    saved = flat_values(raw) if isinstance(raw, dict) else {}
    want = wanted.flat()
    diff = sorted(k for k in want if k not in ignored and saved.get(k) != want[k])
    if diff:
        raise ValueError(
            f"{path.parent} holds a run with other settings ({', '.join(diff)}); "
            "use another --out or remove that directory"
        )


def write_aggregate(
    out: Path, cells: Sequence[AgentSettings], results: dict[str, list[dict]]
) -> Path:
    """Aggregate table (CSV and Markdown) and the Fig. 5/8 plots of a sweep."""
    from moderl_ocp.plotting import plot_training_curves, save_figure

    rows = []
    groups: dict[str, list[list[dict]]] = {}
    for c in cells:
        metrics = results.get(cell_name(c), [])
        run, delta = c.run, c.schedule.delta
        rows.append({"strategy": run.strategy, "delta": delta, "seed": run.seed,
                     "mpc": c.plan.use_mpc, **summarise(metrics, run.solved_distance)})  # fmt: skip
        groups.setdefault(f"{run.strategy} δ={delta:g}", []).append(metrics)
    with open(out / "aggregate.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    header = list(rows[0])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[h]) for h in header) + " |")
    md = out / "aggregate.md"
    md.write_text("\n".join(lines) + "\n")
    fig_r, fig_v = plot_training_curves(groups)
    save_figure(fig_r, out / "fig5_returns")
    save_figure(fig_v, out / "fig8_violations")
    return md


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)
