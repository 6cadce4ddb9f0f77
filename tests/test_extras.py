"""A missing optional extra is named in one line with its pip command (library and CLI).

A module is made missing by ``sys.modules[name] = None`` (then ``import name`` raises
ModuleNotFoundError and ``importlib.util.find_spec(name)`` is None); the core-only venv of
.ci/run checks the same messages with the packages really absent (test_core_install.py).
"""

from __future__ import annotations

import importlib
import sys
import tomllib
from pathlib import Path

import pytest

from moderl_ocp import extras
from moderl_ocp.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def without(monkeypatch):
    def hide(*names: str) -> None:
        for name in names:
            monkeypatch.setitem(sys.modules, name, None)

    return hide


def test_require_names_the_extra_and_the_pip_command(without):
    without("gpflow")
    with pytest.raises(extras.MissingExtraError) as err:
        extras.require("gpflow", "learn", "training")
    assert str(err.value) == (
        "training needs the 'learn' extra (gpflow is not installed): "
        "pip install 'moderl_ocp[learn]'"
    )
    assert isinstance(err.value, ModuleNotFoundError) and err.value.name == "gpflow"


def test_require_reports_the_missing_dependency_of_the_module(without):
    """gpflow installed but TensorFlow missing: the message names tensorflow."""
    without("tensorflow")
    saved = {  # gpflow is imported afresh here; the loaded one is put back below, so that
        # later tests' models and ``import gpflow`` keep meaning the same classes
        m: sys.modules.pop(m)
        for m in list(sys.modules)
        if m == "gpflow" or m.startswith("gpflow.")
    }
    try:
        with pytest.raises(extras.MissingExtraError, match=r"\(tensorflow is not installed\)"):
            extras.require("gpflow", "learn")
    finally:
        for name in [m for m in sys.modules if m == "gpflow" or m.startswith("gpflow.")]:
            sys.modules.pop(name)
        sys.modules.update(saved)


def test_require_returns_the_module_and_checks_its_arguments():
    assert extras.require("numpy", "learn") is importlib.import_module("numpy")
    with pytest.raises(ValueError, match=r"extra must be one of \['interop', 'learn', "):
        extras.require("numpy", "gpu")


def test_the_dynamics_package_says_so_on_import(without):
    without("gpflow")
    saved = {
        m: sys.modules.pop(m) for m in list(sys.modules) if m.startswith("moderl_ocp.dynamics")
    }
    try:
        with pytest.raises(extras.MissingExtraError, match=r"pip install 'moderl_ocp\[learn\]'"):
            importlib.import_module("moderl_ocp.dynamics")
    finally:
        for m in [m for m in sys.modules if m.startswith("moderl_ocp.dynamics")]:
            sys.modules.pop(m)
        sys.modules.update(saved)


@pytest.mark.parametrize(
    "argv,hidden,message",
    [
        (["run", "--episodes", "1"], ("tensorflow",),
         "the 'learn' extra (tensorflow is not installed): pip install 'moderl_ocp[learn]'"),
        (["demo"], ("tensorflow", "matplotlib"),
         "the 'learn' and 'plot' extras (tensorflow, matplotlib are not installed): "
         "pip install 'moderl_ocp[learn,plot]'"),
        (["sweep", "--seeds", "1"], ("ray",),
         "the 'sweep' extra (ray is not installed): pip install 'moderl_ocp[sweep]'"),
        (["sweep"], ("tensorflow", "ray"),  # sweep brings learn and plot too
         "the 'sweep' extra (tensorflow, ray are not installed): pip install 'moderl_ocp[sweep]'"),
        (["plot", "runs/x"], ("matplotlib",),
         "the 'plot' extra (matplotlib is not installed): pip install 'moderl_ocp[plot]'"),
        (["rollout"], ("matplotlib",),
         "the 'plot' extra (matplotlib is not installed): pip install 'moderl_ocp[plot]'"),
    ],
)  # fmt: skip
def test_cli_commands_name_the_missing_extra(without, capsys, argv, hidden, message):
    without(*hidden)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"moderl-ocp {argv[0]}: error: this command needs {message}"


def test_cli_export_of_a_dynamics_save_names_the_learn_extra(without, capsys, tmp_path):
    """Missing modules found only while a command works are reported the same way."""
    without("gpflow")
    saved = {
        m: sys.modules.pop(m) for m in list(sys.modules) if m.startswith("moderl_ocp.dynamics")
    }
    try:
        model = tmp_path / "dyn"
        model.mkdir()
        (model / "config.json").write_text("{}")
        (model / "params.npz").write_bytes(b"")
        code = main(["export", str(model), "--out", str(tmp_path / "out")])
    finally:
        for m in [m for m in sys.modules if m.startswith("moderl_ocp.dynamics")]:
            sys.modules.pop(m)
        sys.modules.update(saved)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.endswith("(gpflow is not installed): pip install 'moderl_ocp[learn]'"), err
    assert err.startswith("moderl-ocp export: error: ")


def test_extras_table_matches_pyproject():
    """Every module of extras.EXTRAS belongs to a requirement of its extra in pyproject."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    optional = project["optional-dependencies"]
    dist = {"tf_keras": "tf-keras", "tensorflow_probability": "tensorflow-probability",
            "do_mpc": "do-mpc"}  # fmt: skip
    for extra, modules in extras.EXTRAS.items():
        reqs = " ".join(optional[extra])
        for module in modules:
            assert dist.get(module, module) in reqs, (extra, module)
    core = " ".join(project["dependencies"])
    for module in ("tensorflow", "gpflow", "ray", "matplotlib", "do-mpc"):
        assert module not in core
    assert set(optional["all"][0].split("[")[1].rstrip("]").split(",")) == set(extras.EXTRAS)


def test_pyproject_has_an_spdx_license_and_the_setuptools_that_reads_it():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["license"] == "Apache-2.0"
    assert data["build-system"]["requires"] == ["setuptools>=77"]  # PEP 639 strings: 77.0
    assert data["project"]["requires-python"] == ">=3.11,<3.13"
