"""Does compiling the rollout pay? The single-shooting rollout with its T stage Jacobians
(the function IPOPT's Jacobian callback evaluates, ``CachedRollout._value_jac``) on CasADi's
MX virtual machine against the same Function generated as C and compiled with gcc.

    .venv/bin/python benchmarks/codegen_rollout.py            # paper_d0 T = 15, point mass Ds = 4 T = 20
    .venv/bin/python benchmarks/codegen_rollout.py --calls 50 --flags -O1 -O2 -O3

Prints one row per case and compiler flag: median ms per call on the MX VM and compiled,
the gcc time, the C file's size and the largest difference between the two outputs.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from moderl_ocp.envs import paper_scenario
from moderl_ocp.ocp import (
    ModelFunctions,
    OCPProblem,
    SolverSettings,
    TrajectoryOptimizer,
    load_model,
)
from moderl_ocp.testing.models import point_mass_problem, point_mass_snapshot
from moderl_ocp.testing.timing import median_seconds

ROOT = Path(__file__).resolve().parents[1]


def _cases() -> list[tuple[str, ModelFunctions, OCPProblem]]:
    paper = OCPProblem.from_task(paper_scenario(), strategy="moderl", beta=10.0, horizon=15)
    return [
        ("paper_d0 Ds=2 T=15", load_model(ROOT / "models" / "paper_d0"), paper),
        (
            "point mass Ds=4 T=20",
            ModelFunctions.from_snapshot(point_mass_snapshot(2)),
            point_mass_problem(2, horizon=20),
        ),  # fmt: skip
    ]


def _median_ms(fn: ca.Function, args: list, calls: int) -> float:
    return 1e3 * median_seconds(lambda: fn(*args), calls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20)
    ap.add_argument("--flags", nargs="+", default=["-O1", "-O2"])
    a = ap.parse_args()
    print("case | flags | MX VM ms | compiled ms | MX / compiled | gcc s | C KB | max diff")  # noqa: T201
    print("--- | --- | --- | --- | --- | --- | --- | ---")  # noqa: T201
    for label, model, prob in _cases():
        opt = TrajectoryOptimizer(model, prob, SolverSettings(transcription="single"))
        fn = opt.transcription.nlp.rollout._value_jac
        rng = np.random.default_rng(0)
        args = [rng.uniform(-0.5, 0.5, (prob.action_dim, prob.horizon)), np.array(prob.start)]
        t_mx = _median_ms(fn, args, a.calls)
        ref = [np.array(v) for v in fn(*args)]
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / "rollout.c"
            gen = ca.CodeGenerator(src.name)
            gen.add(fn)
            gen.generate(tmp + "/")
            for flag in a.flags:
                lib = Path(tmp) / f"rollout{flag}.so"
                t0 = time.perf_counter()
                subprocess.run(["gcc", flag, "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"],
                               check=True)  # fmt: skip
                t_gcc = time.perf_counter() - t0
                ext = ca.external(fn.name(), str(lib))
                t_c = _median_ms(ext, args, a.calls)
                diff = max(float(np.max(np.abs(np.array(v) - r))) for v, r in
                           zip(ext(*args), ref, strict=True))  # fmt: skip
                print(f"{label} | {flag} | {t_mx:.2f} | {t_c:.2f} | {t_mx / t_c:.2f}× | "  # noqa: T201
                      f"{t_gcc:.1f} | {src.stat().st_size / 1e3:.0f} | {diff:.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
