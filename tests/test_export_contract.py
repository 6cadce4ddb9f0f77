"""model.json is a self-sufficient contract; export directories are never damaged or stale."""

from __future__ import annotations

import json
import shutil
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
    save_snapshot,
)
from moderl_ocp.export import codegen as codegen_module
from moderl_ocp.export import exported as exported_module
from moderl_ocp.export.cli import run_export
from moderl_ocp.export.contract import model_schema
from moderl_ocp.testing.sparse_gps import random_model_snapshot

jsonschema = pytest.importorskip("jsonschema")

MODELS = Path(__file__).resolve().parents[1] / "models"
SHIPPED = sorted(p.parent for p in MODELS.glob("*/model.json"))


@pytest.fixture(scope="module")
def small():
    snap = random_model_snapshot(num_inducing=6, num_inducing_gating=7, seed=3)
    return type(snap)(**{**snap.__dict__, "scenario": {"name": "toy", "dt": 0.1, "horizon": 3}})


def _check_contract(path: Path) -> dict:
    model = json.loads((path / "model.json").read_text())
    jsonschema.validate(model, model_schema())
    for name in model["files"]:
        assert (path / name).is_file(), f"{path}: model.json lists {name}, which is missing"
    for name in model["c_code"]["generated_on_demand"]:
        assert name not in model["files"]
    fns = load_functions(path)
    for name, entry in model["functions"].items():
        f = fns[name]
        assert entry["file"] in model["files"]
        assert [i["name"] for i in entry["inputs"]] == f.name_in()
        assert [list(f.size_in(i)) for i in range(f.n_in())] == [
            i["shape"] for i in entry["inputs"]
        ]
        assert [list(f.size_out(i)) for i in range(f.n_out())] == [
            o["shape"] for o in entry["outputs"]
        ]
        # exactly the covariance inputs carry the PSD requirement
        assert [i["psd"] for i in entry["inputs"]] == [
            i["name"] == "cov" and not name.startswith("sparse_gp") for i in entry["inputs"]
        ]
    assert len(model["state"]) == model["state_dim"] and len(model["action"]) == model["action_dim"]
    return model


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_models_satisfy_the_contract(path):
    model = _check_contract(path)
    assert model["casadi_version"] == ca.__version__
    assert model["dt"] == model["scenario"]["dt"] == 0.2
    assert [s["name"] for s in model["state"]] == ["x", "y"]
    fixed = {p["name"]: p.get("value") for p in model["parameters"]["fixed"]}
    k_bad = 1 - model["desired_mode"]
    assert fixed[f"expert{k_bad}.likelihood.variance"] == [1.0, 1.0]
    assert model["noise_variance"][k_bad] == [1.0, 1.0]
    assert {"gating.kernel.variance", "gating.kernel.lengthscales"} <= fixed.keys()
    assert f"expert{model['desired_mode']}.likelihood.variance" in model["parameters"]["learned"]
    td = model["training_data"]
    assert td["num_transitions"] == model["metadata"]["num_transitions"]
    assert np.all(np.array(td["state_low"]) <= np.array(td["state_high"]))
    # the gating GP's inducing inputs were sampled from (and stay near) the data
    assert model["c_code"]["source"] in model["c_code"]["generated_on_demand"]


def test_fresh_export_satisfies_the_contract(tmp_path, small):
    out = export_model(small, tmp_path / "exp", num_points=4)
    model = _check_contract(out)
    assert model["dt"] == 0.1 and model["parameters"] is None and model["training_data"] is None
    assert [s["name"] for s in model["state"]] == ["s0", "s1"]
    assert "moderl_model.c" in model["files"] and model["c_code"]["source_sha256"]
    named = export_model(
        small,
        tmp_path / "named",
        c_code=False,
        state=[{"name": "p", "unit": "m"}, {"name": "q", "unit": None}],
    )
    model = _check_contract(named)
    assert model["state"][0] == {"name": "p", "unit": "m"}
    assert "moderl_model.c" in model["c_code"]["generated_on_demand"]
    with pytest.raises(ValueError, match="state must be a list of 2"):
        export_model(small, tmp_path / "bad", state=[{"name": "p"}])
    assert not (tmp_path / "bad").exists()


def test_schema_rejects_a_broken_contract(tmp_path, small):
    model = json.loads(
        (export_model(small, tmp_path / "e", c_code=False) / "model.json").read_text()
    )
    for key in ("dt", "casadi_version", "training_data"):
        bad = {k: v for k, v in model.items() if k != key}
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, model_schema())
    bad = json.loads(json.dumps(model))
    bad["dynamics"]["next_state"] = "delta"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, model_schema())


