"""The GPflow building blocks of the mixture (:class:`~moderl_ocp.dynamics.model.MixtureOfSVGPExperts`):
one expert SVGP, the gating SVGP, its inducing inputs and the initial value of its q(u)."""

from __future__ import annotations

import gpflow
import numpy as np
from gpflow.inducing_variables import InducingPoints, SharedIndependentInducingVariables
from gpflow.kernels import SeparateIndependent, SquaredExponential
from gpflow.utilities import set_trainable

from moderl_ocp.dynamics.svgp import inducing_points, latent_kernels


def expert_svgp(
    inducing_inputs: np.ndarray,
    output_dim: int,
    *,
    kernel_variance: float,
    lengthscale: float,
    noise_variance: float,
    constant_mean: float,
) -> gpflow.models.SVGP:
    """One expert: P independent SE-ARD GPs on ŝ sharing the inducing inputs Z (M_f, D)."""
    input_dim = inducing_inputs.shape[1]
    kernel = SeparateIndependent(
        [
            SquaredExponential(
                variance=kernel_variance, lengthscales=np.full(input_dim, lengthscale)
            )
            for _ in range(output_dim)
        ]
    )
    inducing = SharedIndependentInducingVariables(InducingPoints(inducing_inputs.copy()))
    return gpflow.models.SVGP(
        kernel=kernel,
        likelihood=gpflow.likelihoods.Gaussian(variance=np.full(output_dim, noise_variance)),
        inducing_variable=inducing,
        mean_function=gpflow.functions.Constant(np.full(output_dim, constant_mean)),
        num_latent_gps=output_dim,
        whiten=True,
    )


def gating_svgp(
    inducing_inputs: np.ndarray,
    num_experts: int,
    *,
    kernel_variance: float,
    lengthscale: float,
    prior_mean: float = 0.0,
) -> gpflow.models.SVGP:
    """The gating network on the states: one probit GP (K = 2) or K softmax GPs (K > 2).

    ``prior_mean`` ≠ 0 (K = 2 only) gives h a fixed constant prior mean: far from the data
    Pr(α = 0) = Φ(prior_mean / √(1 + σ²_h)) instead of ½."""
    state_dim = inducing_inputs.shape[1]

    def se() -> SquaredExponential:
        return SquaredExponential(
            variance=kernel_variance, lengthscales=np.full(state_dim, lengthscale)
        )

    if num_experts == 2:
        mean_function = None
        if prior_mean != 0.0:
            mean_function = gpflow.functions.Constant(np.array([float(prior_mean)]))
            set_trainable(mean_function, False)
        return gpflow.models.SVGP(
            kernel=se(),
            likelihood=gpflow.likelihoods.Bernoulli(),
            inducing_variable=InducingPoints(inducing_inputs.copy()),
            mean_function=mean_function,
            num_latent_gps=1,
            whiten=True,
        )
    if prior_mean != 0.0:
        raise ValueError(
            f"gating_prior_mean={prior_mean} is supported for K = 2 (probit gating) only"
        )
    return gpflow.models.SVGP(
        kernel=SeparateIndependent([se() for _ in range(num_experts)]),
        likelihood=gpflow.likelihoods.Softmax(num_experts),
        inducing_variable=SharedIndependentInducingVariables(
            InducingPoints(inducing_inputs.copy())
        ),
        mean_function=None,
        num_latent_gps=num_experts,
        whiten=True,
    )


def gating_inducing_inputs(gating: gpflow.models.SVGP) -> np.ndarray:
    """The gating network's inducing inputs (M_h, Ds)."""
    return inducing_points(gating).Z.numpy()


def init_gating_mean(gating: gpflow.models.SVGP, value: float, prior_mean: float) -> None:
    """Set q(u_h) so that the (unwhitened) gating inducing outputs of mode 0 equal ``value``
    (``prior_mean`` is the fixed constant prior mean of h: u is the deviation from it).

    With ``whiten=True``, u = L v (L = chol K_uu), so v = L⁻¹ ((value − prior_mean) · 1).
    """
    z = gating_inducing_inputs(gating)
    base = latent_kernels(gating)[0]
    kuu = base(z).numpy() + gpflow.config.default_jitter() * np.eye(len(z))
    v = np.linalg.solve(np.linalg.cholesky(kuu), np.full(len(z), value - prior_mean))
    q_mu = np.zeros(gating.q_mu.shape)
    q_mu[:, 0] = v
    gating.q_mu.assign(q_mu)
