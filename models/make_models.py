"""Regenerate the committed model artifacts ``models/paper_d0`` and ``models/paper_full``.

    .venv/bin/python models/make_models.py            # both (a few minutes)
    .venv/bin/python models/make_models.py --only d0  # just one
    .venv/bin/python models/make_models.py --reexport # rewrite the exports, no retraining

* ``paper_d0``: trained on D0 alone (50 random trajectories from s0 inside S0 = s0 ± 1,
  ``collect_initial_dataset(QuadcopterNavigation(), seed=0)``), as at episode 0 of the paper.
* ``paper_full``: trained on D0 plus transitions from states sampled uniformly over the
  whole domain with uniformly random actions (``reset(options={"state": s})`` then
  ``step``), so the turbulent region is known and the target is reachable around it.

Each directory holds the export (``model.json``, ``*.casadi``, ``snapshot.npz/json``; the
C sources are not committed: ``moderl_ocp.export.compile_library(dir)`` generates them from
the ``.casadi`` files and compiles ``libmoderl_model.so``), the GPflow save (``dynamics/``) and ``pr_desired_mode.png``: a contour plot of
Pr(α = k* | s) (paper variant) with the true turbulent polygon. The agreement of
{Pr > 0.5} with the true operable set on a 61×61 grid is stored in ``metadata``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.envs import QuadcopterNavigation, Transitions, collect_initial_dataset
from moderl_ocp.envs.scenario import paper_scenario
from moderl_ocp.export import export_model, numeric, snapshot

HERE = Path(__file__).resolve().parent


def full_domain_transitions(num: int, seed: int) -> Transitions:
    """``num`` transitions from uniform states over the domain with uniform random actions."""
    env = QuadcopterNavigation()
    sc = env.scenario
    rng = np.random.default_rng(seed)
    states, actions, nexts, modes = [], [], [], []
    low, high = np.array(sc.domain_low), np.array(sc.domain_high)
    alow, ahigh = np.array(sc.action_low), np.array(sc.action_high)
    for i in range(num):
        s = rng.uniform(low, high)
        a = rng.uniform(alow, ahigh)
        obs, _ = env.reset(seed=seed * 1_000_003 + i, options={"state": s})
        nxt, _, _, _, info = env.step(a)
        states.append(obs)
        actions.append(info["clipped_action"])
        nexts.append(nxt)
        modes.append(sc.mode_at(obs))
    return Transitions(np.array(states), np.array(actions), np.array(nexts), np.array(modes))


def mode_agreement(snap, scenario, n: int = 61) -> tuple[float, np.ndarray, np.ndarray]:
    """Fraction of an n×n grid where {Pr(α = k*) > 0.5} equals the true desired-mode set."""
    xs = np.linspace(scenario.domain_low[0], scenario.domain_high[0], n)
    ys = np.linspace(scenario.domain_low[1], scenario.domain_high[1], n)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    m, v = numeric.predict(snap.gating, pts)
    from scipy.special import ndtr

    prob = ndtr(snap.gating_sign * m[:, 0] / np.sqrt(1 + v[:, 0])).reshape(X.shape)
    truth = (scenario.modes_at(pts) == snap.desired_mode).reshape(X.shape)
    return float(np.mean((prob > 0.5) == truth)), (X, Y), prob


def plot_mode(path: Path, grid, prob, scenario, data_states, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    X, Y = grid
    fig, ax = plt.subplots(figsize=(4.5, 4))
    cs = ax.contourf(X, Y, prob, levels=np.linspace(0, 1, 11), cmap="RdBu")
    ax.contour(X, Y, prob, levels=[0.7], colors="k", linewidths=1)
    fig.colorbar(cs, ax=ax, label="Pr(α = k* | s)")
    for region in scenario.regions:
        v = np.array(region.vertices + (region.vertices[0],))
        ax.plot(v[:, 0], v[:, 1], "r--", lw=1.5)
    ax.plot(data_states[:, 0], data_states[:, 1], "k.", ms=1.5, alpha=0.5)
    ax.plot(*scenario.start, "go")
    ax.plot(*scenario.target, "k*", ms=10)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def make(name: str, data: Transitions, seed: int, max_epochs: int) -> None:
    from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, save, train

    scenario = paper_scenario()
    out = HERE / name
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    # paper sizes (M_f = 50, M_h = 90), capped by the data size (D0 has ~75-90 transitions)
    model = MixtureOfSVGPExperts.from_transitions(
        data,
        num_inducing_experts=min(50, len(data)),
        num_inducing_gating=min(90, len(data)),
        seed=seed,
    )
    history = train(
        model, data, TrainingSettings(progress_bar=False, seed=seed, max_epochs=max_epochs)
    )
    train_s = time.perf_counter() - t0
    meta = {
        "name": name,
        "num_transitions": len(data),
        "epochs": len(history),
        "final_negative_elbo": float(history[-1]),
        "train_seconds": round(train_s, 1),
        "seed": seed,
    }
    snap = snapshot(model, scenario=scenario, metadata=meta, data=data)
    agreement, grid, prob = mode_agreement(snap, scenario)
    meta["mode_agreement_grid61"] = agreement
    snap = snapshot(model, scenario=scenario, metadata=meta, data=data)
    export_model(snap, out, c_code=False)  # C is generated on demand (compile_library)
    save(model, out / "dynamics")
    plot_mode(
        out / "pr_desired_mode.png",
        grid,
        prob,
        scenario,
        data.states,
        f"{name}: N={len(data)}, agreement {agreement:.2f}",
    )
    print(  # noqa: T201 (script output)
        f"{name}: {len(data)} transitions, {len(history)} epochs, {train_s:.0f} s, "
        f"k*={snap.desired_mode}, noise={[e.likelihood_variance.round(4).tolist() for e in snap.experts]}, "
        f"mode agreement {agreement:.3f}"
    )


def reexport(name: str, data: Transitions) -> None:
    """Rewrite the export of ``models/<name>`` from its saved snapshot, without retraining.

    The snapshot arrays are reused bit for bit; the GPflow save (``dynamics/``) supplies
    which parameters were trained, and the regenerated training data (the same seeds as
    :func:`make`) its size and bounding box. ``dynamics/`` and the picture are kept.
    """
    from dataclasses import replace

    from moderl_ocp.dynamics import load
    from moderl_ocp.export import load_snapshot
    from moderl_ocp.export.from_gpflow import parameter_record, training_data_record

    out = HERE / name
    snap = load_snapshot(out)
    if snap.metadata.get("num_transitions") != len(data):
        raise ValueError(
            f"{name}: the regenerated data has {len(data)} transitions but the model was "
            f"trained on {snap.metadata.get('num_transitions')}"
        )
    meta = {
        **snap.metadata,
        "parameters": parameter_record(load(out / "dynamics")),
        "training_data": training_data_record(data),
    }
    keep = {p.name: p for p in (out / "dynamics", out / "pr_desired_mode.png")}
    stash = HERE / f".{name}.keep"
    stash.mkdir()
    for p in keep.values():
        p.rename(stash / p.name)
    try:
        export_model(replace(snap, metadata=meta), out, c_code=False, overwrite=True)
    finally:
        for n in keep:
            (stash / n).rename(out / n)
        stash.rmdir()
    print(f"{name}: re-exported ({len(data)} transitions)")  # noqa: T201


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("d0", "full"), default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-full", type=int, default=800, help="domain-wide transitions")
    parser.add_argument("--max-epochs", type=int, default=5000)
    parser.add_argument(
        "--reexport", action="store_true", help="rewrite the exports from the saved models"
    )
    args = parser.parse_args(argv)
    d0 = collect_initial_dataset(QuadcopterNavigation(), seed=args.seed)
    if args.only in (None, "d0"):
        if args.reexport:
            reexport("paper_d0", d0)
        else:
            make("paper_d0", d0, args.seed, args.max_epochs)
    if args.only in (None, "full"):
        data = d0 + full_domain_transitions(args.num_full, args.seed + 1)
        if args.reexport:
            reexport("paper_full", data)
        else:
            make("paper_full", data, args.seed, args.max_epochs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
