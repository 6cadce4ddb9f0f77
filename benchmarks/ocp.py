"""Benchmark of the trajectory optimiser: prints tables (medians of --repeats runs).

    .venv/bin/python benchmarks/ocp.py               # everything (~10-15 min on 2 cores)
    .venv/bin/python benchmarks/ocp.py --only paper  # one section: paper|formulation|scaling|slsqp

Sections:
* paper: paper sizes (models/paper_d0, T = 15, M_f = 50, M_h = 90), cold solves (fresh
  optimizer + §5.1 warm start) per strategy, and warm-started MPC steps (models/paper_full,
  shrinking horizon, one closed-loop episode per repeat).
  With ``--d0-models DIR ...`` (e.g. ``runs/<sweep>/*/snapshots/ep_000``, the episode-0
  models of a sweep) it also prints the moderl cold solve on each, with the scenario's
  state back-off and with the bare domain bound.
* formulation: single vs multiple shooting × limited-memory vs exact Hessian.
* scaling: T ∈ {10, 15, 30, 60} on paper_d0; M_f ∈ {50, 100, 200} on synthetic snapshots
  (moderl_ocp.testing.models.synthetic_snapshot: closed-form optimal q(u) for fixed
  hyperparameters on the paper's D0, M_h = 90) — the real models have M_f = 50 only.
* slsqp: SciPy SLSQP on the same NLP through the same CasADi functions (exact gradients
  and constraint Jacobians from CasADi AD), from the same initial guess as IPOPT.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from moderl_ocp.envs import QuadcopterNavigation, paper_scenario
from moderl_ocp.ocp import (
    MPC,
    ModelFunctions,
    MPCSettings,
    OCPProblem,
    SolverSettings,
    TrajectoryOptimizer,
    load_model,
)
from moderl_ocp.ocp.warm_start import fake_target_guess

ROOT = Path(__file__).resolve().parents[1]
SC = paper_scenario()
BETA = {"greedy": 0.0, "greedy_constrained": 0.0, "moderl": 10.0, "myopic": 10.0, "aleatoric": 10.0}


def _row(*cells) -> None:
    print(" | ".join(str(c) for c in cells), flush=True)  # noqa: T201


def _cold(model, strategy, repeats, settings=None, horizon=15):
    prob = OCPProblem.from_task(SC, strategy=strategy, beta=BETA[strategy], horizon=horizon)
    times, its, viols, objs, statuses = [], [], [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        opt = TrajectoryOptimizer(model, prob, settings)
        res = opt.solve()
        times.append(time.perf_counter() - t0)
        its.append(res.iterations)
        viols.append(res.max_violation)
        objs.append(res.objective)
        statuses.append(res.status)
    return {
        "time": statistics.median(times),
        "iters": statistics.median(its),
        "viol": max(viols),
        "obj": statistics.median(objs),
        "status": max(set(statuses), key=statuses.count),
        "ws": res.stats.get("warm_start_times_s", []),
        "build": opt.build_time_s,
        "result": res,
    }


def section_d0_models(dirs: list[str]) -> None:
    """moderl cold solves (one each) on several D0 models: back-off vs bare domain bound."""
    _row("\n## moderl cold solve on D0 models (one solve each; seconds / final-solve iters)")
    _row("model", "back-off m=0.1, z=2", "bare bound m=0, z=0")
    columns: dict[str, list[float]] = {"backoff": [], "bare": []}
    for d in dirs:
        model = load_model(d)
        cells = []
        for name, margin, z in (("backoff", 0.1, 2.0), ("bare", 0.0, 0.0)):
            prob = OCPProblem.from_task(SC, strategy="moderl", beta=BETA["moderl"],
                                            state_margin=margin, state_backoff=z,
                                            desired_mode=model.desired_mode)  # fmt: skip
            t0 = time.perf_counter()
            res = TrajectoryOptimizer(model, prob).solve()
            elapsed = time.perf_counter() - t0
            columns[name].append(elapsed)
            cells.append(f"{elapsed:.2f} / {res.iterations}" + ("" if res.success else " failed"))
        _row(d, *cells)
    _row("median", *(f"{statistics.median(v):.2f}" for v in columns.values()))


def section_paper(repeats: int) -> None:
    model = load_model(ROOT / "models" / "paper_d0")
    _row("\n## paper sizes, models/paper_d0, T=15 (cold = build + §5.1 warm start + solve)")
    _row(
        "strategy",
        "median cold s",
        "final-solve iters",
        "warm-start s",
        "max viol",
        "objective",
        "status",
    )
    for strategy in ("greedy", "greedy_constrained", "moderl", "myopic", "aleatoric"):
        r = _cold(model, strategy, repeats)
        _row(strategy, f"{r['time']:.3f}", r["iters"], f"{sum(r['ws']):.3f}", f"{r['viol']:.1e}",
             f"{r['obj']:.2f}", r["status"])  # fmt: skip
    full = load_model(ROOT / "models" / "paper_full")
    _row("\n## warm-started MPC steps, models/paper_full, shrinking horizon from T=15")
    _row("strategy", "beta", "multiplier warm start", "median step s", "p90 step s", "median iters",
         "episodes reaching target (<= 0.25)")  # fmt: skip
    env = QuadcopterNavigation(SC)
    cases = [("greedy_constrained", 0.0, False), ("greedy_constrained", 0.0, True),
             ("moderl", 10.0, True), ("moderl", 1.0, True)]  # fmt: skip
    for strategy, beta, wsm in cases:
        prob = OCPProblem.from_task(SC, strategy=strategy, beta=beta)
        first = TrajectoryOptimizer(full, prob).solve()
        settings = MPCSettings(horizon_mode="shrinking", warm_start_multipliers=wsm)
        mpc = MPC(prob, full, settings)
        times, its, ok = [], [], 0
        for seed in range(repeats):
            obs, _ = env.reset(seed=seed)
            mpc.reset(plan=first)
            while True:
                obs, _, term, trunc, _ = env.step(mpc(obs))
                if term or trunc:
                    break
            times += mpc.solve_times[1:].tolist()  # step 0 re-solves the given plan
            its += mpc.iterations[1:].tolist()
            ok += int(np.linalg.norm(obs - np.array(SC.target)) <= 0.25)
        _row(strategy, beta, wsm, f"{np.median(times):.3f}", f"{np.percentile(times, 90):.3f}",
             np.median(its), f"{ok}/{repeats}")  # fmt: skip


def section_formulation(repeats: int) -> None:
    model = load_model(ROOT / "models" / "paper_d0")
    _row("\n## formulation, models/paper_d0, T=15 (median cold s / final-solve iters)")
    _row("transcription", "hessian", "derivatives", "greedy_constrained", "moderl")
    configs = [("single", "limited-memory", "cached"), ("single", "limited-memory", "casadi"),
               ("single", "exact", "casadi"), ("multiple", "limited-memory", "casadi"),
               ("multiple", "exact", "casadi")]  # fmt: skip
    for tr, hess, der in configs:
        st = SolverSettings(transcription=tr, hessian=hess, derivatives=der)
        cells = []
        for strategy in ("greedy_constrained", "moderl"):
            r = _cold(model, strategy, repeats, st)
            cells.append(f"{r['time']:.2f} s / {r['iters']} it ({r['status']}, obj {r['obj']:.1f})")
        _row(tr, hess, der, *cells)


def section_scaling(repeats: int) -> None:
    from moderl_ocp.testing.models import synthetic_snapshot

    model = load_model(ROOT / "models" / "paper_d0")
    _row("\n## horizon scaling, models/paper_d0 (median cold s / final-solve iters / build s)")
    _row("T", "greedy_constrained", "moderl")
    for T in (10, 15, 30, 60):
        cells = []
        for strategy in ("greedy_constrained", "moderl"):
            r = _cold(model, strategy, repeats, horizon=T)
            cells.append(
                f"{r['time']:.2f} s / {r['iters']} it / {r['build']:.2f} s ({r['status']})"
            )
        _row(T, *cells)
    _row("\n## inducing-point scaling, synthetic snapshots (M_h = 90, T = 15)")
    _row("M_f", "step eval ms", "step jacobian ms", "greedy_constrained", "moderl")
    for M in (50, 100, 200):
        fns = ModelFunctions.from_snapshot(synthetic_snapshot(num_inducing=M))
        args = [np.array([2.0, -2.5]), 1e-3 * np.eye(2), np.array([0.0, 2.0])]
        ev = _time(lambda f=fns.step, x=args: f(*x), 100)
        jac = fns.step.jacobian()
        jv = _time(lambda j=jac, x=args: j(*x, np.zeros(2), np.zeros((2, 2))), 20)
        cells = []
        for strategy in ("greedy_constrained", "moderl"):
            r = _cold(fns, strategy, repeats)
            cells.append(f"{r['time']:.2f} s / {r['iters']} it ({r['status']})")
        _row(M, f"{ev * 1e3:.3f}", f"{jv * 1e3:.3f}", *cells)


def _time(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def slsqp_solve(opt: TrajectoryOptimizer, guess: np.ndarray, beta: float, level: float):
    """SciPy SLSQP on the optimizer's NLP (same CasADi functions, exact derivatives)."""
    prob = opt.problem
    T, du = prob.horizon, prob.action_dim
    a = ca.MX.sym("a", du * T)
    A = ca.reshape(a, du, T)
    s0, tg = np.array(prob.start), np.array(prob.target)
    out = opt._evaluate(s0, tg, A)
    f = opt.objective_scale * (out[3] - beta * out[4])
    g = ca.vec(out[2][1:]) - level
    F = ca.Function("f", [a], [f, ca.gradient(f, a)])
    G = ca.Function("g", [a], [g, ca.jacobian(g, a)])
    cons = []
    if prob.constrained:
        cons = [{"type": "ineq", "fun": lambda x: np.array(G(x)[0]).ravel(),
                 "jac": lambda x: np.array(G(x)[1])}]  # fmt: skip
    bounds = list(zip(np.tile(prob.action_low, T), np.tile(prob.action_high, T), strict=True))
    t0 = time.perf_counter()
    res = minimize(lambda x: float(F(x)[0]), guess.ravel(),
                   jac=lambda x: np.array(F(x)[1]).ravel(), bounds=bounds, constraints=cons,
                   method="SLSQP", options={"maxiter": 500, "ftol": 1e-9})  # fmt: skip
    elapsed = time.perf_counter() - t0
    actions = res.x.reshape(T, du)
    ev = opt.evaluate(actions)
    viol = max(0.0, float(np.max(level - ev["mode_probs"][1:]))) if prob.constrained else 0.0
    return elapsed, res.nit, ev["cost"] - beta * ev["entropy"], viol, res.message


