"""Save and load a :class:`MixtureOfSVGPExperts`: ``params.npz`` + ``config.json``.

``params.npz`` holds the *unconstrained* value of every GPflow parameter, keyed by its
path in :func:`gpflow.utilities.parameter_dict` (e.g. ``.experts[0].kernel.kernels[1]
.lengthscales``), so loading reproduces every parameter bit for bit. ``config.json``
holds the structure (K, Ds, Du, inducing sizes, k*, fixing) and the SHA-256 of
``params.npz``. Both files are written to temporary names and renamed into place,
``params.npz`` first and ``config.json`` last, so a directory with a ``config.json``
always holds a complete, matching pair.
"""

from __future__ import annotations

import hashlib
import io as _io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from gpflow.utilities import parameter_dict

from moderl_ocp.atomic import atomic_write_bytes as _write_atomic
from moderl_ocp.dynamics.components import expert_svgp, gating_svgp
from moderl_ocp.dynamics.model import MixtureOfSVGPExperts

FORMAT = "moderl_ocp.dynamics.MixtureOfSVGPExperts/1"
PARAMS_FILE = "params.npz"
CONFIG_FILE = "config.json"


def save(model: MixtureOfSVGPExperts, directory: str | os.PathLike) -> Path:
    """Write ``model`` to ``directory`` (created if missing); returns the directory path."""
    if not isinstance(model, MixtureOfSVGPExperts):
        raise TypeError(f"model must be a MixtureOfSVGPExperts; got {type(model).__name__}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {key: p.unconstrained_variable.numpy() for key, p in parameter_dict(model).items()}
    buffer = _io.BytesIO()
    np.savez(buffer, **arrays)
    params = buffer.getvalue()
    config = {
        "format": FORMAT,
        **model.config(),
        "params_sha256": hashlib.sha256(params).hexdigest(),
    }
    _write_atomic(directory / PARAMS_FILE, params)
    _write_atomic(directory / CONFIG_FILE, (json.dumps(config, indent=2) + "\n").encode())
    return directory


def load(directory: str | os.PathLike) -> MixtureOfSVGPExperts:
    """Read a model written by :func:`save`; predictions match the saved model exactly."""
    directory = Path(directory)
    config_path, params_path = directory / CONFIG_FILE, directory / PARAMS_FILE
    for path in (config_path, params_path):
        if not path.is_file():
            raise FileNotFoundError(
                f"no saved dynamics model in {directory}: {path.name} is missing"
            )
    config = json.loads(config_path.read_text())
    if config.get("format") != FORMAT:
        raise ValueError(f"{config_path} has format {config.get('format')!r}; expected {FORMAT!r}")
    params = params_path.read_bytes()
    if hashlib.sha256(params).hexdigest() != config["params_sha256"]:
        raise ValueError(f"{params_path} does not match {config_path} (checksum differs)")
    model = _skeleton(config)
    targets = parameter_dict(model)
    with np.load(_io.BytesIO(params)) as data:
        if set(data.files) != set(targets):
            raise ValueError(
                f"{params_path} does not fit the configured structure: missing "
                f"{sorted(set(targets) - set(data.files))}, unexpected "
                f"{sorted(set(data.files) - set(targets))}"
            )
        for key, parameter in targets.items():
            parameter.unconstrained_variable.assign(data[key])
    return model


def _skeleton(config: dict[str, Any]) -> MixtureOfSVGPExperts:
    """A model with the structure of ``config`` and placeholder values (for :func:`load`)."""
    k, ds, du = config["num_experts"], config["state_dim"], config["action_dim"]
    experts = [
        expert_svgp(
            np.zeros((m, ds + du)),
            ds,
            kernel_variance=1.0,
            lengthscale=1.0,
            noise_variance=1.0,
            constant_mean=0.0,
        )
        for m in config["num_inducing_experts"]
    ]
    gating = gating_svgp(
        np.zeros((config["num_inducing_gating"], ds)), k, kernel_variance=1.0,
        lengthscale=1.0, prior_mean=float(config.get("gating_prior_mean", 0.0)),
    )  # fmt: skip
    model = MixtureOfSVGPExperts(
        experts,
        gating,
        state_dim=ds,
        action_dim=du,
        desired_mode=config["desired_mode"],
        fix_gating_kernel=config["fix_gating_kernel"],
        fix_undesired_noise=config["fix_undesired_noise"],
    )
    model._desired_mode_source = config["desired_mode_source"]
    if config.get("fix_gating_variance", False):  # absent in models saved before it existed
        model.set_fix_gating_kernel(model.fix_gating_kernel, variance=True)
    return model
