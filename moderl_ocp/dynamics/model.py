"""The mixture of SVGP experts with a GP gating network (MoSVGPE, paper §4.1–4.2).

This module only *builds* the model: its structure, initial values and which
parameters are fixed. The bound lives in :mod:`.elbo`, training in :mod:`.training`,
numpy-facing predictions in :mod:`.predictions` and save/load in :mod:`.io`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gpflow
import numpy as np
from gpflow.utilities import set_trainable

from moderl_ocp.dynamics import predictions
from moderl_ocp.dynamics._checks import checked_build_args, positive_int
from moderl_ocp.dynamics.components import (
    expert_svgp,
    gating_inducing_inputs,
    gating_svgp,
    init_gating_mean,
)

if TYPE_CHECKING:
    from moderl_ocp.envs.transitions import Transitions

logger = logging.getLogger(__name__)

#: Where ``desired_mode`` came from: given by the user, or determined automatically on
#: the data of the first :func:`moderl_ocp.dynamics.train` call ("auto"); "pending"
#: until then (k* = 0 is used provisionally for the fixing).
DESIRED_MODE_SOURCES = ("user", "auto", "pending")


class MixtureOfSVGPExperts(gpflow.Module):
    """Mixture of SVGP experts with a GP gating network on the states.

    Attributes:
        experts: K ``gpflow.models.SVGP``, one per dynamic mode, on ŝ = (s, a) (D = Ds + Du)
            predicting Δs (P = Ds): ``SeparateIndependent`` SE-ARD kernels, shared inducing
            inputs Z (M_f, D), ``Constant`` mean (P,), ``Gaussian`` likelihood with a (P,)
            variance, ``whiten=True``.
        gating: one ``gpflow.models.SVGP`` on the states (Ds inputs). K = 2: one latent GP h
            with a probit ``Bernoulli`` likelihood and Pr(α = 0 | s) = Φ(μ_h / √(1 + σ²_h)),
            Pr(α = 1 | s) = 1 − Pr(α = 0 | s). K > 2: K latent GPs with a softmax.

        trainer: what :func:`~moderl_ocp.dynamics.train` keeps between calls, owned by the
            model: Adam's state and the compiled epoch function (None before the first
            training; :func:`~moderl_ocp.dynamics.optimizer_state` reads it).

    Use :meth:`from_transitions` to build one from data. The desired mode k* is
    :attr:`desired_mode`; see there for when it is determined.

    Args:
        experts: the K ≥ 2 expert SVGPs.
        gating: the gating SVGP.
        state_dim: Ds.
        action_dim: Du.
        desired_mode: k* in 0..K−1, or ``None`` to determine it automatically at the end
            of the first :func:`~moderl_ocp.dynamics.train` call.
        fix_gating_kernel: keep the gating kernel hyperparameters fixed (paper §5.1).
        fix_undesired_noise: keep the noise variances of the experts k ≠ k* fixed.
    """

    def __init__(
        self,
        experts: Sequence[gpflow.models.SVGP],
        gating: gpflow.models.SVGP,
        *,
        state_dim: int,
        action_dim: int,
        desired_mode: int | None = None,
        fix_gating_kernel: bool = True,
        fix_undesired_noise: bool = True,
    ) -> None:
        super().__init__(name="MixtureOfSVGPExperts")
        experts = list(experts)
        if len(experts) < 2:
            raise ValueError(f"experts must hold at least 2 SVGPs (K >= 2); got {len(experts)}")
        for k, expert in enumerate(experts):
            if not isinstance(expert, gpflow.models.SVGP):
                raise TypeError(
                    f"experts[{k}] must be a gpflow.models.SVGP; got {type(expert).__name__}"
                )
        if not isinstance(gating, gpflow.models.SVGP):
            raise TypeError(f"gating must be a gpflow.models.SVGP; got {type(gating).__name__}")
        self._state_dim = positive_int("state_dim", state_dim)
        self._action_dim = positive_int("action_dim", action_dim, minimum=0)
        self.experts = experts
        self.gating = gating
        self._fix_gating_kernel = bool(fix_gating_kernel)
        self._fix_gating_variance = False  # with a trained kernel: its variance kept too
        self._fix_undesired_noise = bool(fix_undesired_noise)
        self.trainer: Any = None  # set by dynamics.training.train
        if desired_mode is None:
            self._desired_mode, self._desired_mode_source = 0, "pending"
        else:
            self._desired_mode = self._check_mode(desired_mode)
            self._desired_mode_source = "user"
        self.apply_fixing()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_transitions(
        cls,
        transitions: Transitions,
        num_experts: int = 2,
        num_inducing_experts: int = 50,
        num_inducing_gating: int = 90,
        seed: int | None = 0,
        *,
        desired_mode: int | None = None,
        fix_gating_kernel: bool = True,
        fix_undesired_noise: bool = True,
        expert_kernel_variance: float = 1.0,
        expert_lengthscale: float = 1.0,
        noise_variance: float = 1.0,
        constant_mean: float = 0.0,
        gating_kernel_variance: float = 1.0,
        gating_lengthscale: float = 0.8,
        gating_initial_mean: float = 1.0,
        gating_prior_mean: float = 0.0,
    ) -> MixtureOfSVGPExperts:
        """Build a model whose inducing inputs are sampled from ``transitions``.

        Defaults are the paper's (Table 1). Each expert's Z (M_f, D) is a separate
        uniform subset (without replacement) of the inputs ŝ; the gating Z (M_h, Ds) is
        a uniform subset of the states. The gating variational mean is initialised so
        that h ≈ ``gating_initial_mean`` on the data (favouring expert 0 there; D0 lies
        in the desired mode by assumption), which lets the noise of experts 1..K−1 be
        fixed before k* is known.

        Args:
            transitions: the training data (N ≥ max(M_f, M_h) finite rows).
            num_experts: K ≥ 2.
            num_inducing_experts: M_f per expert.
            num_inducing_gating: M_h.
            seed: seed of the inducing-input subsets.
            desired_mode: k*, or ``None`` (determined at the end of the first ``train``).
            fix_gating_kernel: keep gating kernel variance/lengthscales fixed.
            fix_undesired_noise: keep the noise variances of the experts k ≠ k* fixed.
            expert_kernel_variance: initial σ²_f of every expert kernel.
            expert_lengthscale: initial ARD lengthscales of every expert kernel.
            noise_variance: initial noise variance of every expert and output.
            constant_mean: initial constant mean of every expert and output.
            gating_kernel_variance: σ²_h of the gating kernel(s).
            gating_lengthscale: ARD lengthscales of the gating kernel(s).
            gating_initial_mean: initial value of h (K = 2) or h_0 (K > 2) on the data.
            gating_prior_mean: a fixed constant prior mean of h (K = 2): what the model
                believes about states far from all data (0: Pr = ½ there, the paper).

        Raises:
            TypeError / ValueError: for a non-``Transitions`` argument, non-finite data,
                K < 2, or fewer data points than inducing points.
        """
        num_experts, m_f, m_h, states, inputs, hyper = checked_build_args(
            transitions, num_experts, num_inducing_experts, num_inducing_gating,
            expert_kernel_variance=expert_kernel_variance,
            expert_lengthscale=expert_lengthscale, noise_variance=noise_variance,
            gating_kernel_variance=gating_kernel_variance, gating_lengthscale=gating_lengthscale,
            constant_mean=constant_mean, gating_initial_mean=gating_initial_mean,
            gating_prior_mean=gating_prior_mean,
        )  # fmt: skip
        n, state_dim, action_dim = len(transitions), transitions.state_dim, transitions.action_dim
        rng = np.random.default_rng(seed)
        experts = [
            expert_svgp(
                inputs[rng.choice(n, size=m_f, replace=False)],
                state_dim,
                kernel_variance=hyper["expert_kernel_variance"],
                lengthscale=hyper["expert_lengthscale"],
                noise_variance=hyper["noise_variance"],
                constant_mean=hyper["constant_mean"],
            )
            for _ in range(num_experts)
        ]
        gating = gating_svgp(
            states[rng.choice(n, size=m_h, replace=False)],
            num_experts,
            kernel_variance=hyper["gating_kernel_variance"],
            lengthscale=hyper["gating_lengthscale"],
            prior_mean=hyper["gating_prior_mean"],
        )
        model = cls(
            experts,
            gating,
            state_dim=state_dim,
            action_dim=action_dim,
            desired_mode=desired_mode,
            fix_gating_kernel=fix_gating_kernel,
            fix_undesired_noise=fix_undesired_noise,
        )
        model._init_gating_mean(hyper["gating_initial_mean"])
        return model

    def _init_gating_mean(self, value: float) -> None:
        """Set q(u_h) so that the gating inducing outputs of mode 0 equal ``value``."""
        init_gating_mean(self.gating, value, self.gating_prior_mean)

    # ------------------------------------------------------------------ structure
    @property
    def num_experts(self) -> int:
        """K, the number of experts (dynamic modes)."""
        return len(self.experts)

    @property
    def state_dim(self) -> int:
        """Ds."""
        return self._state_dim

    @property
    def action_dim(self) -> int:
        """Du."""
        return self._action_dim

    @property
    def input_dim(self) -> int:
        """D = Ds + Du, the expert input dimension."""
        return self._state_dim + self._action_dim

    @property
    def num_gating_functions(self) -> int:
        """1 for K = 2 (probit), K for K > 2 (softmax)."""
        return 1 if self.num_experts == 2 else self.num_experts

    @property
    def desired_mode(self) -> int:
        """k*, the expert of the desired (operable) mode.

        Given by the user, or — when built with ``desired_mode=None`` — determined once,
        at the end of the first :func:`~moderl_ocp.dynamics.train` call, as the expert
        with the highest mean Pr(α = k | s) over that call's data (D0), and never changed
        by later ``train`` calls. Until then it is provisionally 0
        (see :attr:`desired_mode_source`).
        """
        return self._desired_mode

    @property
    def desired_mode_source(self) -> str:
        """``"user"``, ``"auto"`` (determined on D0) or ``"pending"`` (not yet trained)."""
        return self._desired_mode_source

    @property
    def fix_gating_kernel(self) -> bool:
        """Whether the gating kernel hyperparameters are kept fixed."""
        return self._fix_gating_kernel

    @property
    def fix_gating_variance(self) -> bool:
        """Whether a trained gating kernel (``fix_gating_kernel`` False) keeps its variance."""
        return self._fix_gating_variance

    def set_fix_gating_kernel(self, fixed: bool, variance: bool = False) -> None:
        """Keep the gating kernel's variance and lengthscales fixed (True) or train them with
        the rest (False; with ``variance`` True the lengthscales only) from the next
        training on (a new trainable set: fresh Adam)."""
        self._fix_gating_kernel = bool(fixed)
        self._fix_gating_variance = bool(variance)
        self.apply_fixing()

    @property
    def fix_undesired_noise(self) -> bool:
        """Whether the noise variances of the experts k ≠ k* are kept fixed."""
        return self._fix_undesired_noise

    @property
    def gating_prior_mean(self) -> float:
        """The gating function's fixed constant prior mean (0 when it has none)."""
        mf = self.gating.mean_function
        # gpflow's Zero is a Constant subclass without a parameter
        if isinstance(mf, gpflow.functions.Constant) and not isinstance(mf, gpflow.functions.Zero):
            return float(np.asarray(mf.c.numpy()).ravel()[0])
        return 0.0

    @property
    def noise_variances(self) -> np.ndarray:
        """(K, P) the experts' Gaussian noise variances σ²_k (aleatoric)."""
        return np.stack([e.likelihood.variance.numpy() for e in self.experts])

    @property
    def num_inducing_experts(self) -> list[int]:
        """M_f of each expert."""
        return [int(e.inducing_variable.inducing_variable.Z.shape[0]) for e in self.experts]

    @property
    def num_inducing_gating(self) -> int:
        """M_h."""
        return int(gating_inducing_inputs(self.gating).shape[0])

    def _check_mode(self, mode: Any) -> int:
        if isinstance(mode, bool) or not isinstance(mode, int | np.integer):
            raise TypeError(
                f"desired_mode must be an int in 0..{self.num_experts - 1}; got {mode!r}"
            )
        if not 0 <= mode < self.num_experts:
            raise ValueError(f"desired_mode must be in 0..{self.num_experts - 1}; got {mode!r}")
        return int(mode)

    def set_desired_mode(self, mode: int, source: str = "user") -> None:
        """Declare k* and re-apply the fixing (the noise of every other expert is fixed)."""
        if source not in DESIRED_MODE_SOURCES:
            raise ValueError(f"source must be one of {DESIRED_MODE_SOURCES}; got {source!r}")
        self._desired_mode = self._check_mode(mode)
        self._desired_mode_source = source
        self.apply_fixing()

    def apply_fixing(self) -> None:
        """Set trainability: gating kernel fixed (if enabled); noise of experts k ≠ k* fixed."""
        set_trainable(self.gating.kernel, not self._fix_gating_kernel)
        if not self._fix_gating_kernel and self._fix_gating_variance:
            # K > 2: a SeparateIndependent group of one kernel per latent
            for kernel in getattr(self.gating.kernel, "kernels", [self.gating.kernel]):
                set_trainable(kernel.variance, False)
        for k, expert in enumerate(self.experts):
            fixed = self._fix_undesired_noise and k != self._desired_mode
            set_trainable(expert.likelihood.variance, not fixed)

    def config(self) -> dict[str, Any]:
        """A JSON-serialisable description of the structure (used by :func:`save`)."""
        return {
            "num_experts": self.num_experts,
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "num_inducing_experts": self.num_inducing_experts,
            "num_inducing_gating": self.num_inducing_gating,
            "desired_mode": self.desired_mode,
            "desired_mode_source": self.desired_mode_source,
            "fix_gating_kernel": self.fix_gating_kernel,
            "fix_gating_variance": self.fix_gating_variance,
            "fix_undesired_noise": self.fix_undesired_noise,
            "gating_prior_mean": self.gating_prior_mean,
        }

    # ------------------------------------------------------------------ predictions
    # Thin wrappers; the implementations (and their shape documentation) live in
    # moderl_ocp.dynamics.predictions.
    def predict_mode_probability(self, states: np.ndarray, **kwargs: Any) -> np.ndarray:
        """(N, Ds) states → (N, K) Pr(α = k | s). See :func:`.predictions.mode_probability`."""
        return predictions.mode_probability(self, states, **kwargs)

    def predict_gating(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, Ds) → mean, variance (N, G) of the gating function(s) h (epistemic)."""
        return predictions.gating_moments(self, states)

    def predict_mode_entropy(self, states: np.ndarray, **kwargs: Any) -> np.ndarray:
        """(N, Ds) → (N,) entropy (nats) of the mode indicator α (aleatoric)."""
        return predictions.mode_entropy(self, states, **kwargs)

    def predict_experts_f(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, D) ŝ → mean, variance (K, N, P) of every f_k (epistemic)."""
        return predictions.experts_f(self, inputs)

    def predict_experts_delta(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, D) ŝ → mean, variance (K, N, P) of Δs under each expert (epistemic + noise)."""
        return predictions.experts_delta(self, inputs)

    def predict_next_state(
        self, states: np.ndarray, actions: np.ndarray, **kwargs: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (N, Ds) of s' under the full mixture."""
        return predictions.next_state_moments(self, states, actions, **kwargs)

    def predict_responsibilities(
        self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray
    ) -> np.ndarray:
        """(N,) transitions → (N, K) Pr(α = k | s, a, s'). See :func:`.predictions.responsibilities`."""
        return predictions.responsibilities(self, states, actions, next_states)

    def sample_next_state(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator | int | None = None
    ) -> np.ndarray:
        """One sample (N, Ds) of s' under the full mixture (mode, then Δs)."""
        return predictions.sample_next_state(self, states, actions, rng=rng)
