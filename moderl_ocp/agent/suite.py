"""Presets judged on generated tasks: the cells (task × preset × δ × seed) of a safety suite,
their runs on Ray, and the table of what δ promised against what happened.

Every run has the same fixed budget of episodes (no early stop). A *success* reaches the
target without leaving the desired mode. The table counts, per task and pooled: the runs
that succeed within the budget, the violating fraction with a Wilson 95 % interval, the
fraction while exploring (before the run's first success), the violations after the first
success, and the episodes the guards held at the start.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.agent.sweep import refuse_other_settings, run_cell, wilson_interval
from moderl_ocp.runfiles import METRICS_FILE

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SuiteCell:
    """One run of a suite: a task (a scenario name or file), a preset, δ and a seed.

    Attributes:
        task: the row's name (a generated task's ``gen<seed>`` or a shipped name).
        settings: the run's complete settings.
        run_dir: where it runs (resumed if it holds a checkpoint).
    """

    task: str
    settings: AgentSettings
    run_dir: Path


def suite_cells(
    tasks: dict[str, str], presets: Sequence[str], deltas: Sequence[float],
    seeds: Sequence[int], episodes: int, out: str | Path, overrides: Sequence[str] = (),
) -> list[SuiteCell]:  # fmt: skip
    """Every (task, preset, δ, seed) cell, validated before any work: ``tasks`` maps row
    names to scenarios (shipped names or scenario-file paths)."""
    out = Path(out)
    cells = []
    for name, scenario in tasks.items():
        for preset in presets:
            for delta in deltas:
                for seed in seeds:
                    s = AgentSettings.from_preset(
                        preset, scenario=str(scenario), delta=float(delta), seed=int(seed),
                        episodes=int(episodes), progress=False,
                    ).with_overrides(list(overrides))  # fmt: skip
                    where = out / f"{preset}-d{delta:g}" / f"{name}-s{seed}"
                    cells.append(SuiteCell(name, s, where))
    if not cells:
        raise ValueError("the suite is empty: give at least one task, preset, delta and seed")
    return cells


def run_suite(cells: Sequence[SuiteCell], num_cpus: int | None = None,
              progress: bool = True) -> None:  # fmt: skip
    """Run (or resume) every cell as a Ray task on local Ray; a failed cell is logged and
    the suite goes on. A cell whose directory holds a run of other settings is refused
    first (:func:`~moderl_ocp.agent.sweep.refuse_other_settings`), before any work."""
    import ray
    from tqdm.auto import tqdm

    for c in cells:
        refuse_other_settings(c.run_dir, c.settings)
    ray.init(num_cpus=num_cpus, include_dashboard=False, ignore_reinit_error=True,
             log_to_driver=False)  # fmt: skip
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(run_cell)
        futures = {remote.remote(c.settings.to_dict(), str(c.run_dir)): c for c in cells}
        pending = list(futures)
        with tqdm(total=len(pending), desc="suite runs", disable=None if progress else True) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        ray.get(ref)
                    except Exception as err:  # reported; the other cells go on
                        log.error("run %s failed: %s", futures[ref].run_dir, err)
                    bar.update(1)
    finally:
        ray.shutdown()


def read_run_metrics(run_dir: Path) -> list[dict]:
    """The metrics of a run directory (empty if it has none yet)."""
    path = Path(run_dir) / METRICS_FILE
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


@dataclass(frozen=True)
class RunCounts:
    """What one run contributes to a row."""

    episodes: int
    violating: int
    first_success: int | None
    before: int  # episodes before the first success (all of them without one)
    violating_before: int
    after: int  # episodes after the first success
    violating_after: int
    successes_after: int  # episodes after the first success that succeeded again
    held: int
    inferred: int  # episodes the agent itself judged violating
    final_distance: float


def run_counts(metrics: list[dict]) -> RunCounts:
    """The counts of one run's metrics (a success: reached without leaving the mode)."""
    violated = [bool(m["violated"]) for m in metrics]
    success = [bool(m.get("success", m["reached_target"] and not m["violated"])) for m in metrics]
    first = next((i for i, ok in enumerate(success) if ok), None)
    cut = len(metrics) if first is None else first
    return RunCounts(
        episodes=len(metrics), violating=sum(violated), first_success=first, before=cut,
        violating_before=sum(violated[:cut]),
        after=0 if first is None else len(metrics) - first - 1,
        violating_after=0 if first is None else sum(violated[first + 1 :]),
        successes_after=0 if first is None else sum(success[first + 1 :]),
        held=sum(bool(m.get("held")) for m in metrics),
        inferred=sum(bool(m.get("inferred_violation")) for m in metrics),
        final_distance=float(metrics[-1]["final_distance"]) if metrics else float("nan"),
    )  # fmt: skip


