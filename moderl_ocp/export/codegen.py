"""Write a model's CasADi Functions to disk: ``.casadi`` files, C sources, ``model.json``.

Layout of an export directory::

    model.json            function names, input/output names and shapes, model constants
    snapshot.npz/.json    the ModelSnapshot (so load_snapshot works on the directory)
    <name>.casadi         every Function, serialised with Function.save
    moderl_model.c/.h     C code of every Function plus jac_<name> of the step, mode
                          probability and entropy Functions (written when c_code=True,
                          otherwise generated from the .casadi files on demand)
    libmoderl_model.so    only after compile_library(directory)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import casadi as ca

from moderl_ocp.export.entropy import ENTROPY_KINDS, gating_entropy
from moderl_ocp.export.io import ExportFormatError, save_snapshot
from moderl_ocp.export.mode import MODE_PROBABILITY_VARIANTS, mode_probability
from moderl_ocp.export.moments import (
    _check_snapshot,
    moment_matching_function,
    state_propagation_step,
)
from moderl_ocp.export.record import ModelSnapshot
from moderl_ocp.export.sparse_gp import sparse_gp_function, sparse_gp_joint_function

__all__ = [
    "C_BASENAME",
    "MODEL_JSON",
    "compile_library",
    "export_model",
    "generate_c",
    "load_external",
    "load_functions",
    "model_functions",
]

MODEL_JSON = "model.json"
EXPORT_FORMAT = "moderl_ocp.export"
EXPORT_VERSION = 1
C_BASENAME = "moderl_model"
DEFAULT_HORIZON = 15


def _horizon(snapshot: ModelSnapshot, num_points: int | None) -> int:
    if num_points is not None:
        if isinstance(num_points, bool) or not isinstance(num_points, int) or num_points < 1:
            raise ValueError(f"num_points must be an int >= 1 (T + 1); got {num_points!r}")
        return num_points
    horizon = (snapshot.scenario or {}).get("horizon", DEFAULT_HORIZON)
    return int(horizon) + 1


def model_functions(
    snapshot: ModelSnapshot, num_points: int | None = None
) -> dict[str, ca.Function]:
    """Every exported Function of a model, by name.

    ``state_step_mode{k}``, ``moment_matching_expert{k}``, ``sparse_gp_expert{k}`` for each
    expert k; ``sparse_gp_gating``, ``sparse_gp_joint_gating`` (N points); for K = 2 also
    ``mode_probability_{paper,integrated}`` and ``gating_entropy_{joint,myopic,aleatoric}``
    (N points). N = ``num_points``, default scenario horizon + 1 (or 16).
    """
    snapshot = _check_snapshot(snapshot)
    N = _horizon(snapshot, num_points)
    fns: dict[str, ca.Function] = {}
    for k, expert in enumerate(snapshot.experts):
        fns[f"state_step_mode{k}"] = state_propagation_step(snapshot, mode=k)
        fns[f"moment_matching_expert{k}"] = moment_matching_function(
            expert, name=f"moment_matching_expert{k}"
        )
        fns[f"sparse_gp_expert{k}"] = sparse_gp_function(expert, name=f"sparse_gp_expert{k}")
    fns["sparse_gp_gating"] = sparse_gp_function(snapshot.gating, name="sparse_gp_gating")
    fns["sparse_gp_joint_gating"] = sparse_gp_joint_function(
        snapshot.gating, num_points=N, output=0, name="sparse_gp_joint_gating"
    )
    if snapshot.num_experts == 2 and snapshot.gating.output_dim == 1:
        for variant in MODE_PROBABILITY_VARIANTS:
            fns[f"mode_probability_{variant}"] = mode_probability(snapshot, variant)
        for kind in ENTROPY_KINDS:
            fns[f"gating_entropy_{kind}"] = gating_entropy(snapshot, kind, num_points=N)
    return fns


def _io(f: ca.Function) -> dict[str, Any]:
    return {
        "inputs": [{"name": f.name_in(i), "shape": list(f.size_in(i))} for i in range(f.n_in())],
        "outputs": [
            {"name": f.name_out(i), "shape": list(f.size_out(i))} for i in range(f.n_out())
        ],
    }


def _with_jacobian(name: str) -> bool:
    return name.startswith(("state_step_", "mode_probability_", "gating_entropy_"))


def _c_function_names(fns: dict[str, ca.Function]) -> list[str]:
    names = []
    for name in fns:
        names.append(name)
        if _with_jacobian(name):
            names.append(f"jac_{name}")
    return names


def _write_c(out: Path, fns: dict[str, ca.Function]) -> Path:
    cg = ca.CodeGenerator(f"{C_BASENAME}.c", {"with_header": True})
    for name, f in fns.items():
        cg.add(f)
        if _with_jacobian(name):
            cg.add(f.jacobian())
    cg.generate(str(out) + os.sep)
    return out / f"{C_BASENAME}.c"


def generate_c(directory: str | os.PathLike) -> Path:
    """(Re)generate ``moderl_model.c/.h`` of an export directory from its ``.casadi`` files."""
    path, _ = _read_model_json(directory)
    return _write_c(path, load_functions(path))


def export_model(
    snapshot: ModelSnapshot,
    out_dir: str | os.PathLike,
    num_points: int | None = None,
    c_code: bool = True,
) -> Path:
    """Write every Function of :func:`model_functions` into ``out_dir``.

    Writes ``<name>.casadi`` files, the snapshot, ``model.json`` and (``c_code=True``) the C
    sources ``moderl_model.c`` / ``moderl_model.h`` with each Function and the Jacobian
    ``jac_<name>`` of the step, mode-probability and entropy Functions. With
    ``c_code=False`` the sources are generated later, from the ``.casadi`` files, by
    :func:`generate_c` or :func:`compile_library`. Returns the directory.
    """
    snapshot = _check_snapshot(snapshot)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    N = _horizon(snapshot, num_points)
    fns = model_functions(snapshot, N)
    save_snapshot(snapshot, out)
    entries: dict[str, Any] = {}
    for name, f in fns.items():
        f.save(str(out / f"{name}.casadi"))
        entries[name] = {"file": f"{name}.casadi", **_io(f)}
    c_info = {
        "source": f"{C_BASENAME}.c",
        "header": f"{C_BASENAME}.h",
        "library": f"lib{C_BASENAME}.so",
        "functions": _c_function_names(fns),
        "build": f"gcc -O2 -shared -fPIC {C_BASENAME}.c -o lib{C_BASENAME}.so -lm",
    }
    if c_code:
        _write_c(out, fns)
    model = {
        "format": EXPORT_FORMAT,
        "version": EXPORT_VERSION,
        "state_dim": snapshot.state_dim,
        "action_dim": snapshot.action_dim,
        "num_experts": snapshot.num_experts,
        "desired_mode": snapshot.desired_mode,
        "gating_sign": snapshot.gating_sign,
        "mode_probability": "Pr(alpha = k*) = Phi(gating_sign * mu_h / sqrt(1 + var_h))",
        "noise_variance": [e.likelihood_variance.tolist() for e in snapshot.experts],
        "num_inducing": {
            **{f"expert{k}": e.num_inducing for k, e in enumerate(snapshot.experts)},
            "gating": snapshot.gating.num_inducing,
        },
        "num_points": N,
        "horizon": N - 1,
        "functions": entries,
        "c_code": c_info,
        "scenario": snapshot.scenario,
        "metadata": snapshot.metadata,
    }
    (out / MODEL_JSON).write_text(json.dumps(model, indent=2))
    return out


def _read_model_json(directory: str | os.PathLike) -> tuple[Path, dict]:
    path = Path(directory)
    if not path.is_dir():
        raise FileNotFoundError(f"export directory {str(path)!r} does not exist")
    mj = path / MODEL_JSON
    if not mj.is_file():
        raise ExportFormatError(f"{str(path)!r} is not an export directory: no {MODEL_JSON}")
    try:
        model = json.loads(mj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExportFormatError(f"{mj} is not valid JSON: {exc}") from exc
    if not isinstance(model, dict) or model.get("format") != EXPORT_FORMAT:
        raise ExportFormatError(f"{mj} is not a {EXPORT_FORMAT!r} file")
    if not isinstance(model.get("functions"), dict):
        raise ExportFormatError(f"{mj} lacks the 'functions' table")
    return path, model


def load_functions(directory: str | os.PathLike) -> dict[str, ca.Function]:
    """Load every ``.casadi`` Function listed in ``model.json`` (no TensorFlow, no C)."""
    path, model = _read_model_json(directory)
    fns = {}
    for name, entry in model["functions"].items():
        file = path / str(entry.get("file", ""))
        if not file.is_file():
            raise ExportFormatError(
                f"{path}: the function file {file.name!r} of {name!r} is missing"
            )
        try:
            fns[name] = ca.Function.load(str(file))
        except RuntimeError as exc:
            raise ExportFormatError(f"{file} is not a loadable CasADi Function: {exc}") from exc
    return fns


def compile_library(
    directory: str | os.PathLike, compiler: str = "gcc", flags: tuple[str, ...] = ("-O2",)
) -> Path:
    """Compile the directory's generated C code into ``libmoderl_model.so``; returns its path."""
    path, model = _read_model_json(directory)
    info = model.get("c_code")
    if not info or "source" not in info or "functions" not in info:
        raise ExportFormatError(f"{path / MODEL_JSON} lacks the 'c_code' table")
    source = path / info["source"]
    if not source.is_file():
        source = generate_c(path)
    if shutil.which(compiler) is None:
        raise FileNotFoundError(f"C compiler {compiler!r} not found on PATH")
    lib = path / info["library"]
    cmd = [compiler, *flags, "-shared", "-fPIC", str(source), "-o", str(lib), "-lm"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{result.stderr[-2000:]}")
    return lib


def load_external(directory: str | os.PathLike, name: str) -> ca.Function:
    """Function ``name`` from the compiled library (compiling it first if needed)."""
    path, model = _read_model_json(directory)
    info = model.get("c_code")
    if not info or "functions" not in info:
        raise ExportFormatError(f"{path / MODEL_JSON} lacks the 'c_code' table")
    if name not in info["functions"]:
        raise ValueError(
            f"name must be one of the compiled functions {info['functions']}; got {name!r}"
        )
    lib = path / info["library"]
    if not lib.is_file():
        lib = compile_library(path)
    return ca.external(name, str(lib))
