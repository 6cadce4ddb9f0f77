"""Frozen, framework-free records of trained sparse GPs and of the mixture model.

A :class:`SparseGPSnapshot` holds every hyperparameter and variational parameter of one
sparse variational GP with squared-exponential (ARD) kernels, plus the two matrices
predictions need, precomputed once:

* ``alpha = Kzz⁻¹ m``                (M, P)   so that  mean_p(x) = k_p(x, Z) alpha[:, p] + c_p
* ``B = Kzz⁻¹ (S − Kzz) Kzz⁻¹``      (P, M, M) so that var_p(x) = σ²_p + k_p(x, Z) B_p k_p(Z, x)

(for a whitened posterior, m = L u and S = L Sᵤ Lᵀ with L = chol(Kzz)). Kzz includes the
jitter GPflow adds (``jitter``), so predictions match ``predict_f`` to rounding.

A :class:`ModelSnapshot` bundles the K experts (inputs ŝ = (s, a), outputs Δs) with the
gating GP (inputs s) and the desired mode k*. For K = 2 it stores ``gating_sign`` so that
Pr(α = k* | h) = Φ(gating_sign · h).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SUPPORTED_KERNELS", "SUPPORTED_LIKELIHOODS", "ModelSnapshot", "SparseGPSnapshot"]

#: kernels with closed-form moments that the export supports
SUPPORTED_KERNELS = ("SquaredExponential (RBF), ARD or isotropic",)
#: likelihood names a snapshot may carry
SUPPORTED_LIKELIHOODS = ("gaussian", "bernoulli_probit", "softmax", "none")


def _array(name: str, value: Any, ndim: int) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d array; got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite; got non-finite entries")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class SparseGPSnapshot:
    """One sparse variational GP with P independent SE-ARD latent outputs, as numpy arrays.

    Attributes:
        variance: (P,) kernel signal variance σ²_p of each output.
        lengthscales: (P, D) ARD lengthscales ℓ_p of each output.
        Z: (M, D) inducing inputs (shared by all outputs).
        mean_constant: (P,) constant mean c_p (zeros for a Zero mean function).
        alpha: (M, P) precomputed Kzz⁻¹ m per output.
        B: (P, M, M) precomputed Kzz⁻¹ (S − Kzz) Kzz⁻¹ per output (symmetric).
        q_mu: (M, P) variational mean as stored by GPflow (whitened if ``whiten``).
        q_sqrt: (P, M, M) lower-triangular variational Cholesky factors (as stored).
        likelihood_variance: (P,) Gaussian noise variance, or None for other likelihoods.
        likelihood: "gaussian", "bernoulli_probit", "softmax" (K ≥ 3 gating) or "none".
        whiten: whether q_mu / q_sqrt are whitened.
        jitter: the jitter added to the diagonal of Kzz.
    """

    variance: np.ndarray
    lengthscales: np.ndarray
    Z: np.ndarray
    mean_constant: np.ndarray
    alpha: np.ndarray
    B: np.ndarray
    q_mu: np.ndarray
    q_sqrt: np.ndarray
    likelihood_variance: np.ndarray | None = None
    likelihood: str = "gaussian"
    whiten: bool = True
    jitter: float = 1e-6

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "variance", _array("variance", self.variance, 1))
        set_(self, "lengthscales", _array("lengthscales", self.lengthscales, 2))
        set_(self, "Z", _array("Z", self.Z, 2))
        set_(self, "mean_constant", _array("mean_constant", self.mean_constant, 1))
        set_(self, "alpha", _array("alpha", self.alpha, 2))
        set_(self, "B", _array("B", self.B, 3))
        set_(self, "q_mu", _array("q_mu", self.q_mu, 2))
        set_(self, "q_sqrt", _array("q_sqrt", self.q_sqrt, 3))
        P, M, D = self.variance.shape[0], self.Z.shape[0], self.Z.shape[1]
        expected = {
            "lengthscales": (P, D),
            "mean_constant": (P,),
            "alpha": (M, P),
            "B": (P, M, M),
            "q_mu": (M, P),
            "q_sqrt": (P, M, M),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"SparseGPSnapshot.{name} must have shape {shape} (P={P}, M={M}, D={D}); "
                    f"got {getattr(self, name).shape}"
                )
        if np.any(self.variance <= 0) or np.any(self.lengthscales <= 0):
            raise ValueError("SparseGPSnapshot.variance and .lengthscales must be positive")
        if self.likelihood not in SUPPORTED_LIKELIHOODS:
            raise ValueError(
                f"SparseGPSnapshot.likelihood must be one of {SUPPORTED_LIKELIHOODS}; "
                f"got {self.likelihood!r}"
            )
        if self.likelihood_variance is not None:
            lv = _array("likelihood_variance", self.likelihood_variance, 1)
            if lv.shape != (P,) or np.any(lv <= 0):
                raise ValueError(
                    f"SparseGPSnapshot.likelihood_variance must be ({P},) and positive; got {lv}"
                )
            set_(self, "likelihood_variance", lv)
        elif self.likelihood == "gaussian":
            raise ValueError("a Gaussian-likelihood SparseGPSnapshot needs likelihood_variance")
        set_(self, "whiten", bool(self.whiten))
        set_(self, "jitter", float(self.jitter))

    @property
    def input_dim(self) -> int:
        """D, the input dimension."""
        return int(self.Z.shape[1])

    @property
    def output_dim(self) -> int:
        """P, the number of latent outputs."""
        return int(self.variance.shape[0])

    @property
    def num_inducing(self) -> int:
        """M, the number of inducing inputs."""
        return int(self.Z.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """All arrays by field name (for serialisation)."""
        out = {
            name: getattr(self, name)
            for name in ("variance", "lengthscales", "Z", "mean_constant", "alpha", "B")
        }
        out["q_mu"] = self.q_mu
        out["q_sqrt"] = self.q_sqrt
        if self.likelihood_variance is not None:
            out["likelihood_variance"] = self.likelihood_variance
        return out


@dataclass(frozen=True, eq=False)
class ModelSnapshot:
    """A trained mixture of sparse-GP experts with a GP gating network, as numpy records.

    Attributes:
        experts: K expert snapshots; inputs ŝ = (s, a) of size Ds + Du, outputs Δs (Ds).
        gating: the gating GP snapshot on the states (Ds inputs; 1 latent output for K = 2).
        desired_mode: k*, the mode the agent must stay in.
        state_dim: Ds.
        action_dim: Du.
        gating_sign: for K = 2, ±1 so that Pr(α = k* | h) = Φ(gating_sign · h); the GPflow
            model has Pr(α = 0 | h) = Φ(h), hence +1 for k* = 0 and −1 for k* = 1.
        scenario: optional ``Scenario.to_dict()`` of the task the model was trained on.
        metadata: optional free-form JSON-serialisable information (e.g. training data size).
    """

    experts: tuple[SparseGPSnapshot, ...]
    gating: SparseGPSnapshot
    desired_mode: int
    state_dim: int
    action_dim: int
    gating_sign: float = 1.0
    scenario: dict | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        experts = tuple(self.experts)
        set_(self, "experts", experts)
        if len(experts) < 1 or not all(isinstance(e, SparseGPSnapshot) for e in experts):
            raise TypeError("ModelSnapshot.experts must be a non-empty tuple of SparseGPSnapshot")
        if not isinstance(self.gating, SparseGPSnapshot):
            raise TypeError(
                f"ModelSnapshot.gating must be a SparseGPSnapshot; got {type(self.gating).__name__}"
            )
        Ds, Du = int(self.state_dim), int(self.action_dim)
        set_(self, "state_dim", Ds)
        set_(self, "action_dim", Du)
        for k, e in enumerate(experts):
            if e.input_dim != Ds + Du or e.output_dim != Ds:
                raise ValueError(
                    f"expert {k} maps {e.input_dim} inputs to {e.output_dim} outputs; expected "
                    f"{Ds + Du} (state_dim + action_dim) inputs and {Ds} (state_dim) outputs"
                )
            if e.likelihood_variance is None:
                raise ValueError(f"expert {k} needs a Gaussian likelihood variance")
        if self.gating.input_dim != Ds:
            raise ValueError(
                f"the gating GP has {self.gating.input_dim} inputs; expected state_dim={Ds}"
            )
        if not 0 <= int(self.desired_mode) < len(experts):
            raise ValueError(
                f"ModelSnapshot.desired_mode must be in 0..{len(experts) - 1}; "
                f"got {self.desired_mode}"
            )
        set_(self, "desired_mode", int(self.desired_mode))
        if float(self.gating_sign) not in (1.0, -1.0):
            raise ValueError(f"ModelSnapshot.gating_sign must be +1 or -1; got {self.gating_sign}")
        set_(self, "gating_sign", float(self.gating_sign))
        if self.scenario is not None and not isinstance(self.scenario, dict):
            raise TypeError(
                "ModelSnapshot.scenario must be a dict (a Scenario or Task record) or None; "
                f"got {self.scenario!r} ({type(self.scenario).__name__})"
            )

    @property
    def num_experts(self) -> int:
        """K, the number of dynamic modes."""
        return len(self.experts)

    def expert(self, mode: int | None = None) -> SparseGPSnapshot:
        """The expert of ``mode`` (None → the desired mode)."""
        k = self.desired_mode if mode is None else mode
        if (
            isinstance(k, bool)
            or not isinstance(k, int | np.integer)
            or not 0 <= k < len(self.experts)
        ):
            raise ValueError(
                f"mode must be an int in 0..{len(self.experts) - 1} or None; got {k!r}"
            )
        return self.experts[int(k)]