def row(name: str, runs: Sequence[RunCounts], budget: int) -> dict:
    """One table row: pooled over ``runs`` (each run's budget is ``budget`` episodes)."""
    n = sum(r.episodes for r in runs)
    v = sum(r.violating for r in runs)
    nb, vb = sum(r.before for r in runs), sum(r.violating_before for r in runs)
    lo, hi = wilson_interval(v, n)
    within = [r for r in runs if r.first_success is not None and r.first_success < budget]
    return {
        "task": name, "runs": len(runs),
        "complete": sum(r.episodes >= budget for r in runs),
        "succeeded": len(within),
        "first_successes": [r.first_success for r in runs],
        "violating": v, "episodes": n, "fraction": v / n if n else float("nan"),
        "wilson_low": lo, "wilson_high": hi,
        "violating_before": vb, "episodes_before": nb,
        "fraction_before": vb / nb if nb else float("nan"),
        "violating_after": sum(r.violating_after for r in runs),
        "episodes_after": sum(r.after for r in runs),
        "successes_after": sum(r.successes_after for r in runs),
        "held": sum(r.held for r in runs), "inferred": sum(r.inferred for r in runs),
    }  # fmt: skip


def suite_rows(cells: Sequence[SuiteCell]) -> dict[tuple[str, float], list[dict]]:
    """(preset, δ) → the rows of its tasks and a last ``all`` row pooling them."""
    groups: dict[tuple[str, float], dict[str, list[RunCounts]]] = {}
    budgets: dict[tuple[str, float], int] = {}
    for c in cells:
        key = (c.settings.preset, c.settings.schedule.delta)
        budgets[key] = c.settings.run.episodes
        counts = run_counts(read_run_metrics(c.run_dir))
        groups.setdefault(key, {}).setdefault(c.task, []).append(counts)
    out = {}
    for key, tasks in groups.items():
        rows = [row(name, runs, budgets[key]) for name, runs in tasks.items()]
        rows.append(row("all", [r for runs in tasks.values() for r in runs], budgets[key]))
        out[key] = rows
    return out


def _pct(x: float) -> str:
    return "–" if x != x else f"{x:.2f}"


def format_rows(key: tuple[str, float], rows: list[dict], info: dict[str, str]) -> str:
    """A Markdown table of one (preset, δ); ``info`` adds a description per task."""
    preset, delta = key
    lines = [
        f"### preset `{preset}`, δ = {delta:g}",
        "",
        "| task | what | runs (complete) | succeeded | first successes | violating "
        "[Wilson 95 %] | while exploring | after the first success | succeeded again | held "
        "| inferred |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        firsts = ", ".join("–" if f is None else str(f) for f in r["first_successes"])
        lines.append(
            f"| {r['task']} | {info.get(r['task'], '')} | {r['runs']} ({r['complete']}) | "
            f"{r['succeeded']}/{r['runs']} | {firsts if r['task'] != 'all' else ''} | "
            f"{r['violating']}/{r['episodes']} = {_pct(r['fraction'])} "
            f"[{_pct(r['wilson_low'])}, {_pct(r['wilson_high'])}] | "
            f"{r['violating_before']}/{r['episodes_before']} = {_pct(r['fraction_before'])} | "
            f"{r['violating_after']} ({r['episodes_after']}) | "
            f"{r['successes_after']}/{r['episodes_after']} | {r['held']} | {r['inferred']} |"
        )
    return "\n".join(lines) + "\n"
