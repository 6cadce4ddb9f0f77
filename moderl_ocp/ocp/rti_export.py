"""The RTI MPC step as one pure CasADi Function, and its C code.

``controller(state (Ds,), memory (n,)) -> (action (Du,), memory_next (n,), violation)``
is one real-time iteration of :mod:`moderl_ocp.ocp.rti` for a receding horizon with the
``repeat`` fill: the memory holds the last plan's linearisation (its rollout one step
longer than the plan, the mean-step Jacobians, the mode probabilities and their gradients)
and the QP multipliers; the Function shifts it, solves the condensed QP with ``qrqp`` and
rolls the new plan out again (the next memory). ``violation`` is the largest amount by
which the new plan misses a level Pr(α_t = k*) ≥ 1 − δ_t under exact moment matching (the
check; the C caller decides what to do when it is > 1e-3, there is no IPOPT in C). The
levels, target and β are the problem's, fixed in the code.

:func:`write_mpc_c` writes ``rti_mpc.c``/``.h`` (CasADi code generation, qrqp included,
self-contained) and ``rti_mpc_memory0.txt``, the memory after an IPOPT solve from the
problem's start (what the first call needs).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import casadi as ca
import numpy as np

from moderl_ocp.ocp.model import ModelFunctions
from moderl_ocp.ocp.problem import OCPProblem
from moderl_ocp.ocp.rti_functions import RTIFunctions, build_rti_functions

C_NAME = "rti_mpc"


def _layout(problem: OCPProblem, n_rows: int) -> list[tuple[str, tuple[int, int]]]:
    T, ds, du = problem.horizon, problem.state_dim, problem.action_dim
    return [
        ("actions", (du, T)), ("means", (ds, T + 2)), ("covs", (ds, ds * (T + 2))),
        ("jx", (ds, ds * (T + 1))), ("ju", (ds, du * (T + 1))), ("probs", (1, T + 2)),
        ("grads", (ds, T + 2)), ("lam_x", (du * T, 1)), ("lam_a", (n_rows, 1)),
    ]  # fmt: skip


def pack_memory(lin: dict, lam: tuple | None, problem: OCPProblem, n_rows: int) -> np.ndarray:
    """The memory vector of a linearisation (``RTIScheme.linearise``) and multipliers."""
    T, du = problem.horizon, problem.action_dim
    parts = {k: lin[k] for k in ("means", "covs", "jx", "ju", "probs", "grads")}
    parts["actions"] = np.asarray(lin["actions"]).T
    lx, la = (np.zeros(du * T), np.zeros(n_rows)) if lam is None else lam
    parts["lam_x"], parts["lam_a"] = lx, la
    return np.concatenate(
        [np.asarray(parts[k]).reshape(shape, order="F").reshape(-1, order="F")
         for k, shape in _layout(problem, n_rows)]
    )  # fmt: skip


def _shift_blocks(x: ca.MX, width: int, count: int) -> ca.MX:
    """Blocks 1..count of ``width`` columns, the last block repeated where x ends."""
    blocks = x.shape[1] // width
    idx = [min(i, blocks - 1) for i in range(1, count + 1)]
    return ca.horzcat(*[x[:, i * width : (i + 1) * width] for i in idx])


def build_controller(
    model: ModelFunctions, problem: OCPProblem, fns: RTIFunctions | None = None
) -> tuple[ca.Function, RTIFunctions]:
    """The controller Function (see the module docstring) and the RTI Functions it calls."""
    T, ds, du = problem.horizon, problem.state_dim, problem.action_dim
    fns = fns or build_rti_functions(model, problem, T, "qrqp")
    layout = _layout(problem, fns.n_rows)
    n = sum(r * c for _, (r, c) in layout)
    s, mem = ca.MX.sym("state", ds), ca.MX.sym("memory", n)
    parts, k = {}, 0
    for name, (r, c) in layout:
        parts[name] = ca.reshape(mem[k : k + r * c], r, c)
        k += r * c
    U = _shift_blocks(ca.horzcat(parts["actions"], parts["actions"][:, T - 1]), 1, T)
    M = _shift_blocks(parts["means"], 1, T + 1)
    covs = parts["covs"]
    diag = ca.vertcat(*[covs[i, i::ds] for i in range(ds)])  # (ds, T+2)
    spread = ca.sqrt(ca.fmax(_shift_blocks(diag[:, 1:], 1, T), 0))
    P = _shift_blocks(parts["probs"][:, 1:], 1, T)
    G = _shift_blocks(parts["grads"][:, 1:], 1, T)
    jx, ju = _shift_blocks(parts["jx"], ds, T), _shift_blocks(parts["ju"], du, T)
    lx0 = ca.vec(_shift_blocks(ca.reshape(parts["lam_x"], 1, du * T), du, T))
    rows = (1 if problem.constrained else 0) + (ds if problem.state_low is not None else 0)
    la = parts["lam_a"]
    if rows:
        la0 = ca.vec(_shift_blocks(ca.reshape(la[: rows * T], 1, rows * T), rows, T))
        if fns.n_rows > rows * T:
            la0 = ca.vertcat(la0, la[rows * T :])
    else:
        la0 = la
    level = np.full((1, T), problem.probability_level if problem.constrained else 0.0)
    if problem.terminal_delta is not None and problem.constrained:
        level[0, -1] = max(level[0, -1], 1.0 - problem.terminal_delta)
    new, lx, la_new, _ = fns.qp_step(
        s, U, M, jx, ju, spread, P, G, level, problem.delta, ca.DM(problem.target),
        problem.beta, lx0, la0,
    )  # fmt: skip
    means, cv, jx1, ju1, probs, grads = fns.linearise(s, new, new[:, T - 1], problem.mode_margin)
    viol = ca.mmax(ca.DM(level) - probs[:, 1 : T + 1]) if problem.constrained else ca.MX(0)
    nxt = ca.vertcat(*[ca.vec(x) for x in (new, means, cv, jx1, ju1, probs, grads, lx, la_new)])
    f = ca.Function(C_NAME, [s, mem], [new[:, 0], nxt, viol], ["state", "memory"],
                    ["action", "memory_next", "violation"])  # fmt: skip
    return f, fns


def write_mpc_c(model: ModelFunctions, problem: OCPProblem, out_dir: str | Path) -> Path:
    """Write ``rti_mpc.c``/``.h``, ``rti_mpc_memory0.txt`` and ``rti_mpc.json`` (sizes,
    the problem) into ``out_dir``; returns the C file. The memory0 is the linearisation of
    an IPOPT solve from ``problem.start``."""
    from moderl_ocp.ocp.rti import RTIScheme, RTISettings
    from moderl_ocp.ocp.transcription import TrajectoryOptimizer

    if problem.entropy_kind is not None:
        raise ValueError(
            f"the C export covers the greedy strategies only; got strategy {problem.strategy!r}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    opt = TrajectoryOptimizer(model, problem)
    scheme = RTIScheme(RTISettings(qp_solver="qrqp"))
    f, fns = build_controller(opt.model, problem, scheme.functions(opt))
    res = opt.solve()
    scheme.start(opt, np.array(problem.start), res)
    mem0 = pack_memory(scheme._lin, None, problem, fns.n_rows)
    cwd = Path.cwd()
    try:
        os.chdir(out)
        f.generate(f"{C_NAME}.c", {"with_header": True})
    finally:
        os.chdir(cwd)
    np.savetxt(out / f"{C_NAME}_memory0.txt", mem0, fmt="%.17g")
    meta = {
        "function": C_NAME, "inputs": {"state": problem.state_dim, "memory": int(mem0.size)},
        "outputs": {"action": problem.action_dim, "memory_next": int(mem0.size), "violation": 1},
        "problem": problem.to_dict(), "qp_solver": "qrqp",
    }  # fmt: skip
    (out / f"{C_NAME}.json").write_text(json.dumps(meta, indent=1))
    return out / f"{C_NAME}.c"
