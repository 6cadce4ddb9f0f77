"""Use an exported model from another tool: only CasADi, the .casadi files and model.json.

    .venv/bin/python examples/use_exported_model.py [models/paper_full] [--delta 0.3]

No moderl_ocp import: this is what a user of another OCP tool does. It builds its own
multiple-shooting NLP over the moment-matched state means and covariances,

    min  Σ_t (μ_t − s_f)ᵀQ(μ_t − s_f) + tr(QΣ_t) + a_tᵀRa_t + (μ_T − s_f)ᵀH(μ_T − s_f) + tr(HΣ_T)
    s.t. (μ_{t+1}, Σ_{t+1}) = step(μ_t, Σ_t, a_t),  Pr(α_t = k* | μ_t) ≥ 1 − δ,  a ∈ [a_low, a_high],

and solves it with IPOPT (from a detour initial guess around the turbulent region).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model_dir", nargs="?", default=str(ROOT / "models" / "paper_full"))
    parser.add_argument("--delta", type=float, default=0.3)
    parser.add_argument("--max-iter", type=int, default=200)
    args = parser.parse_args()
    path = Path(args.model_dir)
    model = json.loads((path / "model.json").read_text())
    fns = {name: ca.Function.load(str(path / e["file"])) for name, e in model["functions"].items()}
    sc = model["scenario"]
    step = fns[f"state_step_mode{model['desired_mode']}"]
    prob = fns["mode_probability_paper"]
    T = model["horizon"]
    Q, R, H = (np.array(sc[m]) for m in ("Q", "R", "H"))
    s0, sf = np.array(sc["start"]), np.array(sc["target"])

    opti = ca.Opti()
    mu = opti.variable(2, T + 1)
    cov = [opti.variable(2, 2) for _ in range(T + 1)]
    a = opti.variable(2, T)
    cost = 0
    opti.subject_to(mu[:, 0] == s0)
    opti.subject_to(ca.vec(cov[0]) == 0)
    for t in range(T):
        m_next, c_next = step(mu[:, t], cov[t], a[:, t])
        opti.subject_to(mu[:, t + 1] == m_next)  # multiple shooting: one step per interval
        opti.subject_to(ca.vec(cov[t + 1]) == ca.vec(c_next))
        e = mu[:, t] - sf
        cost += ca.bilin(Q, e, e) + ca.trace(Q @ cov[t]) + ca.bilin(R, a[:, t], a[:, t])
        opti.subject_to(prob(mu[:, t + 1], cov[t + 1]) >= 1 - args.delta)
        opti.subject_to(opti.bounded(sc["action_low"], a[:, t], sc["action_high"]))
    e = mu[:, T] - sf
    cost += ca.bilin(H, e, e) + ca.trace(H @ cov[T])
    opti.minimize(cost / 100.0)  # scaled objective

    # initial guess: a detour left of the turbulent region, through (-1, 0.5)
    way = np.array([s0, [-1.0, 0.5], sf])
    tt = np.linspace(0, 2, T + 1)
    guess = np.column_stack([np.interp(tt, [0, 1, 2], way[:, i]) for i in range(2)]).T
    opti.set_initial(mu, guess)
    opti.set_initial(a, np.diff(guess, axis=1) / sc["dt"])
    for c in cov:
        opti.set_initial(c, 1e-3 * np.eye(2))
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"max_iter": args.max_iter, "print_level": 0, "hessian_approximation": "limited-memory"},
    )
    try:
        sol = opti.solve()
        status = "solved"
    except RuntimeError:
        sol = opti.debug
        status = "not converged"
    stats = opti.stats()
    means = sol.value(mu)
    probs = [float(prob(means[:, t], sol.value(cov[t]))) for t in range(T + 1)]
    dist = np.linalg.norm(means[:, -1] - sf)
    summary = f"{status} ({stats['return_status']}), {stats['iter_count']} iterations"
    print(f"model {path.name}: {summary}")  # noqa: T201
    print(f"final mean {means[:, -1].round(3)}, target {sf}, distance {dist:.3f}")  # noqa: T201
    print(f"min Pr(alpha = k*) along the trajectory: {min(probs):.3f} (need >= {1 - args.delta})")  # noqa: T201
    print(f"final covariance diagonal {np.diag(sol.value(cov[T])).round(5)}")  # noqa: T201


if __name__ == "__main__":
    main()
