"""Benchmark the exported CasADi Functions: evaluation and Jacobian, interpreted vs compiled.

    .venv/bin/python benchmarks/export.py [--model models/paper_full] [--repeats 300]

Paper sizes: D = 4, P = 2, M_f = 50, M_h = 90, T = 15 (models/paper_full has M_f = 50 and
M_h = min(90, N)). Prints, per Function, the C code size (Function + its Jacobian), the
``gcc -O2`` time, and the median time per call of the Function and of its Jacobian —
interpreted (CasADi virtual machine) and code-generated (``casadi.external``) — both as a
Python call and inside CasADi (``Function.map`` over 100 copies, divided by 100; this is
what a solver sees, without Python's call overhead).
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from moderl_ocp.export import (
    gating_entropy,
    load_snapshot,
    mode_probability,
    state_propagation_step,
)
from moderl_ocp.testing.sparse_gps import random_model_snapshot
from moderl_ocp.testing.timing import median_seconds

ROOT = Path(__file__).resolve().parents[1]


def median_us(fn, repeats: int) -> float:
    return 1e6 * median_seconds(fn, repeats)


def in_casadi_us(f: ca.Function, args, repeats: int, n: int = 100) -> float:
    F = f.map(n)
    return median_us(lambda: F(*args), max(5, repeats // 20)) / n


def bench(f: ca.Function, args, repeats: int, workdir: Path) -> dict:
    J = f.jacobian()
    outs = f(*args) if f.n_out() > 1 else [f(*args)]
    jargs = (*args, *outs)
    row = {
        "name": f.name(),
        "eval_py": median_us(lambda: f(*args), repeats),
        "jac_py": median_us(lambda: J(*jargs), repeats),
        "eval_vm": in_casadi_us(f, args, repeats),
        "jac_vm": in_casadi_us(J, jargs, repeats),
    }
    cg = ca.CodeGenerator(f"{f.name()}.c")
    cg.add(f)
    cg.add(J)
    cg.generate(str(workdir) + "/")
    src, lib = workdir / f"{f.name()}.c", workdir / f"{f.name()}.so"
    row["c_kb"] = src.stat().st_size / 1024
    t0 = time.perf_counter()
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True)
    row["gcc_s"] = time.perf_counter() - t0
    fe, Je = ca.external(f.name(), str(lib)), ca.external(J.name(), str(lib))
    row["eval_c_py"] = median_us(lambda: fe(*args), repeats)
    row["jac_c_py"] = median_us(lambda: Je(*jargs), repeats)
    row["eval_c_vm"] = in_casadi_us(fe, args, repeats)
    row["jac_c_vm"] = in_casadi_us(Je, jargs, repeats)
    ref, got = f(*args), fe(*args)
    ref, got = (ref, got) if f.n_out() > 1 else ([ref], [got])
    row["max_diff"] = max(
        float(np.max(np.abs(np.array(a) - np.array(b)))) for a, b in zip(ref, got, strict=True)
    )
    return row


def unguarded_step(snap) -> ca.Function:
    """The step without psd_guard (only ½(S + Sᵀ)), as before the guard, for its cost."""
    from moderl_ocp.export.moments import moment_matching_expr

    gp = snap.expert()
    Ds, Du = snap.state_dim, snap.action_dim
    mu, S_in, a = ca.MX.sym("mean", Ds, 1), ca.MX.sym("cov", Ds, Ds), ca.MX.sym("action", Du, 1)
    S = 0.5 * (S_in + S_in.T)
    m, C, Csd = moment_matching_expr(gp, ca.vertcat(mu, a), S)
    cov = S + C + Csd + Csd.T + ca.DM(np.diag(gp.likelihood_variance))
    return ca.Function("unguarded", [mu, S_in, a], [mu + m, cov], {"ad_weight": 1.0})


def guard_cost(snap, args, repeats: int, rounds: int = 7) -> None:
    """Interleaved medians (inside CasADi, map over 100) of the guarded and unguarded step."""
    fns = {"guarded": state_propagation_step(snap), "unguarded": unguarded_step(snap)}
    times = {(k, w): [] for k in fns for w in ("eval", "jac")}
    for _ in range(rounds):
        for k, f in fns.items():
            J = f.jacobian()
            times[(k, "eval")].append(in_casadi_us(f, args, repeats))
            times[(k, "jac")].append(in_casadi_us(J, (*args, *f(*args)), repeats))
    med = {key: float(np.median(v)) for key, v in times.items()}
    print(  # noqa: T201
        "psd_guard cost, state step inside CasADi (median of "
        f"{rounds} interleaved rounds): eval {med[('unguarded', 'eval')]:.1f} → "
        f"{med[('guarded', 'eval')]:.1f} µs, Jacobian {med[('unguarded', 'jac')]:.1f} → "
        f"{med[('guarded', 'jac')]:.1f} µs"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(ROOT / "models" / "paper_full"))
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument(
        "--guard-only", action="store_true", help="only the cost of the covariance guard"
    )
    args = parser.parse_args()
    path = Path(args.model)
    if (path / "snapshot.json").is_file():
        snap, source = (
            load_snapshot(path),
            str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
        )
    else:
        snap, source = random_model_snapshot(), "random (paper sizes)"
    e, g = snap.expert(), snap.gating
    N = int((snap.scenario or {}).get("horizon", 15)) + 1
    print(  # noqa: T201
        f"model: {source}; D={e.input_dim}, P={e.output_dim}, M_f={e.num_inducing}, "
        f"M_h={g.num_inducing}, T+1={N}"
    )
    mu, S, a = (
        np.array([-1.0, -2.0]),
        np.array([[0.02, 0.004], [0.004, 0.01]]),
        np.array([0.5, 1.0]),
    )
    X = np.column_stack([np.linspace(-1, 1.2, N), np.linspace(-2.5, 3.0, N)]).T
    guard_cost(snap, (mu, S, a), args.repeats)
    if args.guard_only:
        return
    cases = [
        (state_propagation_step(snap), (mu, S, a)),
        (mode_probability(snap, "paper"), (mu, S)),
        (mode_probability(snap, "integrated"), (mu, S)),
        (gating_entropy(snap, "joint", num_points=N), (X,)),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for f, fargs in cases:
            rows.append(bench(f, fargs, args.repeats, Path(tmp)))
    head = (
        f"{'function':28s} {'C KB':>7s} {'gcc s':>6s} | {'eval':>7s} {'jac':>7s} "
        f"{'eval C':>7s} {'jac C':>7s} | {'eval':>7s} {'jac':>7s} {'eval C':>7s} {'jac C':>7s}"
    )
    print("median µs per call: [Python call: interpreted, compiled] | [inside CasADi (map)]")  # noqa: T201
    print(head)  # noqa: T201
    print("-" * len(head))  # noqa: T201
    for r in rows:
        print(  # noqa: T201
            f"{r['name']:28s} {r['c_kb']:7.0f} {r['gcc_s']:6.1f} | {r['eval_py']:7.1f} "
            f"{r['jac_py']:7.1f} {r['eval_c_py']:7.1f} {r['jac_c_py']:7.1f} | {r['eval_vm']:7.1f} "
            f"{r['jac_vm']:7.1f} {r['eval_c_vm']:7.1f} {r['jac_c_vm']:7.1f}"
        )
    print(f"max |compiled − interpreted| = {max(r['max_diff'] for r in rows):.1e}")  # noqa: T201


if __name__ == "__main__":
    main()
