"""Closed-loop MPC with do-mpc on an exported model: only casadi, do-mpc and the export files.

    pip install -e '.[interop]'     # do-mpc (or: pip install do-mpc, in any environment)
    .venv/bin/python examples/do_mpc_client.py [models/paper_full] [--horizon 15] [--steps 25]

No moderl_ocp import: this is what a user of another OCP tool does with ``model.json`` and
the ``.casadi`` files. The do-mpc model is discrete-time with the state mean and the
(vectorised) state covariance as its states and the action as its input; its right-hand
side is the exported moment-matched step of the desired mode (which maps to the ABSOLUTE
next state and includes the process noise in the covariance, see model.json "dynamics").
The MPC minimises the expected quadratic cost of the paper scenario,

    sum_t (mu_t - s_f)'Q(mu_t - s_f) + tr(Q Sigma_t) + a_t'R a_t,   terminal H instead of Q,

subject to Pr(alpha_t = k* | mu_t) >= 1 - delta (the exported mode_probability_paper), the
action bounds and the domain. The "true" environment is simulated from model.json's
scenario (turbulent polygon, noise per mode), again without moderl_ocp.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def load_export(model_dir: str | Path) -> tuple[dict[str, Any], dict[str, ca.Function]]:
    """model.json and the Functions this client uses, with a clear casadi version check."""
    path = Path(model_dir)
    model = json.loads((path / "model.json").read_text())
    written = model.get("casadi_version")
    fns = {}
    k = model["desired_mode"]
    for name in (f"state_step_mode{k}", "mode_probability_paper"):
        try:
            fns[name] = ca.Function.load(str(path / model["functions"][name]["file"]))
        except RuntimeError as exc:
            raise RuntimeError(
                f"{path}: {name}.casadi was written by casadi {written} and cannot be read by "
                f"the installed casadi {ca.__version__}"
            ) from exc
    return model, fns


def build(model: dict[str, Any], fns: dict[str, ca.Function], horizon: int, delta: float):
    """The do-mpc model and MPC controller (setup done)."""
    import do_mpc

    Ds, Du, k = model["state_dim"], model["action_dim"], model["desired_mode"]
    sc = model["scenario"]
    step, prob = fns[f"state_step_mode{k}"], fns["mode_probability_paper"]
    # MX, not do-mpc's default SX: the exported Functions are MX graphs with embedded
    # constant matrices. Calling them from SX inlines every operation into scalar nodes;
    # with SX this MPC was ~8x slower per step and used 3.2 GB of memory.
    dm = do_mpc.model.Model("discrete", symvar_type="MX")
    mean = dm.set_variable("_x", "mean", shape=(Ds, 1))
    cov = dm.set_variable("_x", "cov", shape=(Ds * Ds, 1))  # column-major vec of Sigma
    action = dm.set_variable("_u", "action", shape=(Du, 1))
    mean_next, cov_next = step(mean, ca.reshape(cov, Ds, Ds), action)
    dm.set_rhs("mean", mean_next)
    dm.set_rhs("cov", ca.vec(cov_next))
    Q, R, H = (ca.DM(sc[m]) for m in ("Q", "R", "H"))
    err = mean - ca.DM(sc["target"])
    S = ca.reshape(cov, Ds, Ds)
    stage = ca.bilin(Q, err, err) + ca.trace(ca.mtimes(Q, S)) + ca.bilin(R, action, action)
    dm.set_expression("stage", stage)
    dm.set_expression("terminal", ca.bilin(H, err, err) + ca.trace(ca.mtimes(H, S)))
    dm.set_expression("prob", prob(mean, S))
    dm.setup()

    mpc = do_mpc.controller.MPC(dm)
    mpc.set_param(
        n_horizon=horizon,
        t_step=model["dt"],
        store_full_solution=False,
        nlpsol_opts={
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": 0,
            "ipopt.max_iter": 300,
            "ipopt.tol": 1e-8,
        },
    )
    mpc.set_objective(lterm=dm.aux["stage"], mterm=dm.aux["terminal"])
    mpc.set_rterm(action=0.0)  # the R term is on the action itself (in "stage")
    # do-mpc imposes this on x_0..x_{N-1} (not on the terminal x_N); x_0 is the measurement
    mpc.set_nl_cons("mode", -dm.aux["prob"], ub=-(1.0 - delta))
    mpc.bounds["lower", "_u", "action"] = np.array(sc["action_low"])
    mpc.bounds["upper", "_u", "action"] = np.array(sc["action_high"])
    mpc.bounds["lower", "_x", "mean"] = np.array(sc["domain_low"])
    mpc.bounds["upper", "_x", "mean"] = np.array(sc["domain_high"])
    mpc.setup()
    return dm, mpc


def _inside(point: np.ndarray, vertices: list[list[float]]) -> bool:
    """Ray casting point-in-polygon test."""
    x, y = point
    inside = False
    v = np.asarray(vertices)
    for (x1, y1), (x2, y2) in zip(v, np.roll(v, -1, axis=0), strict=True):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def true_mode(state: np.ndarray, scenario: dict[str, Any]) -> int:
    """The environment's (hidden) mode at ``state``: the region it lies in, else k*."""
    for region in scenario["regions"]:
        if _inside(state, region["vertices"]):
            return int(region["mode"])
    return int(scenario["desired_mode"])


