"""Fuzz the public API and the CLI with random inputs, plausible and absurd.

Draws N cases (default 520) of five kinds: trajectory solves on the shipped models
(``models/paper_d0``, ``models/paper_full``) with random problem fields, solver settings and
``solve()`` arguments; ``OCPProblem``, ``SolverSettings`` and ``AgentSettings``
construction; and ``moderl-ocp`` command lines run as subprocesses. Every case runs in a
worker process with a 60 s limit and is classified as

* clean error: a documented error type (ValueError, TypeError, FileNotFoundError; on the
  CLI exit code 2 with no traceback);
* failure status: the solve returned ``success=False`` (CLI ``solve``: exit code 1);
* success;
* crash: any other exception (or a CLI traceback / unexpected exit code);
* hang: no answer within 60 s;
* false success: ``success=True`` with a constraint violation > 1e-6, a non-finite
  objective or non-finite actions.

Usage::

    python benchmarks/fuzz.py [--cases 520] [--seed 0] [--cli-fraction 0.12]

It prints the counts per kind and outcome, and one line per crash, hang or false success.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = [str(ROOT / "models" / "paper_d0"), str(ROOT / "models" / "paper_full")]
TIMEOUT_S = 60.0
DOCUMENTED = (ValueError, TypeError, FileNotFoundError)
STRATEGIES = ["greedy", "greedy_constrained", "moderl", "myopic", "aleatoric"]
OUTCOMES = ["clean error", "failure status", "success", "crash", "hang", "false success"]

ABSURD_NUMBERS = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, -1.0, 1e9, -7.5, 1e-300]
ABSURD_VALUES = [None, "abc", True, [1, 2, 3], {"a": 1}, (), object]


# ----------------------------------------------------------------------- drawing
_ABSURD_SCALE = [1.0]  # 0 while drawing an all-plausible case


def _pick(rng: np.random.Generator, plausible, absurd=None, p_absurd: float = 0.15):
    """A plausible value (a callable of rng, or a list to choose from) or an absurd one."""
    if absurd is not None and rng.random() < p_absurd * _ABSURD_SCALE[0]:
        pool = list(absurd) if not isinstance(absurd, list) else absurd
        return pool[rng.integers(len(pool))]
    if callable(plausible):
        return plausible(rng)
    return plausible[rng.integers(len(plausible))]


def _state(rng, low=-3.0, high=3.0):
    return (float(rng.uniform(low, high)), float(rng.uniform(low, high)))


def _absurd_state(rng):
    kind = rng.integers(5)
    if kind == 0:
        return (float(ABSURD_NUMBERS[rng.integers(len(ABSURD_NUMBERS))]), 0.0)
    if kind == 1:
        return (float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)))
    if kind == 2:
        return (1.0, 2.0, 3.0)
    if kind == 3:
        return "origin"
    return (1e300, 0.0)


GOOD_IPOPT = [
    {}, {}, {}, {"mu_strategy": "adaptive"}, {"bound_push": 1e-3}, {"max_cpu_time": 30.0},
    {"linear_solver": "mumps"}, {"max_wall_time": 1e-4}, {"nlp_scaling_method": "none"},
]  # fmt: skip
BAD_IPOPT = [
    {"no_such_option": 1}, {"max_iter": "abc"}, {"max_iter": 2.5}, {"tol": -1.0},
    {"tol": np.nan}, {"mu_strategy": "fastest"}, {"print_level": 40}, {"linear_solver": "ma27"},
    {3: 4}, {"hessian_approximation": 1},
]  # fmt: skip
GOOD_PLUGIN = [{}, {}, {"print_time": False}, {"expand": False}]
BAD_PLUGIN = [{"no_such": 1}, {"print_time": "abc"}, {"jit": "yes"}]


def draw_solver_settings(rng) -> dict:
    kw: dict[str, Any] = {}
    if rng.random() < 0.5:
        kw["max_iter"] = _pick(rng, lambda r: int(r.integers(1, 300)), [0, -3, 2.5, True, 10**9])
    if rng.random() < 0.3:
        kw["tol"] = _pick(rng, lambda r: float(10 ** r.uniform(-8, -2)), ABSURD_NUMBERS)
    if rng.random() < 0.3:
        kw["transcription"] = _pick(rng, ["single", "multiple"], ["triple", None])
    if rng.random() < 0.2:
        kw["hessian"] = _pick(rng, ["limited-memory", "exact"], ["bfgs", 3])
    if rng.random() < 0.15:
        kw["solver"] = _pick(rng, ["ipopt", "sqpmethod"], ["snopt", "worhp", None], 0.4)
    if rng.random() < 0.35:
        kw["ipopt_options"] = dict(_pick(rng, GOOD_IPOPT, BAD_IPOPT, 0.4))
    if rng.random() < 0.15:
        kw["plugin_options"] = dict(_pick(rng, GOOD_PLUGIN, BAD_PLUGIN, 0.4))
    if rng.random() < 0.15:
        kw["warm_start_tol"] = _pick(rng, [None, 1e-2, 1e-3], [-1.0, np.nan, "x"])
    if rng.random() < 0.1:
        kw["fake_target_fraction"] = _pick(rng, [(0.5, 0.0), (1.0,)], [(), (2.0,), "abc"])
    if kw.get("solver") == "sqpmethod" and kw.get("ipopt_options"):
        if rng.random() < 0.7:  # mostly give sqpmethod its own options
            kw["ipopt_options"] = dict(_pick(rng, [{"max_iter": 20}, {"tol_pr": 1e-6}, {}]))
    return kw


def draw_problem_fields(rng, solve: bool) -> dict:
    kw: dict[str, Any] = {}
    if rng.random() < 0.6:
        kw["start"] = _pick(rng, lambda r: _state(r, -2.8, 2.8), [_absurd_state(rng)])
    if rng.random() < 0.6:
        kw["target"] = _pick(rng, lambda r: _state(r, -2.8, 2.8), [_absurd_state(rng)])
    max_t = 25 if solve else 400
    if rng.random() < 0.5:
        kw["horizon"] = _pick(
            rng, lambda r: int(r.integers(1, max_t)), [0, -5, 500, 1000, 2.5, np.nan]
        )
    kw["delta"] = _pick(rng, lambda r: float(r.uniform(0.02, 0.7)), ABSURD_NUMBERS + [1.0])
    kw["beta"] = _pick(
        rng, lambda r: float(r.choice([0.0, 1.0, 10.0, r.uniform(0, 50)])), ABSURD_NUMBERS
    )
    kw["strategy"] = _pick(rng, STRATEGIES, ["random", "", None])
    if rng.random() < 0.3:
        kw["risk"] = _pick(rng, ["per_step", "joint"], ["always"])
    if rng.random() < 0.3:
        kw["mode_probability"] = _pick(rng, ["paper", "integrated"], ["exact"])
    if rng.random() < 0.2:
        kw["state_margin"] = _pick(rng, [0.0, 0.1, 0.5], [np.nan, -1.0, 10.0])
    if rng.random() < 0.2:
        kw["state_backoff"] = _pick(rng, [0.0, 1.0, 2.0], [np.inf, -2.0, "x"])
    if rng.random() < 0.1:
        kw["Q"] = _pick(rng, [1.0, [1.0, 2.0]], [-1.0, [[1, 2], [3, 4]], np.nan])
    if rng.random() < 0.1:
        kw["state_low"], kw["state_high"] = None, None  # unbounded: targets far away possible
    return kw


def draw_solve_case(rng) -> dict:
    plausible_only = rng.random() < 0.5  # half the solves reach the solver
    _ABSURD_SCALE[0] = 0.0 if plausible_only else 1.0
    try:
        return _draw_solve_case(rng, plausible_only)
    finally:
        _ABSURD_SCALE[0] = 1.0


def _draw_solve_case(rng, plausible_only: bool) -> dict:
    problem = draw_problem_fields(rng, solve=True)
    if "state_low" in problem and rng.random() < 0.5:
        problem["target"] = _pick(rng, [(1e300, 0.0), (1e150, 1e150), (40.0, -40.0)])
    args: dict[str, Any] = {}
    if plausible_only:
        return {
            "kind": "solve", "model": MODELS[int(rng.integers(len(MODELS)))],
            "problem": problem, "solver": draw_solver_settings(rng), "args": args,
        }  # fmt: skip
    if rng.random() < 0.15:
        args["lam_g"] = _pick(rng, [None], [np.full(3, np.nan), np.zeros(7), np.zeros(10**4)], 0.9)
    if rng.random() < 0.15:
        args["initial_guess"] = _pick(
            rng, [None], [np.zeros((3, 2)), np.full((15, 2), np.nan)], 0.9
        )
    if rng.random() < 0.1:
        args["delta"] = _pick(rng, [0.2, 0.4], ABSURD_NUMBERS)
    if rng.random() < 0.1:
        args["start"] = _pick(rng, lambda r: _state(r), [_absurd_state(rng)], 0.5)
    return {
        "kind": "solve",
        "model": MODELS[int(rng.integers(len(MODELS)))],
        "problem": problem,
        "solver": draw_solver_settings(rng),
        "args": args,
    }


AGENT_FIELDS = {
    "delta": (lambda r: float(r.uniform(0.05, 0.6)), ABSURD_NUMBERS),
    "delta_rate": (lambda r: float(r.choice([0.5, 0.9, 1.0, 1.02])), ABSURD_NUMBERS + [1e6]),
    "delta_steps": (lambda r: int(r.integers(1, 20)), [0, -1, 2.5]),
    "beta": (lambda r: float(r.uniform(0, 20)), ABSURD_NUMBERS),
    "beta_rate": (lambda r: float(r.uniform(0.8, 1.0)), ABSURD_NUMBERS + [1e6]),
    "beta_steps": (lambda r: int(r.integers(1, 20)), [0, -3]),
    "episodes": (lambda r: int(r.integers(1, 100)), [0, -1, 10**9, 2.5]),
    "seed": (lambda r: int(r.integers(0, 1000)), [-1, 2**40, 1.5]),
    "num_experts": (lambda r: 2, [1, 3, 10]),
    "num_inducing_experts": (lambda r: int(r.integers(5, 200)), [0, 10**6, 5000]),
    "num_inducing_gating": (lambda r: int(r.integers(5, 200)), [0, 10**6, -2]),
    "num_initial_trajectories": (lambda r: int(r.integers(5, 100)), [0, 10**8]),
    "gating_lengthscale": (lambda r: float(r.uniform(0.2, 2)), ABSURD_NUMBERS),
    "state_margin": (lambda r: float(r.uniform(0, 0.5)), ABSURD_NUMBERS + [5.0]),
    "state_backoff": (lambda r: float(r.uniform(0, 3)), ABSURD_NUMBERS),
    "strategy": (lambda r: STRATEGIES[r.integers(5)], ["best", ""]),
    "risk": (lambda r: "per_step", ["never"]),
    "mpc_horizon": (lambda r: "receding", ["forever"]),
    "beta_after_reached": (lambda r: None, [np.nan, -1.0, 0.0]),
    "solved_distance": (lambda r: 0.25, [0.0, np.inf]),
    "max_epochs": (lambda r: 100, [0, -1]),
}


def draw_agent_case(rng) -> dict:
    names = list(AGENT_FIELDS)
    chosen = rng.choice(len(names), size=int(rng.integers(1, 5)), replace=False)
    kw = {}
    for i in chosen:
        plausible, absurd = AGENT_FIELDS[names[i]]
        value = _pick(rng, plausible, absurd, 0.35)
        kw[names[i]] = value
    as_strings = rng.random() < 0.4  # through --set FIELD=VALUE parsing
    return {"kind": "agent_settings", "fields": kw, "as_strings": bool(as_strings)}


def draw_cli_case(rng, tmp: str) -> dict:
    if rng.random() < 0.55:
        argv = ["solve", "--model", MODELS[int(rng.integers(2))], "--json"]
        if rng.random() < 0.6:
            argv += ["--start", *[_num_text(rng, -2.8, 2.8) for _ in range(2)]]
        if rng.random() < 0.6:
            argv += ["--target", *[_num_text(rng, -2.8, 2.8) for _ in range(2)]]
        argv += ["--delta", _num_text(rng, 0.05, 0.6)]
        argv += ["--beta", _num_text(rng, 0.0, 20.0)]
        argv += ["--strategy", str(_pick(rng, STRATEGIES, ["fastest"]))]
        if rng.random() < 0.4:
            argv += [
                "--horizon",
                str(_pick(rng, lambda r: int(r.integers(1, 25)), ["0", "1000", "x", "-2"])),
            ]
        if rng.random() < 0.05:
            argv[2] = str(Path(tmp) / "no_such_model")
    else:  # run: always with at least one absurd value, into a fresh directory
        out = Path(tmp) / f"run{rng.integers(10**9)}"
        argv = ["run", "--out", str(out), "--episodes", "1", "--quiet"]
        bad = [
            ["--beta", "nan"], ["--delta", "1.5"], ["--delta-schedule", "1e6", "--episodes", "5"],
            ["--set", "delta_steps=0"], ["--set", "beta_steps=0"], ["--set", "num_experts=3"],
            ["--set", "num_inducing_gating=1000000"], ["--seed", "-1"], ["--set", "nosuch=1"],
            ["--set", "beta=inf"], ["--episodes", "0"], ["--set", "state_margin=9"],
            ["--out", str(Path(tmp) / "afile")], ["--out", str(Path(tmp) / "foreign")],
            ["--resume", str(Path(tmp) / "nothing_here")], ["--set", "episodes=2.5"],
        ]  # fmt: skip
        argv += bad[int(rng.integers(len(bad)))]
    return {"kind": "cli", "argv": argv}


def _num_text(rng, low: float, high: float) -> str:
    if rng.random() < 0.15:
        return str(["nan", "inf", "-inf", "1e300", "abc", "-1", "1e-320", "0x10"][rng.integers(8)])
    return f"{rng.uniform(low, high):.4g}"


def draw_cases(n: int, seed: int, cli_fraction: float, tmp: str) -> list[dict]:
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        u = rng.random()
        if u < cli_fraction:
            cases.append(draw_cli_case(rng, tmp))
        elif u < cli_fraction + 0.38:
            cases.append(draw_solve_case(rng))
        elif u < cli_fraction + 0.58:
            cases.append({"kind": "problem", "fields": draw_problem_fields(rng, solve=False)})
        elif u < cli_fraction + 0.76:
            cases.append({"kind": "solver_settings", "fields": draw_solver_settings(rng)})
        else:
            cases.append(draw_agent_case(rng))
    return cases


# ------------------------------------------------------------------- running
_MODELS: dict[str, Any] = {}


def _problem(fields: dict, scenario=None):
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.ocp import OCPProblem

    return OCPProblem.from_task(scenario or paper_scenario(), **fields)


def run_case(case: dict) -> tuple[str, str]:
    """(outcome, detail) of one case, in this process."""
    kind = case["kind"]
    try:
        if kind == "problem":
            _problem(case["fields"])
            return "success", ""
        if kind == "solver_settings":
            from moderl_ocp.ocp import SolverSettings

            SolverSettings(**case["fields"])
            return "success", ""
        if kind == "agent_settings":
            from moderl_ocp.agent.settings import AgentSettings

            if case["as_strings"]:
                AgentSettings.from_preset("paper").with_overrides(
                    [f"{k}={v}" for k, v in case["fields"].items()]
                )
            else:
                AgentSettings.from_preset("paper", **case["fields"])
            return "success", ""
        if kind == "solve":
            from moderl_ocp.ocp import SolverSettings, TrajectoryOptimizer, load_model

            if case["model"] not in _MODELS:
                _MODELS[case["model"]] = load_model(case["model"])
            fns = _MODELS[case["model"]]
            problem = _problem({"desired_mode": fns.desired_mode, **case["problem"]}, fns.scenario)
            settings = SolverSettings(**case["solver"])
            result = TrajectoryOptimizer(fns, problem, settings).solve(**case["args"])
            if not result.success:
                return "failure status", result.status
            bad = []
            if not result.max_violation <= 1e-6:
                bad.append(f"violation {result.max_violation:.3g}")
            if not np.isfinite(result.objective):
                bad.append(f"objective {result.objective}")
            if not np.isfinite(result.actions).all():
                bad.append("non-finite actions")
            return ("false success", "; ".join(bad)) if bad else ("success", result.status)
        raise AssertionError(kind)
    except DOCUMENTED as err:
        return "clean error", f"{type(err).__name__}: {err}"
    except Exception as err:
        tb = traceback.format_exc(limit=-3).replace("\n", " | ")
        return "crash", f"{type(err).__name__}: {err} :: {tb}"


def run_cli_case(case: dict) -> tuple[str, str]:
    """(outcome, detail) of one ``moderl-ocp`` invocation as a subprocess."""
    import json

    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "moderl_ocp.cli", *case["argv"]],
            capture_output=True, text=True, timeout=TIMEOUT_S, env=env, cwd=ROOT,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return "hang", ""
    err = done.stderr
    if "Traceback" in err:
        return "crash", err.strip().splitlines()[-1]
    if done.returncode == 2:
        lines = [ln for ln in err.strip().splitlines() if "error" in ln]
        return "clean error", lines[-1] if lines else err.strip()[-200:]
    if case["argv"][0] == "solve" and done.returncode in (0, 1):
        try:
            rec = json.loads(done.stdout)
        except ValueError:
            return "crash", f"unreadable --json output: {done.stdout[:200]!r}"
        if done.returncode == 1:
            return "failure status", str(rec.get("status"))
        if not rec["max_violation"] <= 1e-6:
            return "false success", f"violation {rec['max_violation']}"
        return "success", str(rec.get("status"))
    if done.returncode == 0:
        return "success", ""
    return "crash", f"exit code {done.returncode}: {err.strip()[-200:]}"


def _worker(conn) -> None:
    import moderl_ocp  # noqa: F401

    while True:
        case = conn.recv()
        if case is None:
            return
        conn.send(run_case(case))


class Worker:
    """A child process running API cases; killed and restarted when a case hangs."""

    def __init__(self) -> None:
        self._start()

    def _start(self) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child,), daemon=True)
        self.proc.start()

    def run(self, case: dict) -> tuple[str, str]:
        self.conn.send(case)
        if self.conn.poll(TIMEOUT_S):
            try:
                return self.conn.recv()
            except EOFError:
                pass
            self.proc.join(5)
            code = self.proc.exitcode
            self._start()
            return "crash", f"worker died (exit code {code})"
        self.proc.kill()  # our own child, by its handle
        self.proc.join()
        self._start()
        return "hang", f"> {TIMEOUT_S:.0f} s"

    def close(self) -> None:
        self.conn.send(None)
        self.proc.join(10)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=520)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cli-fraction", type=float, default=0.12)
    parser.add_argument("--reasons", action="store_true", help="also count the error messages")
    args = parser.parse_args(argv)
    reasons: Counter = Counter()
    counts: dict[str, Counter] = {}
    notable: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "afile").write_text("not a directory")
        (Path(tmp) / "foreign").mkdir()
        (Path(tmp) / "foreign" / "notes.txt").write_text("the user's")
        cases = draw_cases(args.cases, args.seed, args.cli_fraction, tmp)
        worker = Worker()
        for i, case in enumerate(cases):
            kind = case["kind"] if case["kind"] != "cli" else f"cli {case['argv'][0]}"
            outcome, detail = run_cli_case(case) if case["kind"] == "cli" else worker.run(case)
            counts.setdefault(kind, Counter())[outcome] += 1
            if outcome in ("clean error", "failure status"):
                reasons[f"{kind}: {outcome}: {detail[:70]}"] += 1
            if outcome in ("crash", "hang", "false success"):
                notable.append(f"case {i} [{kind}] {outcome}: {detail[:400]} <- {case}")
        worker.close()
        foreign_ok = (Path(tmp) / "foreign" / "notes.txt").read_text() == "the user's"
        foreign_ok &= sorted(p.name for p in (Path(tmp) / "foreign").iterdir()) == ["notes.txt"]
    total = Counter()
    for c in counts.values():
        total.update(c)
    width = max(len(k) for k in counts) + 2
    print(f"{'kind':{width}s}" + "".join(f"{o:>16s}" for o in OUTCOMES) + f"{'total':>8s}")
    for kind in sorted(counts):
        c = counts[kind]
        print(
            f"{kind:{width}s}" + "".join(f"{c[o]:16d}" for o in OUTCOMES) + f"{sum(c.values()):8d}"
        )
    print(
        f"{'all':{width}s}"
        + "".join(f"{total[o]:16d}" for o in OUTCOMES)
        + f"{sum(total.values()):8d}"
    )
    print(f"\n{len(cases)} cases (seed {args.seed}) in {time.perf_counter() - t0:.0f} s; "
          f"foreign --out directory untouched: {foreign_ok}")  # fmt: skip
    for line in notable:
        print(line)
    if args.reasons:
        print("\nmost common errors and failure statuses:")
        for text, n in reasons.most_common(40):
            print(f"{n:5d}  {text}")
    return 0 if not notable and foreign_ok else 1


if __name__ == "__main__":
    sys.exit(main())
