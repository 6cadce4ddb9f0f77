"""How solve cost grows with horizon, inducing points and state dimension.

    .venv/bin/python benchmarks/scaling.py                 # the whole table (~30-60 min loaded)
    .venv/bin/python benchmarks/scaling.py --quick         # T <= 60, M_f <= 200, 1 repeat
    .venv/bin/python benchmarks/scaling.py --old-max-horizon 60   # skip today's path above T=60
    .venv/bin/python benchmarks/scaling.py --only horizon --option multiple --repeats 5
                                                  # + a third column: an optional transcription

One table, one run: every row solves the same problem cold (a fresh optimizer, the §5.1
warm start, the solve) with the previous default (``SolverSettings(derivatives="cached",
warm_start_tol=None)``: single shooting, one forward-mode Jacobian through the whole
rollout, the warm start at full tolerance) and with the new default (``SolverSettings()``:
``transcription="auto"``, multiple shooting from T = 30 for Ds ≤ 2, single shooting below),
interleaved, and prints medians of ``--repeats`` runs of wall time, CPU time of this
process (the machine is shared: wall time is inflated by other jobs, CPU time much less),
final-solve iterations and the objective of both plans. "ratio" = old wall / new wall.
``--option NAME`` adds a third configuration from ``OPTIONS`` (``multiple``: sparse multiple
shooting everywhere, ``SolverSettings(transcription="multiple")``; ``single``: single
shooting everywhere, the default before the automatic choice), interleaved as well, with
its CPU time relative to the new default ("cpu new/option") and its objective.

Rows:
* horizon: T ∈ {15, 30, 60, 120} on models/paper_d0 (M_f = 50, M_h = 90), greedy_constrained
  and moderl (β = 10), the paper scenario's back-off.
* inducing: M_f ∈ {50, 100, 200, 400} per expert on synthetic snapshots
  (moderl_ocp.testing.models.synthetic_snapshot: closed-form optimal q(u) on the paper's D0,
  M_h = 90), T = 15, greedy_constrained.
* state: the point mass with a hidden high-drag disc (moderl_ocp.testing.models.point_mass_*:
  600 random transitions, closed-form snapshot, M_f = 50, M_h = 90), Ds = 4 / Du = 2 and
  Ds = 6 / Du = 3, T = 20, greedy_constrained; plus its MPC step (receding, T = 20).
* mpc: warm-started MPC steps at paper sizes (models/paper_full, shrinking horizon from
  T = 15, one closed-loop episode of the paper env per repeat): median / p90 / max.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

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
from moderl_ocp.testing.models import (
    point_mass_problem,
    point_mass_snapshot,
    synthetic_snapshot,
)

ROOT = Path(__file__).resolve().parents[1]
SC = paper_scenario()
OLD = SolverSettings(derivatives="cached", warm_start_tol=None)
NEW = SolverSettings()
#: optional third configurations (``--option``)
OPTIONS = {
    "multiple": SolverSettings(transcription="multiple"),
    "single": SolverSettings(transcription="single"),
}


def _row(*cells) -> None:
    print(" | ".join(str(c) for c in cells), flush=True)  # noqa: T201


def _cold(model: ModelFunctions, prob: OCPProblem, settings: SolverSettings) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    res = TrajectoryOptimizer(model, prob, settings).solve()
    return {
        "wall": time.perf_counter() - t0,
        "cpu": time.process_time() - c0,
        "iters": res.iterations,
        "obj": res.objective,
        "viol": res.max_violation,
        "final": float(np.linalg.norm(res.means[-1] - np.array(prob.target))),
        "ok": res.success,
    }


def _compare(label: str, size: str, model, prob, repeats: int, run_old: bool, target: str,
             option: str | None = None):  # fmt: skip
    configs = {"old": OLD, "new": NEW} if run_old else {"new": NEW}
    if option is not None:
        configs["option"] = OPTIONS[option]
    runs: dict[str, list[dict]] = {"old": [], "new": [], "option": []}
    for _ in range(repeats):  # interleaved, so all see the same load
        for name, settings in configs.items():
            runs[name].append(_cold(model, prob, settings))

    def med(name: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[name])

    def cell(name: str) -> str:
        if not runs[name]:
            return "skipped"
        ok = "" if all(r["ok"] for r in runs[name]) else " (!)"
        return (
            f"{med(name, 'wall'):.2f} s / {med(name, 'cpu'):.2f} s cpu / "
            f"{med(name, 'iters'):.0f} it{ok}"
        )

    ratio = f"{med('old', 'wall') / med('new', 'wall'):.1f}×" if runs["old"] else "-"
    cpu_ratio = f"{med('old', 'cpu') / med('new', 'cpu'):.1f}×" if runs["old"] else "-"
    objs = f"{med('old', 'obj'):.2f}" if runs["old"] else "-"
    extra = []
    if option is not None:
        extra = [cell("option"), f"{med('new', 'cpu') / med('option', 'cpu'):.2f}×",
                 f"{med('option', 'obj'):.2f}"]  # fmt: skip
    _row(
        label, size, cell("old"), cell("new"), ratio, cpu_ratio, objs,
        f"{med('new', 'obj'):.2f}", f"{max(r['viol'] for r in runs['new']):.0e}",
        f"{med('new', 'final'):.2f}", target, *extra,
    )  # fmt: skip


def _mpc_steps(model, prob, settings: MPCSettings, episodes, solver: SolverSettings | None):
    """Warm MPC step times (s) and iterations over closed-loop episodes."""
    times, iters = [], []
    for run_episode in episodes:
        mpc = MPC(prob, model, settings, solver)
        run_episode(mpc)
        times += mpc.solve_times[1:].tolist()  # step 0 is the cold solve
        iters += mpc.iterations[1:].tolist()
    return np.array(times), np.array(iters)


def _mpc_row(label: str, size: str, times_old, times_new, target: str, times_opt=None) -> None:
    """One MPC row: median / p90 / max warm step (and the option's, if it ran)."""

    def cell(t, its) -> str:
        if t is None or len(t) == 0:
            return "skipped"
        return (
            f"{1e3 * np.median(t):.0f} / {1e3 * np.percentile(t, 90):.0f} / "
            f"{1e3 * t.max():.0f} ms, {np.median(its):.0f} it"
        )

    ratio = (
        f"{np.median(times_old[0]) / np.median(times_new[0]):.1f}×"
        if times_old is not None
        else "-"
    )
    extra = []
    if times_opt is not None:
        extra = [cell(*times_opt), f"{np.median(times_new[0]) / np.median(times_opt[0]):.2f}×", "-"]
    _row(label, size, cell(*times_old) if times_old else "skipped", cell(*times_new), ratio,
         "-", "-", "-", "-", "-", target, *extra)  # fmt: skip


def paper_episode(prob: OCPProblem, seed: int):
    env = QuadcopterNavigation(SC)

    def run(mpc: MPC) -> None:
        obs, _ = env.reset(seed=seed)
        for _ in range(prob.horizon):
            obs, _, term, trunc, _ = env.step(mpc(obs))
            if term or trunc:
                break

    return run


def point_mass_episode(prob: OCPProblem, steps: int, seed: int):
    """Closed loop on the true point-mass dynamics of moderl_ocp.testing.models."""
    from moderl_ocp.testing.models import POINT_MASS_DT

    d = prob.action_dim
    rng = np.random.default_rng(seed)

    def run(mpc: MPC) -> None:
        s = np.array(prob.start)
        center = np.zeros(d)
        if d > 1:
            center[1] = 0.25
        for _ in range(steps):
            u = np.asarray(mpc(s))
            p, v = s[:d], s[d:]
            inside = np.linalg.norm(p - center) < (0.8 if d < 3 else 1.5)
            c, sd = (4.0, 0.05) if inside else (0.2, 0.01)
            v = v + POINT_MASS_DT * (u - c * v) + sd * rng.standard_normal(d)
            p = p + POINT_MASS_DT * v + sd * rng.standard_normal(d)
            s = np.concatenate([p, v])

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="T <= 60, M_f <= 200")
    ap.add_argument("--old-max-horizon", type=int, default=1000, help="skip old above this T")
    ap.add_argument("--only", choices=["horizon", "inducing", "state", "mpc"], default=None)
    ap.add_argument("--horizons", type=int, nargs="+", default=None, help="default 15 30 60 120")
    ap.add_argument("--inducing", type=int, nargs="+", default=None, help="default 50 .. 400")
    ap.add_argument("--option", choices=sorted(OPTIONS), default=None, help="a third column")
    ap.add_argument("--state-horizons", type=int, nargs="+", default=[20],
                    help="horizons of the state rows (default 20)")  # fmt: skip
    ap.add_argument("--state-dims", type=int, nargs="+", default=[4, 6], choices=[4, 6],
                    help="state dimensions of the state rows (default 4 6)")  # fmt: skip
    a = ap.parse_args()
    horizons = a.horizons or ([15, 30, 60] if a.quick else [15, 30, 60, 120])
    inducing = a.inducing or ([50, 100, 200] if a.quick else [50, 100, 200, 400])
    if a.only is not None:
        _row(f"# section {a.only} only")
    head = ["case", "size", "old default: wall / cpu / iters", "new default: wall / cpu / iters",
            "ratio", "cpu ratio", "obj old", "obj new", "viol new", "final dist new", "target"]  # fmt: skip
    if a.option is not None:
        head += [f"{a.option}: wall / cpu / iters", f"cpu new/{a.option}", f"obj {a.option}"]
    _row(*head)
    _row(*["---"] * len(head))

    def want(section: str) -> bool:
        return a.only in (None, section)

    if want("horizon"):
        d0 = load_model(ROOT / "models" / "paper_d0")
        for T in horizons:
            for strategy, beta, tgt in (("greedy_constrained", 0.0, 1.0), ("moderl", 10.0, 2.0)):
                prob = OCPProblem.from_task(SC, strategy=strategy, beta=beta, horizon=T)
                target = (
                    f"≤ {tgt:g} s"
                    if T == 60
                    else ("≤ 0.25 s" if strategy == "moderl" and T == 15 else "")
                )
                _compare(f"horizon {strategy}", f"T={T}", d0, prob, a.repeats,
                         T <= a.old_max_horizon, target, a.option)  # fmt: skip
    if want("inducing"):
        for M in inducing:
            model = ModelFunctions.from_snapshot(synthetic_snapshot(num_inducing=M))
            prob = OCPProblem.from_task(SC, strategy="greedy_constrained", horizon=15)
            _compare("inducing greedy_constrained", f"M_f={M}", model, prob, a.repeats, True,
                     "≤ 1 s" if M == 200 else "", a.option)  # fmt: skip
    if want("state"):
        for d, tgt in ((2, "≤ 1 s"), (3, "≤ 3 s")):
            if 2 * d not in a.state_dims:
                continue
            model = ModelFunctions.from_snapshot(point_mass_snapshot(d))
            for T in a.state_horizons:
                prob = point_mass_problem(d, horizon=T)
                _compare("state point mass greedy_constrained", f"Ds={2 * d} Du={d} T={T}", model,
                         prob, a.repeats, True, tgt if T == 20 else "", a.option)  # fmt: skip
        model = ModelFunctions.from_snapshot(point_mass_snapshot(2))
        prob = point_mass_problem(2, horizon=20)
        settings = MPCSettings(horizon_mode="receding")
        eps = [point_mass_episode(prob, 20, seed) for seed in range(a.repeats)]
        old = _mpc_steps(model, prob, settings, eps, OLD)
        new = _mpc_steps(model, prob, settings, eps, NEW)
        opt = _mpc_steps(model, prob, settings, eps, OPTIONS[a.option]) if a.option else None
        _mpc_row("mpc point mass greedy_constrained", "Ds=4 T=20 receding", old, new, "≤ 50 ms",
                 opt)  # fmt: skip
    if want("mpc"):
        full = load_model(ROOT / "models" / "paper_full")
        for strategy, beta, tgt in (
            ("greedy_constrained", 0.0, "≤ 10 ms"),
            ("moderl", 10.0, "≤ 20 ms"),
        ):
            prob = OCPProblem.from_task(SC, strategy=strategy, beta=beta, horizon=15)
            settings = MPCSettings(horizon_mode="shrinking")
            eps = [paper_episode(prob, seed) for seed in range(max(a.repeats, 2))]
            old = _mpc_steps(full, prob, settings, eps, OLD)
            new = _mpc_steps(full, prob, settings, eps, NEW)
            opt = _mpc_steps(full, prob, settings, eps, OPTIONS[a.option]) if a.option else None
            _mpc_row(f"mpc paper {strategy} β={beta:g}", "T=15 shrinking", old, new, tgt, opt)


if __name__ == "__main__":
    main()
