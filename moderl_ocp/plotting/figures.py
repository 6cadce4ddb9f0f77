"""Paper-style figures: Fig. 2 (episodes), Fig. 3 (strategies), Fig. 4 (entropies), Fig. 5/8."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from moderl_ocp.envs.projection import Projection
from moderl_ocp.envs.render import draw_scenario
from moderl_ocp.envs.scenario import Scenario
from moderl_ocp.plotting.maps import gating_maps


def _maps(snapshot, scenario, resolution: int = 80):
    """Gating maps on the task's plane (the state plane when Ds = 2)."""
    proj = Projection.of(scenario)
    embed = None if len(scenario.start) == 2 else proj.embed
    return gating_maps(snapshot, proj.low, proj.high, resolution, embed=embed)


def _plane(scenario, means, covs, states):
    """``means``, ``covs`` and ``states`` on the task's plane."""
    proj = Projection.of(scenario)
    means = None if means is None else proj.points(np.asarray(means))
    covs = None if covs is None else proj.covariances(np.asarray(covs))
    states = None if states is None else proj.points(np.asarray(states))
    return means, covs, states


def _subplots(*args, figsize, **kwargs):
    """Like pyplot's subplots, without pyplot: no backend is chosen, the user's stays."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def save_figure(fig, stem: str | Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf``; returns both paths and closes the figure."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(paths[0], dpi=130, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    return paths


def _ellipse(ax, mean, cov, n_std: float = 2.0, **kw) -> None:
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.maximum(vals, 0.0)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    width, height = 2 * n_std * np.sqrt(vals[1]), 2 * n_std * np.sqrt(vals[0])
    ax.add_patch(Ellipse(mean, width, height, angle=angle, fill=False, **kw))


def draw_mode_probability(ax, snapshot, scenario: Scenario, delta: float, resolution: int = 80):
    """Contours of Pr(α = k* | s) and the 1 − δ level set (black line); returns the mappable."""
    maps = _maps(snapshot, scenario, resolution)
    cs = ax.contourf(
        maps.x, maps.y, maps.mode_prob, levels=np.linspace(0, 1, 11), cmap="coolwarm_r", alpha=0.75
    )
    ax.contour(maps.x, maps.y, maps.mode_prob, levels=[1 - delta], colors="black", linewidths=1.8)
    return cs


def draw_plan(
    ax, means, covs, states=None, label_pred="predicted (GP)", label_exec="executed"
) -> None:
    """Predicted mean trajectory with 2σ ellipses (magenta) and the executed one (cyan)."""
    means = np.asarray(means)
    ax.plot(means[:, 0], means[:, 1], "-o", color="magenta", markersize=3, label=label_pred)
    if covs is not None:
        for m, c in zip(means, np.asarray(covs), strict=True):
            _ellipse(ax, m, c, edgecolor="magenta", linewidth=0.7, alpha=0.7)
    if states is not None:
        states = np.asarray(states)
        ax.plot(states[:, 0], states[:, 1], "-o", color="cyan", markersize=3, label=label_exec)


def plot_episode_panels(
    run_dir: str | Path, episodes: Sequence[int] | None = None, max_panels: int = 4
):
    """Paper Fig. 2: for chosen episodes, mode-probability contours, the δ level set, the
    GP-predicted trajectory (mean and 2σ ellipses), the executed one and the true region."""
    from moderl_ocp import runfiles
    from moderl_ocp.runfiles import read_metrics, run_task

    run_dir = Path(run_dir)
    metrics = read_metrics(run_dir)
    if not metrics:
        raise ValueError(f"{run_dir} has no completed episodes to plot")
    settings = runfiles.read_json(run_dir / runfiles.SETTINGS_FILE)
    scenario, spec = run_task(run_dir, runfiles.setting(settings, "run", "scenario"))
    world = None if spec is None else spec.world
    n = len(metrics)
    if episodes is None:
        episodes = sorted(
            set(np.linspace(0, n - 1, min(max_panels, n)).round().astype(int).tolist())
        )
    bad = [e for e in episodes if not 0 <= e < n]
    if bad:
        raise ValueError(f"episodes {bad} are not among the run's completed episodes 0..{n - 1}")
    fig, axes = _subplots(1, len(episodes), figsize=(4.2 * len(episodes), 4.4), squeeze=False)
    state = run_dir / runfiles.CHECKPOINT / runfiles.STATE_FILE
    marks = np.asarray(runfiles.read_json(state).get("marks", []) if state.exists() else [])
    marks = marks.reshape(-1, len(scenario.start)) if marks.size else np.zeros((0, 2))
    cs = None
    for ax, ep in zip(axes[0], episodes, strict=True):
        snap = runfiles.read_snapshot(runfiles.snapshot_dir(run_dir, ep))
        data = runfiles.read_npz(runfiles.episode_file(run_dir, ep))
        m = metrics[ep]
        # the per-step level: 1 − δ, or 1 − δ/T with risk="joint"
        delta_t = (
            m["delta"] / scenario.horizon
            if runfiles.setting(settings, "plan", "risk") == "joint"
            else m["delta"]
        )
        cs = draw_mode_probability(ax, snap, scenario, delta_t)
        draw_scenario(ax, scenario, initial_region=False, world=world)
        draw_plan(ax, *_plane(scenario, data["pred_means"], data["pred_covs"], data["states"]))
        planned = marks[: int(m.get("marks", 0))]  # the marks the episode planned with
        if len(planned):
            planned = Projection.of(scenario).points(planned)
            ax.plot(planned[:, 0], planned[:, 1], "kx", markersize=6, label="violation marks")
        ax.set_title(
            f"episode {ep}: return {m['return']:.0f}" + (" (violated)" if m["violated"] else ""),
            fontsize=9,
        )
    axes[0][0].legend(loc="lower left", fontsize=6)
    fig.colorbar(cs, ax=axes[0].tolist(), shrink=0.8, label=r"$\Pr(\alpha=k^*\mid s)$")
    return fig


def plot_strategy_comparison(
    snapshot, scenario: Scenario, plans: Mapping[str, object], delta: float
):
    """Paper Fig. 3: each strategy's predicted trajectory over the gating variance V[h(s)].

    ``plans`` maps a strategy name to an object with ``means`` (T+1, Ds) and ``covariances``.
    """
    maps = _maps(snapshot, scenario)
    fig, axes = _subplots(1, len(plans), figsize=(4.2 * len(plans), 4.4), squeeze=False)
    im = None
    for ax, (name, plan) in zip(axes[0], plans.items(), strict=True):
        im = ax.contourf(maps.x, maps.y, maps.h_var, levels=20, cmap="viridis")
        ax.contour(
            maps.x, maps.y, maps.mode_prob, levels=[1 - delta], colors="black", linewidths=1.5
        )
        draw_scenario(ax, scenario, initial_region=False, label_regions=False)
        draw_plan(ax, *_plane(scenario, plan.means, plan.covariances, None)[:2])
        ax.set_title(name, fontsize=10)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label=r"$\mathbb{V}[h_{k^*}(s)]$")
    return fig


def plot_entropy_maps(
    snapshot, scenario: Scenario, observed_states: np.ndarray | None = None, world=None
):
    """Paper Fig. 4: aleatoric (mode indicator) against epistemic (gating function) entropy
    (on the task's plane when Ds ≠ 2; ``world`` draws a Task's regions)."""
    maps = _maps(snapshot, scenario)
    if observed_states is not None:
        observed_states = Projection.of(scenario).points(np.asarray(observed_states))
    fig, axes = _subplots(1, 2, figsize=(9, 4.4))
    for ax, field_, title in (
        (axes[0], maps.aleatoric_entropy, r"aleatoric: $\mathcal{H}[\alpha \mid s]$"),
        (axes[1], maps.epistemic_entropy, r"epistemic: $\mathcal{H}[h_{k^*}(s) \mid s]$"),
    ):
        im = ax.contourf(maps.x, maps.y, field_, levels=20, cmap="Reds")
        fig.colorbar(im, ax=ax, shrink=0.8)
        draw_scenario(ax, scenario, initial_region=False, label_regions=False, world=world)
        if observed_states is not None and len(observed_states):
            ax.plot(observed_states[:, 0], observed_states[:, 1], "kx", markersize=3, alpha=0.6)
        ax.set_title(title, fontsize=10)
    return fig


def _mean_ci(curves: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    length = max(len(c) for c in curves)
    arr = np.full((len(curves), length), np.nan)
    for i, c in enumerate(curves):
        arr[i, : len(c)] = c
        arr[i, len(c) :] = c[-1] if len(c) else np.nan  # a run that stopped early stays solved
    mean = np.nanmean(arr, axis=0)
    n = np.sum(~np.isnan(arr), axis=0)
    sem = (
        np.nanstd(arr, axis=0, ddof=1) / np.sqrt(np.maximum(n, 1))
        if len(curves) > 1
        else np.zeros(length)
    )
    sem = np.nan_to_num(sem)
    return np.arange(length), mean, 1.96 * sem


def _label_symlog_axis(ax) -> None:
    """Readable ticks (1, 2, 5 × 10^k, both signs) on a symlog axis, which by default labels
    only whole decades — one label when returns span -3000 to -300."""
    low, high = ax.get_ylim()
    mags = np.concatenate([[1.0, 2.0, 5.0] * 10.0 ** np.array([k] * 3) for k in range(0, 7)])
    ticks = np.unique(np.concatenate([-mags, [0.0], mags]))
    ticks = ticks[(ticks >= low) & (ticks <= high)]
    if ticks.size >= 2:
        ax.set_yticks(ticks)
        ax.set_yticklabels([f"{t:,.0f}" for t in ticks])
        ax.minorticks_off()


def plot_training_curves(groups: Mapping[str, Sequence[Sequence[dict]]]):
    """Paper Fig. 5 and Fig. 8: return and accumulated violating episodes against episode,
    mean and 95 % interval over seeds. ``groups`` maps a label (e.g. "δ=0.3") to a list of
    runs, each a list of per-episode metric dicts. Returns (fig_return, fig_violations)."""
    fig_r, ax_r = _subplots(figsize=(6, 4))
    fig_v, ax_v = _subplots(figsize=(6, 4))
    for label, runs in groups.items():
        runs = [r for r in runs if len(r)]
        if not runs:
            continue
        returns = [np.array([m["return"] for m in r]) for r in runs]
        violations = [np.cumsum([bool(m["violated"]) for m in r]).astype(float) for r in runs]
        for ax, curves in ((ax_r, returns), (ax_v, violations)):
            x, mean, ci = _mean_ci(curves)
            (line,) = ax.plot(x, mean, label=f"{label} (n={len(runs)})")
            ax.fill_between(x, mean - ci, mean + ci, color=line.get_color(), alpha=0.2)
    ax_r.set_xlabel("episode i")
    ax_r.set_ylabel("episode return")
    ax_r.set_yscale("symlog")
    _label_symlog_axis(ax_r)
    ax_r.legend(fontsize=8)
    ax_r.set_title("Training curves (mean, 95% interval)")
    ax_v.set_xlabel("episode i")
    ax_v.set_ylabel(r"accumulated violating episodes $N^\alpha_i$")
    ax_v.legend(fontsize=8)
    ax_v.set_title("Constraint violations")
    return fig_r, fig_v


def plot_run(run_dir: str | Path, episodes: Sequence[int] | None = None) -> list[Path]:
    """All figures of one run into ``run_dir/figures``; returns the written paths."""
    from moderl_ocp import runfiles
    from moderl_ocp.runfiles import read_metrics, run_task

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        what = "is not a directory" if run_dir.exists() else "does not exist"
        raise ValueError(f"run directory {run_dir} {what}: give a directory written by `run`")
    out = run_dir / runfiles.FIGURES_DIR
    metrics = read_metrics(run_dir)
    written = save_figure(plot_episode_panels(run_dir, episodes), out / "fig2_episodes")
    fig_r, fig_v = plot_training_curves({run_dir.name: [metrics]})
    written += save_figure(fig_r, out / "fig5_returns")
    written += save_figure(fig_v, out / "fig8_violations")
    settings = runfiles.read_json(run_dir / runfiles.SETTINGS_FILE)
    scenario, spec = run_task(run_dir, runfiles.setting(settings, "run", "scenario"))
    last = len(metrics) - 1
    snap = runfiles.read_snapshot(runfiles.snapshot_dir(run_dir, last))
    ckpt = run_dir / runfiles.CHECKPOINT / runfiles.DATA_FILE
    states = runfiles.read_transitions(ckpt).states if ckpt.exists() else None
    written += save_figure(
        plot_entropy_maps(snap, scenario, states, None if spec is None else spec.world),
        out / "fig4_entropies",
    )
    return written
