"""Snapshot and export directories: round trips, C code, bad directories, no TensorFlow."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from moderl_ocp.export import (
    ExportFormatError,
    compile_library,
    export_model,
    load_external,
    load_functions,
    load_snapshot,
    numeric,
    save_snapshot,
    state_propagation_step,
)
from moderl_ocp.export.cli import run_export
from moderl_ocp.testing.sparse_gps import random_model_snapshot

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def small():
    return random_model_snapshot(num_inducing=6, num_inducing_gating=7, desired_mode=1, seed=3)


def test_snapshot_round_trip(tmp_path, small):
    snap = random_model_snapshot(num_inducing=6, num_inducing_gating=7, seed=3)
    snap = type(snap)(**{**snap.__dict__, "scenario": {"name": "paper", "horizon": 4}})
    save_snapshot(snap, tmp_path)
    back = load_snapshot(tmp_path)
    assert back.desired_mode == snap.desired_mode and back.gating_sign == snap.gating_sign
    assert back.scenario == {"name": "paper", "horizon": 4}
    for a, b in zip(back.experts + (back.gating,), snap.experts + (snap.gating,), strict=True):
        for key, arr in a.arrays().items():
            np.testing.assert_array_equal(arr, b.arrays()[key])
        assert (a.likelihood, a.whiten, a.jitter) == (b.likelihood, b.whiten, b.jitter)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler (gcc)")
def test_export_directory_and_c_library(tmp_path, small):
    out = export_model(small, tmp_path / "exp", num_points=4)
    model = json.loads((out / "model.json").read_text())
    assert model["desired_mode"] == 1 and model["gating_sign"] == -1.0
    step = model["functions"]["state_step_mode1"]
    assert [i["name"] for i in step["inputs"]] == ["mean", "cov", "action"]
    assert [o["shape"] for o in step["outputs"]] == [[2, 1], [2, 2]]
    assert model["functions"]["gating_entropy_joint"]["inputs"][0]["shape"] == [2, 4]
    # load_snapshot accepts the export directory
    assert load_snapshot(out).desired_mode == 1
    fns = load_functions(out)
    compile_library(out, flags=("-O0",))  # quick to build; the values are checked below
    args = (np.array([0.3, -0.2]), np.array([[0.02, 0.005], [0.005, 0.01]]), np.array([0.4, 0.1]))
    ref = [np.array(o) for o in state_propagation_step(small)(*args)]
    ext = load_external(out, "state_step_mode1")
    for r, c, e in zip(ref, fns["state_step_mode1"](*args), ext(*args), strict=True):
        np.testing.assert_allclose(np.array(c), r, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.array(e), r, rtol=1e-12, atol=1e-15)
    jac, jac_ext = fns["state_step_mode1"].jacobian(), load_external(out, "jac_state_step_mode1")
    outs = fns["state_step_mode1"](*args)
    for a, b in zip(jac(*args, *outs), jac_ext(*args, *outs), strict=True):
        np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-12, atol=1e-14)
    X = np.random.default_rng(0).uniform(-1, 1, (2, 4))
    for name in ("gating_entropy_joint", "mode_probability_integrated"):
        f = fns[name]
        inputs = (X,) if f.n_in() == 1 else (args[0], args[1])
        assert abs(float(load_external(out, name)(*inputs)) - float(f(*inputs))) < 1e-12 * max(
            1.0, abs(float(f(*inputs)))
        )


def test_bad_directories(tmp_path, small):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_snapshot(tmp_path / "nope")
    with pytest.raises(ExportFormatError, match=r"missing \['snapshot.json', 'snapshot.npz'\]"):
        load_snapshot(tmp_path)
    out = export_model(small, tmp_path / "exp", num_points=3, c_code=False)
    # truncated arrays
    bad = tmp_path / "trunc"
    shutil.copytree(out, bad)
    data = (bad / "snapshot.npz").read_bytes()
    (bad / "snapshot.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ExportFormatError, match="snapshot.npz"):
        load_snapshot(bad)
    # corrupt JSON
    bad2 = tmp_path / "json"
    shutil.copytree(out, bad2)
    (bad2 / "snapshot.json").write_text("{not json")
    with pytest.raises(ExportFormatError, match="not valid JSON"):
        load_snapshot(bad2)
    # a missing array / key
    bad3 = tmp_path / "keys"
    shutil.copytree(out, bad3)
    meta = json.loads((bad3 / "snapshot.json").read_text())
    del meta["desired_mode"]
    (bad3 / "snapshot.json").write_text(json.dumps(meta))
    with pytest.raises(ExportFormatError, match="desired_mode"):
        load_snapshot(bad3)
    # a missing .casadi file and a broken one
    bad4 = tmp_path / "fn"
    shutil.copytree(out, bad4)
    (bad4 / "state_step_mode0.casadi").unlink()
    with pytest.raises(ExportFormatError, match="state_step_mode0.casadi"):
        load_functions(bad4)
    (bad4 / "state_step_mode0.casadi").write_text("garbage")
    with pytest.raises(ExportFormatError, match="not a loadable CasADi Function"):
        load_functions(bad4)
    (bad4 / "model.json").unlink()
    with pytest.raises(ExportFormatError, match="no model.json"):
        load_functions(bad4)
    with pytest.raises(ValueError, match="name must be one of the compiled functions"):
        load_external(out, "not_there")


def test_cli_run_export(tmp_path, small):
    save_snapshot(small, tmp_path / "snap")
    assert run_export(str(tmp_path / "snap"), str(tmp_path / "out")) == 0
    assert (tmp_path / "out" / "moderl_model.c").is_file()
    with pytest.raises(ValueError, match="model directory .*missing does not exist"):
        run_export(str(tmp_path / "missing"), str(tmp_path / "out2"))
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "snapshot.json").write_text("{}")
    with pytest.raises(ValueError, match="export of .*broken failed: .*snapshot.json"):
        run_export(str(tmp_path / "broken"), str(tmp_path / "out3"))
    assert not (tmp_path / "out3").exists()


def test_load_and_build_without_tensorflow(tmp_path, small):
    save_snapshot(small, tmp_path)
    code = f"""