def env_step(state, action, scenario, rng) -> np.ndarray:
    """s' = s + a dt + eps, eps ~ N(noise_mean[k], diag(noise_var[k])), k the true mode."""
    k = true_mode(state, scenario)
    a = np.clip(action, scenario["action_low"], scenario["action_high"])
    eps = rng.normal(scenario["noise_mean"][k], np.sqrt(scenario["noise_var"][k]))
    return state + a * scenario["dt"] + eps


def run(
    model_dir: str | Path = ROOT / "models" / "paper_full",
    horizon: int = 15,
    steps: int = 25,
    delta: float = 0.3,
    seed: int = 0,
) -> dict[str, Any]:
    """Closed-loop MPC from the scenario's start; returns the trajectory and timings."""
    model, fns = load_export(model_dir)
    sc, Ds = model["scenario"], model["state_dim"]
    _, mpc = build(model, fns, horizon, delta)
    rng = np.random.default_rng(seed)
    state = np.array(sc["start"], dtype=float)
    states, actions, modes, times, first = [state], [], [true_mode(state, sc)], [], None
    for t in range(steps):
        x0 = np.concatenate([state, np.zeros(Ds * Ds)])  # the state is measured exactly
        mpc.x0 = x0
        if t == 0:
            mpc.set_initial_guess()
        t0 = time.perf_counter()
        u = np.asarray(mpc.make_step(x0)).ravel()
        times.append(time.perf_counter() - t0)
        if first is None:  # the first plan, to check against the exported step
            first = {
                "x0": x0,
                "actions": np.array([np.asarray(mpc.opt_x_num["_u", i, 0]).ravel() for i in range(horizon)]),
                "states": np.array([np.asarray(mpc.opt_x_num["_x", i + 1, 0, -1]).ravel() for i in range(horizon)]),
            }  # fmt: skip
        state = env_step(state, u, sc, rng)
        states.append(state)
        actions.append(u)
        modes.append(true_mode(state, sc))
    states_arr = np.array(states)
    return {
        "states": states_arr,
        "actions": np.array(actions),
        "modes": np.array(modes),
        "final_distance": float(np.linalg.norm(states_arr[-1] - np.array(sc["target"]))),
        "left_desired_mode": bool(np.any(np.array(modes) != model["desired_mode"])),
        "step_seconds": np.array(times),
        "first_plan": first,
        "status": mpc.solver_stats["return_status"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model_dir", nargs="?", default=str(ROOT / "models" / "paper_full"))
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--steps", type=int, default=25)
    parser.add_argument("--delta", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # do-mpc warns about its optional extras
        out = run(args.model_dir, args.horizon, args.steps, args.delta, args.seed)
    print(
        f"final state {out['states'][-1].round(3)}, distance to target {out['final_distance']:.3f}"
    )
    print(f"left the desired mode: {out['left_desired_mode']}; last IPOPT status {out['status']}")
    print(f"MPC step: median {1e3 * np.median(out['step_seconds']):.0f} ms")


if __name__ == "__main__":
    main()
