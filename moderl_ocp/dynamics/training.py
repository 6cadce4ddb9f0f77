"""Training: minibatch Adam on the ELBO, one compiled ``tf.function`` per epoch, early stopping."""

from __future__ import annotations

import logging
import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
import tensorflow as tf
from tqdm.auto import tqdm

from moderl_ocp.dynamics import elbo as elbo_lib
from moderl_ocp.dynamics._checks import as_matrix
from moderl_ocp.dynamics.model import MixtureOfSVGPExperts

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainingSettings:
    """Settings of :func:`train` (defaults: paper Table 1 / App. C)."""

    learning_rate: float = 0.01
    """Adam step size."""
    adam_epsilon: float = 1e-8
    """Adam's ε."""
    batch_size: int = 64
    """Minibatch size B; the last batch of an epoch holds the remaining N mod B points."""
    max_epochs: int = 20_000
    """Upper bound on the number of epochs (passes over the shuffled data)."""
    patience: int = 50
    """Early stopping: stop after this many epochs without improving the best epoch loss."""
    min_delta: float = 0.0
    """Early stopping: an epoch improves when its loss is below best − min_delta."""
    estimator: str = "auto"
    """ELBO estimator: "quadrature" (deterministic Gauss–Hermite, K = 2), "monte_carlo"
    (the paper's), or "auto" (quadrature when K = 2 and the grid is small, else MC)."""
    num_quadrature_points: int = 3
    """Gauss–Hermite nodes per Gaussian dimension (the grid has n**(1 + K·P) nodes)."""
    num_gating_samples: int = 1
    """Monte Carlo samples of the gating function(s) h per point (paper: 1)."""
    num_expert_samples: int = 1
    """Monte Carlo samples of every expert f_k per point (paper: 1)."""
    progress_bar: bool = True
    """Show a tqdm progress bar with the epoch ELBO (only when stderr is a terminal)."""
    seed: int = 0
    """Seed of the minibatch shuffling and the Monte Carlo samples; each ``train`` call
    restarts the stream from it (changing it does not recompile)."""

    def __post_init__(self) -> None:
        for name in ("learning_rate", "adam_epsilon"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"TrainingSettings.{name} must be a finite number > 0; got {value!r}"
                )
        for name, minimum in (
            ("batch_size", 1),
            ("max_epochs", 1),
            ("patience", 1),
            ("num_quadrature_points", 1),
            ("num_gating_samples", 1),
            ("num_expert_samples", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(
                    f"TrainingSettings.{name} must be an integer >= {minimum}; got {value!r}"
                )
        if not (isinstance(self.min_delta, int | float) and math.isfinite(self.min_delta)):
            raise ValueError(
                f"TrainingSettings.min_delta must be a finite number; got {self.min_delta!r}"
            )
        if self.min_delta < 0:
            raise ValueError(f"TrainingSettings.min_delta must be >= 0; got {self.min_delta!r}")
        if self.estimator not in elbo_lib.ESTIMATORS:
            raise ValueError(
                f"TrainingSettings.estimator must be one of {elbo_lib.ESTIMATORS}; got {self.estimator!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"TrainingSettings.seed must be an int; got {self.seed!r}")


#: Settings that shape the optimiser or the compiled graph; the others (epochs, patience,
#: min_delta, progress bar, seed) can change between train() calls without a new trainer.
_GRAPH_FIELDS = (
    "learning_rate",
    "adam_epsilon",
    "batch_size",
    "estimator",
    "num_quadrature_points",
    "num_gating_samples",
    "num_expert_samples",
)


def _graph_key(settings: TrainingSettings) -> tuple:
    return tuple(getattr(settings, name) for name in _GRAPH_FIELDS)


class _Trainer:
    """The optimiser, random generator and compiled epoch function for one model/settings."""

    def __init__(self, model: MixtureOfSVGPExperts, settings: TrainingSettings) -> None:
        self.settings = settings
        self.variables = tuple(model.trainable_variables)
        self.estimator = elbo_lib.resolve_estimator(
            model, settings.estimator, settings.num_quadrature_points
        )
        self.optimizer = tf.keras.optimizers.Adam(
            learning_rate=settings.learning_rate, epsilon=settings.adam_epsilon
        )
        self.optimizer.build(list(self.variables))
        self.generator = tf.random.Generator.from_seed(settings.seed)
        options = {
            "estimator": self.estimator,
            "num_quadrature_points": settings.num_quadrature_points,
            "num_gating_samples": settings.num_gating_samples,
            "num_expert_samples": settings.num_expert_samples,
            "generator": self.generator,
        }
        batch_size = settings.batch_size
        variables, optimizer, generator = self.variables, self.optimizer, self.generator
        d, p = model.input_dim, model.state_dim
        # a weak reference: the model owns its trainer, and the trainer must not own it back
        model_ref = weakref.ref(model)

        # autograph=False: the loop is an explicit tf.while_loop, and converting GPflow's
        # and TFP's Python code with autograph took most of the tracing time.
        @tf.function(
            autograph=False,
            input_signature=[
                tf.TensorSpec([None, d], tf.float64),
                tf.TensorSpec([None, p], tf.float64),
            ],
        )
        def run_epoch(inputs: tf.Tensor, targets: tf.Tensor) -> tf.Tensor:
            n = tf.shape(inputs)[0]
            order = tf.argsort(generator.uniform([n], dtype=tf.float64))
            num_batches = (n + batch_size - 1) // batch_size

            def step(i: tf.Tensor, total: tf.Tensor) -> tuple[tf.Tensor, tf.Tensor]:
                idx = order[i * batch_size : tf.minimum((i + 1) * batch_size, n)]
                x, y = tf.gather(inputs, idx), tf.gather(targets, idx)
                with tf.GradientTape(watch_accessed_variables=False) as tape:
                    tape.watch(variables)
                    loss = -elbo_lib.elbo(model_ref(), x, y, num_data=n, **options)
                grads = tape.gradient(loss, variables)
                optimizer.apply_gradients(zip(grads, variables, strict=True))
                return i + 1, total + loss

            _, total = tf.while_loop(
                lambda i, _: i < num_batches, step, (tf.constant(0), tf.constant(0.0, tf.float64))
            )
            return total / tf.cast(num_batches, tf.float64)

        self.run_epoch = run_epoch

    def matches(self, model: MixtureOfSVGPExperts, settings: TrainingSettings) -> bool:
        """True when this trainer can be reused (same graph settings and trainable variables)."""
        current = tuple(model.trainable_variables)
        return (
            _graph_key(settings) == _graph_key(self.settings)
            and len(current) == len(self.variables)
            and all(a is b for a, b in zip(current, self.variables, strict=True))
        )


def _trainer_of(model: MixtureOfSVGPExperts) -> _Trainer | None:
    """The trainer the model owns (``model.trainer``), None before its first training."""
    return model.trainer


def _trainer_for(model: MixtureOfSVGPExperts, settings: TrainingSettings) -> _Trainer:
    """The model's own trainer, reused by later train() calls so that Adam's state and the
    compiled graph carry over (the data set may grow: the graph has a None batch axis).
    Changing a _GRAPH_FIELDS setting or the trainable set gives it a new one (fresh Adam)."""
    trainer = _trainer_of(model)
    if trainer is None or not trainer.matches(model, settings):
        trainer = _Trainer(model, settings)
        model.trainer = trainer
    return trainer


def optimizer_state(model: MixtureOfSVGPExperts) -> dict[str, np.ndarray]:
    """The Adam state (step count and moment estimates) of ``model``'s trainer, as arrays
    named ``adam_000``, ``adam_001``, …; empty if the model has not been trained yet.

    Save it next to the model (:func:`moderl_ocp.dynamics.save` holds the parameters only)
    and give it to :func:`restore_optimizer_state` after loading, so that training
    continues exactly as if the process had not stopped.
    """
    trainer = _trainer_of(model)
    # a trainer whose variables are no longer the model's trainable set (e.g. k* was
    # determined after the first training, which changes what is fixed) is stale: the next
    # train() starts a fresh Adam, so there is no state to carry over
    if trainer is None or not trainer.matches(model, trainer.settings):
        return {}
    return {f"adam_{i:03d}": v.numpy() for i, v in enumerate(trainer.optimizer.variables)}


def reset_optimizer_state(model: MixtureOfSVGPExperts) -> None:
    """Zero the Adam moments and step count of ``model``'s trainer (keeping its compiled
    graph), e.g. after :func:`moderl_ocp.dynamics.inducing.refresh_gating_inducing` has
    moved variables to values the old moments no longer describe."""
    trainer = _trainer_of(model)
    if trainer is None:
        return
    for var in trainer.optimizer.variables:
        var.assign(tf.zeros_like(var))


def restore_optimizer_state(
    model: MixtureOfSVGPExperts,
    state: dict[str, np.ndarray],
    settings: TrainingSettings | None = None,
) -> None:
    """Give ``model`` a trainer for ``settings`` whose Adam state is ``state`` (from
    :func:`optimizer_state` of a model with the same structure and trainable set).

    Raises:
        ValueError: ``state`` does not fit the optimizer (count or shapes differ).
    """
    if settings is None:
        settings = TrainingSettings()
    trainer = _trainer_for(model, settings)
    variables = list(trainer.optimizer.variables)
    names = [f"adam_{i:03d}" for i in range(len(variables))]
    if sorted(state) != names:
        raise ValueError(
            f"optimizer state has {len(state)} arrays; this model's Adam has {len(variables)}"
        )
    for name, var in zip(names, variables, strict=True):
        value = np.asarray(state[name])
        if tuple(value.shape) != tuple(var.shape):
            raise ValueError(
                f"optimizer state {name} has shape {value.shape}; expected {tuple(var.shape)}"
            )
    for name, var in zip(names, variables, strict=True):
        var.assign(np.asarray(state[name], dtype=var.dtype.as_numpy_dtype))


def check_transitions(
    model: MixtureOfSVGPExperts, transitions: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Validated (N, D) inputs and (N, P) targets Δs of ``transitions`` for ``model``."""
    from moderl_ocp.envs.transitions import Transitions

    if not isinstance(transitions, Transitions):
        raise TypeError(
            f"transitions must be a moderl_ocp.envs.Transitions; got {type(transitions).__name__}"
        )
    if transitions.state_dim != model.state_dim or transitions.action_dim != model.action_dim:
        raise ValueError(
            f"transitions have (Ds={transitions.state_dim}, Du={transitions.action_dim}) but the "
            f"model expects (Ds={model.state_dim}, Du={model.action_dim})"
        )
    if len(transitions) == 0:
        raise ValueError("transitions is empty; train needs at least one transition")
    inputs = as_matrix("transitions.inputs", transitions.inputs, model.input_dim)
    targets = as_matrix("transitions.deltas", transitions.deltas, model.state_dim)
    return inputs, targets


def train(
    model: MixtureOfSVGPExperts,
    transitions: Any,
    settings: TrainingSettings | None = None,
) -> np.ndarray:
    """Fit ``model`` to ``transitions`` by maximising the ELBO; returns the loss history.

    Training continues from the model's current parameters (and, when ``settings`` are
    unchanged, from the previous call's Adam state), so the MBRL loop can call it again
    after every episode with the grown data set without recompiling.

    If the model's desired mode is still pending (built with ``desired_mode=None``), it
    is determined at the end of this call as the expert with the highest mean
    Pr(α = k | s) over ``transitions`` and never changed afterwards.

    Args:
        model: the mixture to train (modified in place).
        transitions: a ``moderl_ocp.envs.Transitions`` with the model's dimensions.
        settings: the optimiser/early-stopping settings (defaults if ``None``).

    Returns:
        (E,) the negative ELBO of each epoch (mean over its minibatches).

    Raises:
        TypeError / ValueError: bad arguments (before any training).
        FloatingPointError: the loss became NaN or inf.
    """
    if not isinstance(model, MixtureOfSVGPExperts):
        raise TypeError(f"model must be a MixtureOfSVGPExperts; got {type(model).__name__}")
    if settings is None:
        settings = TrainingSettings()
    if not isinstance(settings, TrainingSettings):
        raise TypeError(f"settings must be a TrainingSettings; got {type(settings).__name__}")
    inputs, targets = check_transitions(model, transitions)
    trainer = _trainer_for(model, settings)
    # every call restarts the shuffling/MC stream from settings.seed (reproducible, also
    # after a checkpoint reload); resetting the generator's state does not retrace
    trainer.generator.reset_from_seed(settings.seed)
    x, y = tf.constant(inputs), tf.constant(targets)
    history: list[float] = []
    best, since_best = math.inf, 0
    # disable=None: no bar when stderr is not a terminal (files, CI), so no \r updates there
    disable = None if settings.progress_bar else True
    with tqdm(total=settings.max_epochs, disable=disable, desc="train") as bar:
        for _ in range(settings.max_epochs):
            loss = float(trainer.run_epoch(x, y).numpy())
            if not math.isfinite(loss):
                raise FloatingPointError(
                    f"training loss became {loss} at epoch {len(history)}; try a smaller "
                    "learning_rate or check the data scale"
                )
            history.append(loss)
            if loss < best - settings.min_delta:
                best, since_best = loss, 0
            else:
                since_best += 1
            bar.update(1)
            bar.set_postfix(elbo=f"{-loss:.4g}", best=f"{-best:.4g}", refresh=False)
            if since_best >= settings.patience:
                break
    logger.info("trained %d epochs on %d transitions; final ELBO %.6g", len(history), len(x), -loss)
    if model.desired_mode_source == "pending":
        _determine_desired_mode(model, inputs[:, : model.state_dim])
    return np.asarray(history)


def _determine_desired_mode(model: MixtureOfSVGPExperts, states: np.ndarray) -> None:
    """Set k* to the expert with the highest mean mode probability on ``states`` (once)."""
    from moderl_ocp.dynamics.predictions import mode_probability

    probs = mode_probability(model, states).mean(axis=0)
    mode = int(np.argmax(probs))
    if mode != model.desired_mode:
        logger.warning(
            "desired mode determined as expert %d (mean Pr %.3f), not the provisional expert %d "
            "whose noise was trainable; the fixing is re-applied for k* = %d",
            mode,
            probs[mode],
            model.desired_mode,
            mode,
        )
    model.set_desired_mode(mode, source="auto")