import sys
import numpy as np
import moderl_ocp.export as ex
snap = ex.load_snapshot({str(tmp_path)!r})
fns = ex.model_functions(snap, num_points=3)
f = ex.state_propagation_step(snap)
f(np.zeros(2), np.eye(2) * 0.01, np.zeros(2))
assert "tensorflow" not in sys.modules and "gpflow" not in sys.modules, "TF imported"
print("ok")
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


@pytest.mark.parametrize("name", ["paper_d0", "paper_full"])
def test_committed_models(name):
    """The committed artifacts load, carry the paper scenario and agree with the numpy reference."""
    path = MODELS / name
    snap = load_snapshot(path)
    assert snap.scenario["name"] == "paper" and snap.num_experts == 2
    assert snap.experts[0].num_inducing <= 50 and snap.gating.num_inducing <= 90
    fns = load_functions(path)
    step = fns[f"state_step_mode{snap.desired_mode}"]
    s0 = np.array(snap.scenario["start"])
    mean, cov = (np.array(o) for o in step(s0, np.zeros((2, 2)), np.array([0.5, 1.0])))
    rm, rc = numeric.propagate(snap, s0, np.zeros((2, 2)), [0.5, 1.0])
    np.testing.assert_allclose(mean.ravel(), rm, rtol=1e-10)
    np.testing.assert_allclose(cov, rc, rtol=1e-8, atol=1e-7 * np.abs(rc).max())
    # the start state is operable with high probability in both models
    p = float(fns["mode_probability_paper"](s0, np.zeros((2, 2))))
    assert p > 0.9
    if name == "paper_full":  # the turbulent region is known
        inside = np.array([2.0, 0.5])
        assert float(fns["mode_probability_paper"](inside, np.zeros((2, 2)))) < 0.2
        assert snap.metadata["mode_agreement_grid61"] > 0.95


def test_jacobian_of_step_matches_finite_differences():
    snap = random_model_snapshot(num_inducing=10, num_inducing_gating=5, seed=8)
    f = state_propagation_step(snap)
    x = ca.MX.sym("x", 8)
    mu, S, a = x[:2], ca.reshape(x[2:6], 2, 2), x[6:]
    out = f(mu, S, a)
    y = ca.vertcat(out[0], ca.vec(out[1]))
    J = ca.Function("J", [x], [ca.jacobian(y, x)])
    F = ca.Function("F", [x], [y])
    x0 = np.array([0.2, -0.3, 0.05, 0.01, 0.01, 0.04, 0.5, -0.2])
    Jn = np.array(J(x0))
    h = 1e-6
    for i in range(8):
        d = np.zeros(8)
        d[i] = h
        fd = (np.array(F(x0 + d)) - np.array(F(x0 - d))).ravel() / (2 * h)
        np.testing.assert_allclose(Jn[:, i], fd, rtol=1e-5, atol=1e-7)
