"""Dynamics model: a mixture of sparse variational GP experts with a GP gating network.

This is the only package of ``moderl_ocp`` that imports TensorFlow (via GPflow).

Public API:

* :class:`MixtureOfSVGPExperts` — the model (``from_transitions`` builds one from data);
* :class:`TrainingSettings` and :func:`train` — ELBO maximisation with early stopping;
* :func:`save` / :func:`load` — ``params.npz`` + ``config.json`` round trip;
* :func:`optimizer_state` / :func:`restore_optimizer_state` — the Adam state, so that a
  reloaded model trains on exactly as before (checkpoints);
* :func:`refresh_gating_inducing` — move the gating's inducing inputs onto all visited
  states, carrying the posterior over (the MBRL loop's ``refresh_inducing``);
* :mod:`moderl_ocp.dynamics.elbo` — the bound of paper Eq. 12 and its estimators;
* :mod:`moderl_ocp.dynamics.predictions` — numpy predictions (also model methods).
"""

from __future__ import annotations

import os as _os

_os.environ.setdefault("TF_USE_LEGACY_KERAS", "1")  # before TensorFlow is first imported

import numpy as _np  # noqa: E402

from moderl_ocp.extras import require as _require  # noqa: E402

_gpflow = _require("gpflow", "learn", "moderl_ocp.dynamics (training the dynamics model)")

_gpflow.config.set_default_float(_np.float64)

from moderl_ocp.dynamics.inducing import refresh_gating_inducing  # noqa: E402
from moderl_ocp.dynamics.io import load, save  # noqa: E402
from moderl_ocp.dynamics.model import MixtureOfSVGPExperts  # noqa: E402
from moderl_ocp.dynamics.training import (  # noqa: E402
    TrainingSettings,
    optimizer_state,
    reset_optimizer_state,
    restore_optimizer_state,
    train,
)

__all__ = [
    "MixtureOfSVGPExperts",
    "TrainingSettings",
    "load",
    "optimizer_state",
    "refresh_gating_inducing",
    "reset_optimizer_state",
    "restore_optimizer_state",
    "save",
    "train",
]
