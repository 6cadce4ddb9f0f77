"""The per-episode retraining of a ModeRL run (Algorithm 1, line 3) and the checkpoint it
continues from: the model is built on D0 in the first episode; later ones (optionally) move
the gating's inducing inputs onto the visited states and continue training with Adam's
state (kept across the move: a fresh Adam's first steps, about the learning rate on every
parameter, knocked trained 4-state models out of their optimum, so that the start state
fell to Pr(k*) = 0.0004); a failed training falls back to the last checkpoint's model and
Adam state. The checkpoint itself is written by :mod:`moderl_ocp.agent.rundir_write`."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from moderl_ocp.agent import rundir
from moderl_ocp.agent.decisions import gating_kernel_fixing, learns_gating_kernel
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.runfiles import MODEL_DIR, OPTIMIZER_FILE

log = logging.getLogger("moderl_ocp.agent.loop")


def new_model(settings: AgentSettings, data: Any, desired_mode: int | None = None) -> Any:
    """An untrained mixture on ``data`` with the run's sizes and gating settings."""
    from moderl_ocp.dynamics import MixtureOfSVGPExperts

    s = settings.model
    return MixtureOfSVGPExperts.from_transitions(
        data, num_experts=s.num_experts, num_inducing_experts=s.num_inducing_experts,
        num_inducing_gating=s.num_inducing_gating, seed=settings.run.seed,
        desired_mode=desired_mode, gating_lengthscale=s.gating_lengthscale,
        gating_prior_mean=settings.experimental.gating_prior_mean,
        gating_kernel_variance=s.gating_variance,
        fix_gating_kernel=not learns_gating_kernel(settings, False),
    )  # fmt: skip


def training_settings(settings: AgentSettings, episode: int) -> Any:
    """The ``TrainingSettings`` of one episode's retraining (seeded by seed and episode)."""
    from moderl_ocp.dynamics import TrainingSettings

    s = settings.model
    return TrainingSettings(
        max_epochs=s.max_epochs, patience=s.patience, seed=settings.run.seed * 10_000 + episode,
        progress_bar=False,  # the per-episode line is the progress
    )  # fmt: skip


def restore_optimizer(model: Any, ckpt: Path, settings: AgentSettings) -> None:
    """Give a loaded model its Adam state back, so training continues as without the
    reload (checkpoints written before the state was saved have none: fresh Adam)."""
    from moderl_ocp.dynamics import restore_optimizer_state

    path = ckpt / OPTIMIZER_FILE
    if not path.exists():
        log.warning("%s has no %s: training continues with a fresh Adam", ckpt, OPTIMIZER_FILE)
        return
    state = rundir.read_npz(path)
    if not state:  # the model was never trained, or its trainer was stale: fresh Adam
        return
    try:
        restore_optimizer_state(model, state, training_settings(settings, 0))
    except ValueError as err:
        log.warning("%s: %s; training continues with a fresh Adam", path, err)


#: a retraining that puts the start state below this Pr(α = k*) has lost its footing
START_BELIEF = 0.5


def start_probability(model: Any, start: Any) -> float:
    """Pr(α = k* | s0) under the model's gating (the probit of the gating GP's moments for
    K = 2, the softmax's Monte Carlo mean for K ≥ 3)."""
    s0 = np.asarray(start, dtype=np.float64).reshape(1, -1)
    return float(np.asarray(model.predict_mode_probability(s0))[0, model.desired_mode])


