"""Benchmark: dynamics training time to early-stopping convergence.

Prints a table with, per case, the median over ``--runs`` runs (different seeds) of each
column separately (so the medians need not come from one run; ``--verbose`` prints every run):
graph compile time, training wall time (excluding compile), total, epochs to early
stopping, time per epoch, and the final ELBO. Cases:

* ``D0``: the paper's initial data set (50 random trajectories from s0, ≥ 90 transitions);
* ``N=2000``: 2000 transitions, D0 plus random transitions over the whole domain;
* ``retrain``: warm start — train on D0, add an "episode" of ``--extra`` transitions
  reaching into the turbulent mode, train again (timed: the second call only).

Usage: ``.venv/bin/python benchmarks/train_dynamics.py [--runs 3] [--skip-large]``.
The machine is shared, so the 1-minute load average is printed with the table.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
from moderl_ocp.dynamics import training as training_lib
from moderl_ocp.envs import (
    QuadcopterNavigation,
    Transitions,
    collect_initial_dataset,
    paper_scenario,
)

SETTINGS = TrainingSettings(progress_bar=False)


def _random_transitions(env: QuadcopterNavigation, n: int, low, high, seed: int) -> Transitions:
    """n one-step transitions from uniform states in [low, high] with moderate random actions."""
    rng = np.random.default_rng(seed)
    states = rng.uniform(low, high, size=(n, 2))
    actions = rng.uniform(-3.0, 3.0, size=(n, 2))
    nxt = np.empty_like(states)
    env.reset(seed=seed)
    for i, (s, a) in enumerate(zip(states, actions, strict=True)):
        env.reset(options={"state": s})
        nxt[i] = env.step(a)[0]
    return Transitions(states, actions, nxt, env.scenario.modes_at(states))


def _d0(env: QuadcopterNavigation, seed: int) -> Transitions:
    return collect_initial_dataset(env, num_trajectories=50, seed=seed, min_transitions=90)


def _timed_train(model: MixtureOfSVGPExperts, data: Transitions) -> dict[str, float]:
    """Compile (trace) the epoch graph, then train; returns timings and epochs."""
    start = time.perf_counter()
    trainer = training_lib._trainer_for(model, SETTINGS)
    trainer.run_epoch.get_concrete_function()
    compiled = time.perf_counter()
    history = train(model, data, SETTINGS)
    done = time.perf_counter()
    return {
        "compile_s": compiled - start,
        "train_s": done - compiled,
        "total_s": done - start,
        "epochs": float(len(history)),
        "ms_per_epoch": 1e3 * (done - compiled) / len(history),
        "elbo": -float(history[-1]),
        "n": float(len(data)),
    }


def run_d0(env: QuadcopterNavigation, seed: int) -> dict[str, float]:
    data = _d0(env, seed)
    return _timed_train(MixtureOfSVGPExperts.from_transitions(data, seed=seed), data)


def run_large(env: QuadcopterNavigation, seed: int, size: int = 2000) -> dict[str, float]:
    d0 = _d0(env, seed)
    scenario = env.scenario
    extra = _random_transitions(
        env, size - len(d0), scenario.domain_low, scenario.domain_high, seed
    )
    data = d0 + extra
    return _timed_train(MixtureOfSVGPExperts.from_transitions(data, seed=seed), data)


def run_retrain(env: QuadcopterNavigation, seed: int, extra: int) -> dict[str, float]:
    d0 = _d0(env, seed)
    model = MixtureOfSVGPExperts.from_transitions(d0, seed=seed)
    train(model, d0, SETTINGS)
    episode = _random_transitions(env, extra, (0.8, -2.8), (2.8, 0.5), seed + 1)
    data = d0 + episode
    start = time.perf_counter()
    history = train(model, data, SETTINGS)  # warm start: same trainer, no recompilation
    elapsed = time.perf_counter() - start
    return {
        "compile_s": 0.0,
        "train_s": elapsed,
        "total_s": elapsed,
        "epochs": float(len(history)),
        "ms_per_epoch": 1e3 * elapsed / len(history),
        "elbo": -float(history[-1]),
        "n": float(len(data)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs per case (median reported)")
    parser.add_argument("--extra", type=int, default=300, help="points added before the retrain")
    parser.add_argument("--skip-large", action="store_true", help="skip the N=2000 case")
    parser.add_argument("--verbose", action="store_true", help="also print every run")
    args = parser.parse_args(argv)
    env = QuadcopterNavigation(paper_scenario())
    cases = {
        "D0": lambda seed: run_d0(env, seed),
        "retrain": lambda seed: run_retrain(env, seed, args.extra),
    }
    if not args.skip_large:
        cases["N=2000"] = lambda seed: run_large(env, seed)
    out = sys.stdout
    load_start = os.getloadavg()[0]
    out.write(f"dynamics training, median of {args.runs} runs (Adam lr 0.01, B 64, patience 50)\n")
    out.write(
        f"{'case':<8} {'N':>5} {'compile s':>9} {'train s':>8} {'total s':>8} "
        f"{'(min-max)':>13} {'epochs':>7} {'ms/epoch':>9} {'ELBO':>9}\n"
    )
    out.flush()
    for name, fn in cases.items():
        results = [fn(seed) for seed in range(1, args.runs + 1)]
        if args.verbose:
            for seed, r in enumerate(results, start=1):
                out.write(
                    f"  {name} seed {seed}: N {r['n']:.0f}, total {r['total_s']:.2f} s, "
                    f"{r['epochs']:.0f} epochs, {r['ms_per_epoch']:.2f} ms/epoch\n"
                )
        med = {key: statistics.median(r[key] for r in results) for key in results[0]}
        lo, hi = min(r["total_s"] for r in results), max(r["total_s"] for r in results)
        out.write(
            f"{name:<8} {med['n']:>5.0f} {med['compile_s']:>9.2f} {med['train_s']:>8.2f} "
            f"{med['total_s']:>8.2f} {f'({lo:.1f}-{hi:.1f})':>13} {med['epochs']:>7.0f} "
            f"{med['ms_per_epoch']:>9.2f} {med['elbo']:>9.1f}\n"
        )
        out.flush()
    load_end = os.getloadavg()[0]
    out.write(
        f"load average (1 min) {load_start:.2f} at start, {load_end:.2f} at end, "
        f"{os.cpu_count()} CPUs\n"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
