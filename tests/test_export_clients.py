"""The example clients of an export: a C program and do-mpc, against the .casadi functions."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "paper_full"
C_CLIENT = ROOT / "examples" / "c_client"


def _casadi(name: str) -> ca.Function:
    return ca.Function.load(str(MODEL / f"{name}.casadi"))


@pytest.mark.skipif(
    shutil.which("gcc") is None or shutil.which("make") is None, reason="needs gcc and make"
)
def test_c_client_matches_casadi_functions(tmp_path):
    build = tmp_path / "build"
    subprocess.run(
        ["make", "-s", f"MODEL={MODEL}", f"OUT={build}", f"PYTHON={sys.executable}"],
        cwd=C_CLIENT, check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    # an indefinite covariance on purpose: the guarded functions stay finite, in C too
    point = [0.4, -2.0, 0.03, 0.004, 0.004, 0.01, -1.0, 2.0]
    for x, cov_spd in ((point, True), ([1.0, -1.0, 0.01, 0.05, 0.05, 0.01, 0.5, 0.5], False)):
        out = subprocess.run(
            [str(build / "c_client"), *map(repr, x)], check=True, capture_output=True, text=True
        ).stdout
        got = {}
        for line in out.splitlines():
            head, _, values = line.partition(":")
            got[tuple(head.split())] = np.array([float(v) for v in values.split()])
        mean, cov, action = np.array(x[:2]), np.array(x[2:6]).reshape(2, 2, order="F"), x[6:]
        assert np.linalg.eigvalsh(cov).min() > 0 if cov_spd else np.linalg.eigvalsh(cov).min() < 0
        checked = 0
        for name, args in (
            ("state_step_mode0", (mean, cov, action)),
            ("mode_probability_paper", (mean, cov)),
            ("mode_probability_integrated", (mean, cov)),
        ):
            f = _casadi(name)
            for g in (f, f.jacobian()):
                full = [*args, *([0] * (g.n_in() - len(args)))]
                for j, value in enumerate(g.call(full)):
                    assert value.sparsity() == g.sparsity_out(j)
                    ref = np.array(value.nonzeros())  # column-major nonzeros, as printed
                    c = got[(g.name(), g.name_out(j))]
                    assert np.isfinite(c).all()
                    np.testing.assert_allclose(
                        c, ref, rtol=1e-12, atol=1e-12 * max(1, np.abs(ref).max(initial=0))
                    )
                    checked += 1
        assert checked == len(got) == 2 + 6 + 1 + 2 + 1 + 2  # fmt: skip


def _load_example():
    spec = importlib.util.spec_from_file_location(
        "do_mpc_client", ROOT / "examples" / "do_mpc_client.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_do_mpc_client_short_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pytest.importorskip("do_mpc")
        client = _load_example()
        out = client.run(MODEL, horizon=5, steps=2, seed=0)
    assert "moderl_ocp" not in client.__dict__  # casadi and do-mpc only
    assert out["status"] == "Solve_Succeeded"
    assert not out["left_desired_mode"]
    # do-mpc's first plan is the exported step applied to its own actions
    step = _casadi("state_step_mode0")
    first = out["first_plan"]
    mean, cov = first["x0"][:2], first["x0"][2:].reshape(2, 2, order="F")
    for u, planned in zip(first["actions"], first["states"], strict=True):
        mean, cov = (np.array(o) for o in step(mean, cov, u))
        np.testing.assert_allclose(
            planned, np.concatenate([mean.ravel(), cov.ravel(order="F")]), rtol=1e-6, atol=1e-8
        )
    prob = _casadi("mode_probability_paper")
    model, fns = client.load_export(MODEL)
    x = (np.array([0.5, -1.0]), np.eye(2) * 0.01)
    assert float(fns["mode_probability_paper"](*x)) == float(prob(*x))
    # the planned states keep the chance constraint of the exported probability (do-mpc
    # imposes set_nl_cons on x_0..x_{N-1}, not on the terminal state x_N)
    probs = [float(prob(p[:2], p[2:].reshape(2, 2))) for p in first["states"]]
    assert min(probs[:-1]) >= 0.7 - 1e-6, probs