def retrain(
    model: Any, data: Any, settings: AgentSettings, episode: int, run_dir: Path,
    desired_mode: int, reached_before: bool = False, violated_before: bool = False,
    start: Any = None,
) -> tuple[Any, float, str]:  # fmt: skip
    """(model, seconds, status) after episode ``episode``'s training on ``data``: status
    ``ok``, or ``failed: …`` with the checkpoint's model (or, before any checkpoint, an
    untrained one for mode ``desired_mode``) kept instead. ``reached_before``: whether an
    episode up to this one reached the target, ``violated_before`` whether the agent
    inferred a violation in one (both for ``gating_kernel``).

    With ``start`` (and ``footing_guard``), a retraining whose model puts the start state
    in another mode (Pr(α = k* | s0) < ½; D0 is collected there, in the desired mode) is
    not kept: it is redone from the checkpoint's model without the inducing refresh
    (status ``retried: …``), and if that model disbelieves its start too, the checkpoint's
    model is kept (status ``failed: …``)."""
    t0 = time.perf_counter()
    guard = start is not None and settings.guard.footing_guard and model is not None
    model, status = _train_once(model, data, settings, episode, run_dir, desired_mode,
                                reached_before, violated_before, settings.model.refresh_inducing)  # fmt: skip
    p = start_probability(model, start) if guard and status == "ok" else 1.0
    if p < START_BELIEF:
        log.warning("episode %d: the retrained model puts the start at Pr(mode %d) = %.4f; "
                    "retraining without the inducing refresh", episode, desired_mode, p)  # fmt: skip
        ckpt = rundir.checkpoint_dir(run_dir)
        if ckpt is not None:
            from moderl_ocp.dynamics import load

            retry = load(ckpt / MODEL_DIR)
            restore_optimizer(retry, ckpt, settings)  # with its Adam state, not a fresh one
            model, status = _train_once(
                retry, data, settings, episode, run_dir, desired_mode, reached_before,
                violated_before, False,
            )  # fmt: skip
            if status == "ok":
                status = f"retried: the refreshed model put the start at Pr = {p:.4f}"
            q = start_probability(model, start)
            if q < START_BELIEF:
                log.warning("episode %d: the retrained model still puts the start at Pr = "
                            "%.4f; keeping the previous model", episode, q)  # fmt: skip
                model = load(ckpt / MODEL_DIR)
                restore_optimizer(model, ckpt, settings)
                status = f"failed: the retrained model put the start at Pr = {q:.4f}"
    return model, time.perf_counter() - t0, status


def _train_once(
    model: Any, data: Any, settings: AgentSettings, episode: int, run_dir: Path,
    desired_mode: int, reached_before: bool, violated_before: bool, refresh: bool,
) -> tuple[Any, str]:  # fmt: skip
    """One retraining (with the inducing refresh if ``refresh``): (model, status)."""
    from moderl_ocp.dynamics import load, train

    if model is None:
        model = new_model(settings, data)  # k* is found on D0 by the first training
    elif refresh:  # Adam's state is kept: zeroing it collapsed 4-state models (docs)
        from moderl_ocp.dynamics import refresh_gating_inducing

        visited = np.vstack([data.states, data.next_states])
        refresh_gating_inducing(model, visited, seed=settings.run.seed + episode)
    fixed, variance_fixed = gating_kernel_fixing(settings, reached_before, violated_before)
    model.set_fix_gating_kernel(fixed, variance=variance_fixed)  # same flags: same trainer
    status = "ok"
    try:
        history = np.asarray(train(model, data, training_settings(settings, episode)), dtype=float)
        if history.size and not np.isfinite(history[-1]):
            raise FloatingPointError(f"training loss became {history[-1]}")
    except Exception as err:  # NaN loss, tf.errors.OpError (e.g. a failed Cholesky), ...
        log.warning(
            "episode %d: training failed (%s: %s); keeping the previous model",
            episode, type(err).__name__, err,
        )  # fmt: skip
        status = f"failed: {type(err).__name__}: {err}"
        ckpt = rundir.checkpoint_dir(run_dir)
        if ckpt is not None:
            model = load(ckpt / MODEL_DIR)
            restore_optimizer(model, ckpt, settings)
        else:  # nothing trained yet: start again from an untrained model
            model = new_model(settings, data, desired_mode=desired_mode)
    return model, status