def test_unreadable_casadi_file_names_both_versions(tmp_path, small, monkeypatch):
    out = export_model(small, tmp_path / "e", c_code=False)
    model = json.loads((out / "model.json").read_text())
    model["casadi_version"] = "3.9.7"
    (out / "model.json").write_text(json.dumps(model))

    def old_casadi(_file):
        raise RuntimeError(
            "DeSerialization of FunctionInternal failed. Object written in version 9 but can "
            "only read version 1...8"
        )

    monkeypatch.setattr(ca.Function, "load", staticmethod(old_casadi))
    with pytest.raises(ExportFormatError, match=r"written by casadi 3\.9\.7, installed casadi "):
        load_functions(out)


def test_existing_export_is_refused_unless_forced(tmp_path, small):
    out = export_model(small, tmp_path / "e", c_code=False)
    before = (out / "model.json").read_bytes()
    with pytest.raises(ValueError, match=r"out_dir .*/e' already exists.*overwrite=True"):
        export_model(small, out, c_code=False)
    save_snapshot(small, tmp_path / "snap")
    with pytest.raises(ValueError, match=f"--out {out} already exists; pass --force"):
        run_export(str(tmp_path / "snap"), str(out))
    assert (out / "model.json").read_bytes() == before
    (out / "user_file.txt").write_text("mine")
    assert run_export(str(tmp_path / "snap"), str(out), force=True) == 0
    assert not (out / "user_file.txt").exists()  # --force replaces the directory wholly
    assert (out / "moderl_model.c").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs left


def test_failed_export_leaves_nothing_behind(tmp_path, small, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(codegen_module, "model_contract", boom)
    target = tmp_path / "new" / "deeper" / "exp"
    with pytest.raises(RuntimeError, match="disk full"):
        export_model(small, target, c_code=False)
    assert list(tmp_path.iterdir()) == []  # no empty directories, no temp directories
    monkeypatch.undo()
    old = export_model(small, tmp_path / "old", c_code=False)
    before = sorted(p.name for p in old.iterdir())
    monkeypatch.setattr(codegen_module, "model_contract", boom)
    with pytest.raises(RuntimeError):
        export_model(small, old, c_code=False, overwrite=True)
    assert sorted(p.name for p in old.iterdir()) == before  # the old export is intact
    assert [p.name for p in tmp_path.iterdir()] == ["old"]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler (gcc)")
def test_stale_library_is_never_loaded(tmp_path, monkeypatch):
    a = random_model_snapshot(num_inducing=5, num_inducing_gating=4, seed=11)
    b = random_model_snapshot(num_inducing=5, num_inducing_gating=4, seed=12)
    x = (np.array([0.1, 0.2]), np.eye(2) * 0.01, np.array([0.3, -0.1]))
    out = export_model(a, tmp_path / "e", num_points=2)
    old_lib = compile_library(out, flags=("-O0",))  # -O0: the test is about which code runs
    va = np.array(load_external(out, "state_step_mode0", flags=("-O0",))(*x)[0])
    saved = tmp_path / "old.so"
    shutil.copyfile(old_lib, saved)
    shutil.copyfile(old_lib.with_name(old_lib.name + ".source-sha256"), tmp_path / "old.sha")
    export_model(b, out, num_points=2, overwrite=True)
    vb_ref = np.array(load_functions(out)["state_step_mode0"](*x)[0])
    assert not np.allclose(va, vb_ref)
    # an earlier export's library (and its stamp) left in the new directory is not loaded
    shutil.copyfile(saved, out / "libmoderl_model.so")
    shutil.copyfile(tmp_path / "old.sha", out / "libmoderl_model.so.source-sha256")
    vb = np.array(load_external(out, "state_step_mode0", flags=("-O0",))(*x)[0])
    np.testing.assert_allclose(vb, vb_ref, rtol=1e-12, atol=1e-14)
    # a library without a stamp is rebuilt as well (the rebuild itself is checked above)
    shutil.copyfile(saved, out / "libmoderl_model.so")
    (out / "libmoderl_model.so.source-sha256").unlink()

    class Rebuilt(Exception):
        pass

    def rebuild(_path, **_):
        raise Rebuilt

    monkeypatch.setattr(exported_module, "compile_library", rebuild)
    with pytest.raises(Rebuilt):
        load_external(out, "state_step_mode0", flags=("-O0",))
