"""Benchmark of the MPC step: real-time iterations (``scheme="rti"``) against the IPOPT
re-solve (``scheme="ipopt"``), in one process, as ratios to one forward rollout.

    PYTHONPATH=. .venv/bin/python benchmarks/mpc.py            # paper_full + 4-state (~3 min)
    PYTHONPATH=. .venv/bin/python benchmarks/mpc.py --only paper --seeds 3

Cases: ``models/paper_full`` (T = 15, Ds = 2, M_f = 50, M_h = 90; receding horizon, the
``MPC(problem, fns)`` default) for greedy_constrained and moderl (β = 1 and 10), and a
4-state point mass (``moderl_ocp/PointMass-v0``) trained inline on 300 random transitions
(few epochs; T = 20, shrinking horizon, greedy_constrained). Per case, closed-loop episodes
on the env from ``--seeds`` seeds (the first step of an episode, an IPOPT solve for both
schemes, is not counted); a warm-up episode first builds every Function.

Columns: the MPC step (median / p90 / max ms), its phases for RTI (the condensed QP; the
rollout = the uncertainty propagation of the new plan with the mean-step Jacobians, i.e.
the check and the next step's linearisation; the check itself; the IPOPT fallbacks), the
iterations (RTI: 1 SQP step), the ratio median step / one forward rollout (the model's
moment-matching step accumulated over T, mean and covariance), the closed-loop return and
the marked steps (plans that miss a level by more than 1e-3 under exact moment matching).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import moderl_ocp  # noqa: F401  (registers the environments)
from moderl_ocp.envs import POINT_MASS_ID, QuadcopterNavigation, Task, paper_scenario
from moderl_ocp.ocp import MPC, ModelFunctions, MPCSettings, OCPProblem, load_model
from moderl_ocp.testing.timing import median_seconds

ROOT = Path(__file__).resolve().parents[1]


def _row(*cells) -> None:
    print(" | ".join(str(c) for c in cells), flush=True)  # noqa: T201


def rollout_time(model: ModelFunctions, problem: OCPProblem, repeats: int = 200) -> float:
    """Median wall time (s) of one forward rollout of T moment-matched steps."""
    roll = model.step.mapaccum("bench_rollout", problem.horizon, 2, {})
    rng = np.random.default_rng(0)
    lo, hi = np.array(problem.action_low), np.array(problem.action_high)
    A = rng.uniform(lo, hi, size=(problem.horizon, problem.action_dim)).T * 0.3
    s0 = np.array(problem.start)
    zero = np.zeros((problem.state_dim, problem.state_dim))
    roll(s0, zero, A)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        roll(s0, zero, A)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def episodes(env, mpc: MPC, seeds: list[int], steps: int) -> dict:
    """Closed-loop episodes; the step records after each episode's first step."""
    records, returns, dist = [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        mpc.reset()
        total = 0.0
        for _ in range(steps):
            obs, r, term, trunc, _ = env.step(mpc(obs))
            total += float(r)
            if term or trunc:
                break
        records += mpc.steps[1:]
        returns.append(total)
    return {"steps": records, "return": float(np.mean(returns)), "dist": dist}


def _ms(x) -> str:
    return f"{1e3 * float(x):.1f}"


def report(name: str, scheme: str, out: dict, rollout_s: float, nx: int, T: int) -> None:
    steps = out["steps"]
    t = np.array([s.solve_time_s for s in steps])
    st = [s.result.stats for s in steps]

    def phase(key: str) -> str:
        v = np.array([d.get(key, 0.0) for d in st])
        return f"{_ms(np.median(v))}/{_ms(np.percentile(v, 90))}/{_ms(v.max())}"

    its = np.array([s.result.iterations for s in steps])
    fallbacks = sum(1 for d in st if d.get("fallback"))
    rti = scheme == "rti"
    _row(
        name, scheme, nx, T, len(steps),
        f"{_ms(np.median(t))}/{_ms(np.percentile(t, 90))}/{_ms(t.max())}",
        phase("t_qp_s") if rti else "-", phase("t_rollout_s") if rti else "-",
        phase("t_check_s") if rti else "-", f"{fallbacks}" if rti else "-",
        f"{np.median(its):.0f}/{its.max()} ({int((its > 1).sum())})" if rti else f"{np.median(its):.0f}",
        f"{np.median(t) / rollout_s:.1f}",
        f"{np.percentile(t, 90) / np.median(t):.2f}", f"{out['return']:.2f}",
        sum(s.marked for s in steps),
    )  # fmt: skip


HEADER = (
    "case", "scheme", "nx", "N", "steps", "step ms med/p90/max", "QP ms", "rollout+lin ms",
    "check ms", "fallbacks", "iters (RTI: med/max (steps > 1))", "step/rollout", "p90/med",
    "mean return", "marked",
)  # fmt: skip


def run_case(name, env, model, problem, settings, seeds, steps) -> None:
    rollout_s = rollout_time(model, problem)
    _row(f"\n# {name}: one forward rollout (T = {problem.horizon}) = {_ms(rollout_s)} ms")
    for scheme in ("ipopt", "rti"):
        mpc = MPC(problem, model, MPCSettings(scheme=scheme, **settings))
        episodes(env, mpc, [1000], steps)  # warm-up: builds every horizon's functions
        out = episodes(env, mpc, seeds, steps)
        report(name, scheme, out, rollout_s, problem.state_dim, problem.horizon)


def section_paper(seeds: list[int]) -> None:
    sc = paper_scenario()
    model = load_model(ROOT / "models" / "paper_full")
    env = QuadcopterNavigation(sc)
    _row(*HEADER)
    for strategy, beta in (("greedy_constrained", 0.0), ("moderl", 1.0), ("moderl", 10.0)):
        prob = OCPProblem.from_task(sc, strategy=strategy, beta=beta)
        run_case(f"paper_full {strategy} b={beta:g}", env, model, prob, {}, seeds, sc.horizon)


def point_mass_model(epochs: int) -> tuple[ModelFunctions, Task]:
    """A 4-state point-mass model trained inline (as in examples/own_system.py, shorter)."""
    from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
    from moderl_ocp.envs import Transitions
    from moderl_ocp.export import snapshot

    env = gym.make(POINT_MASS_ID)
    rng = np.random.default_rng(0)
    S, A, S2 = [], [], []
    for i in range(60):
        s0 = np.concatenate([rng.uniform(-2.5, 2.5, 2), rng.uniform(-0.5, 0.5, 2)])
        s, _ = env.reset(seed=i, options={"state": s0})
        for _ in range(5):
            a = rng.uniform(-1.0, 1.0, size=2)
            s2, _, term, trunc, _ = env.step(a)
            S.append(s), A.append(a), S2.append(s2)
            s = s2
            if term or trunc:
                break
    data = Transitions(np.array(S), np.array(A), np.array(S2))
    task = Task(
        name="reach", horizon=20, start=(0.0, -2.0, 0.0, 0.0), target=(0.0, 2.0, 0.0, 0.0),
        action_low=(-2.0, -2.0), action_high=(2.0, 2.0),
        domain_low=(-3.0,) * 4, domain_high=(3.0,) * 4,
        Q=(1.0, 1.0, 0.1, 0.1), R=(0.1, 0.1), H=(100.0, 100.0, 10.0, 10.0),
        state_names=("x", "y", "vx", "vy"),
    )  # fmt: skip
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_experts=2, num_inducing_experts=30, num_inducing_gating=30, seed=0
    )
    train(model, data, TrainingSettings(max_epochs=epochs, progress_bar=False))
    return ModelFunctions.from_snapshot(snapshot(model, scenario=task, data=data)), task