def section_slsqp(repeats: int) -> None:
    model = load_model(ROOT / "models" / "paper_d0")
    _row(
        "\n## IPOPT vs SciPy SLSQP, same NLP and CasADi functions, same initial guess (paper_d0, T=15)"
    )
    _row("strategy", "IPOPT s / it / obj / viol", "SLSQP s / it / obj / viol", "SLSQP/IPOPT time")
    for strategy in ("greedy_constrained", "moderl"):
        # no state bounds: slsqp_solve poses the mode constraint and the action box only
        prob = OCPProblem.from_task(SC, strategy=strategy, beta=BETA[strategy],
                                        state_low=None, state_high=None)  # fmt: skip
        opt = TrajectoryOptimizer(model, prob)
        guess = opt.solve().stats  # builds everything once
        ipo, sl = [], []
        for _ in range(repeats):
            opt.reset()
            first = opt.solve()
            # the §5.1 guess, recomputed, is the common starting point
            timings: list[float] = []
            level = np.full(prob.horizon, prob.probability_level)
            g, _ = fake_target_guess(opt._guess_context(), np.array(prob.start),
                                     np.array(prob.target), level, timings)  # fmt: skip
            t0 = time.perf_counter()
            r = opt.solve(initial_guess=g)
            ipo.append((time.perf_counter() - t0, r.iterations, r.objective, r.max_violation))
            sl.append(slsqp_solve(opt, g, prob.beta, prob.probability_level))
        del guess, first
        mi = [statistics.median(x[i] for x in ipo) for i in range(3)] + [max(x[3] for x in ipo)]
        ms = [statistics.median(x[i] for x in sl) for i in range(3)] + [max(x[3] for x in sl)]
        _row(strategy, f"{mi[0]:.3f} / {mi[1]} / {mi[2]:.2f} / {mi[3]:.1e}",
             f"{ms[0]:.3f} / {ms[1]} / {ms[2]:.2f} / {ms[3]:.1e}", f"{ms[0] / mi[0]:.2f}x")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--only", choices=("paper", "formulation", "scaling", "slsqp"), default=None
    )
    parser.add_argument(
        "--d0-models", nargs="+", default=[], metavar="DIR",
        help="also time moderl cold solves on these D0 models (with the paper section)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.d0_models and args.only not in (None, "paper"):
        parser.error(f"--d0-models belongs to the paper section; got --only {args.only}")
    sections = {"paper": section_paper, "formulation": section_formulation,
                "slsqp": section_slsqp, "scaling": section_scaling}  # fmt: skip
    for name, fn in sections.items():
        if args.only in (None, name):
            fn(args.repeats)
            if name == "paper" and args.d0_models:
                section_d0_models(args.d0_models)


if __name__ == "__main__":
    main()