def section_point_mass(seeds: list[int], epochs: int) -> None:
    model, task = point_mass_model(epochs)
    env = gym.make(POINT_MASS_ID)
    prob = OCPProblem.from_task(
        task, strategy="greedy_constrained", delta=0.3, state_margin=0.1, state_backoff=1.0
    )
    _row(*HEADER)
    run_case(
        "point mass 4-state", env, model, prob, {"horizon_mode": "shrinking"}, seeds, task.horizon
    )


def _median_ms(fn, repeats: int = 200) -> float:
    return 1e3 * median_seconds(fn, repeats)


def _phase_cells(model: ModelFunctions, prob: OCPProblem) -> list[float]:
    from moderl_ocp.ocp import TrajectoryOptimizer
    from moderl_ocp.ocp.rti import RTIScheme, RTISettings

    opt = TrajectoryOptimizer(model, prob)
    res = opt.solve()
    s0, A = np.array(prob.start), res.actions
    T, ds, du = prob.horizon, prob.state_dim, prob.action_dim
    zero = np.zeros((ds, ds))
    roll = opt.model.step.mapaccum("r", T, 2, {})
    roll1 = opt.model.step.mapaccum("r1", T + 1, 2, {})
    A1 = np.vstack([A, A[-1:]]).T
    cells = [_median_ms(lambda: roll(s0, zero, A.T)), _median_ms(lambda: roll1(s0, zero, A1))]
    lev = np.full((1, T), prob.probability_level)
    for solver in ("daqp", "qpoases", "qrqp"):
        scheme = RTIScheme(RTISettings(qp_solver=solver))
        fns = scheme.functions(opt)
        scheme.start(opt, s0, res)
        if solver == "daqp":
            cells.append(_median_ms(lambda sc=scheme: sc.linearise(opt, s0, A)))
        U, M, jx, ju, spread, P, G = scheme._qp_inputs(T, ds, du, 0)
        args = (s0, U, M, jx, ju, spread, P, G, lev, prob.delta, np.array(prob.target),
                prob.beta, np.zeros(du * T), np.zeros(fns.n_rows))  # fmt: skip
        cells.append(_median_ms(lambda a=args, f=fns: f.qp_step(*a)))
    lin = scheme.linearise(opt, s0, A)
    cells.append(_median_ms(lambda: scheme._check(opt, lin, A, lev[0], prob.delta)))
    return cells


def section_phases() -> None:
    """The pieces of one RTI step on paper_full, each timed alone at a converged plan."""
    sc = paper_scenario()
    model = load_model(ROOT / "models" / "paper_full")
    _row("\n# phases of one RTI step, paper_full, T = 15, each alone (median ms)")
    _row("strategy", "rollout T", "rollout T+1 (uncertainty)", "linearise fn (+ Jacobians, "
         "probabilities and gradients)", "QP daqp", "QP qpoases", "QP qrqp", "check (numpy)")  # fmt: skip
    for strategy, beta in (("greedy_constrained", 0.0), ("moderl", 1.0)):
        prob = OCPProblem.from_task(sc, strategy=strategy, beta=beta)
        _row(strategy, *(f"{c:.2f}" for c in _phase_cells(model, prob)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("paper", "point_mass", "phases"), default=None)
    ap.add_argument("--seeds", type=int, default=3, help="closed-loop episodes per case")
    ap.add_argument("--epochs", type=int, default=300, help="training epochs of the 4-state model")
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    if args.only in (None, "phases"):
        section_phases()
    if args.only in (None, "paper"):
        section_paper(seeds)
    if args.only in (None, "point_mass"):
        section_point_mass(seeds, args.epochs)


if __name__ == "__main__":
    main()
