"""Independent references for the gating network, built from GPflow's own models.

Used by the tests and ``experiments/gating_variance.py`` to judge how far the trained
gating's epistemic variance σ²_h can shrink at the data: a probit GP classifier fitted
to the *true* mode labels is the best any gating with the same prior can do.
"""

from __future__ import annotations

import gpflow
import numpy as np

from moderl_ocp.envs.transitions import Transitions


def exact_probit_classifier_variance(
    data: Transitions,
    states: np.ndarray,
    *,
    desired_mode: int = 0,
    variance: float = 1.0,
    lengthscale: float = 0.8,
    num_inducing: int | None = None,
    maxiter: int = 5000,
) -> np.ndarray:
    """σ²_h at ``states`` (N, Ds) of a probit GP classifier on the true labels of ``data``.

    The kernel is SE with the given fixed ``variance`` and ``lengthscale`` (the paper's
    fixed gating kernel by default); labels are 1 where ``data.modes == desired_mode``.
    With ``num_inducing=None`` the model is GPflow's exact ``VGP`` (O(N³), fine up to a
    few hundred points); otherwise an ``SVGP`` with that many fixed inducing inputs on
    a grid over the data's bounding box (1-D states) or a random subset of the states.
    Both are fitted with L-BFGS to convergence.

    Returns:
        (N,) latent variances of the gating function at ``states``.
    """
    x = np.asarray(data.states, dtype=np.float64)
    labels = (np.asarray(data.modes) == desired_mode).astype(np.float64)[:, None]
    kernel = gpflow.kernels.SquaredExponential(variance=variance, lengthscales=lengthscale)
    likelihood = gpflow.likelihoods.Bernoulli()
    if num_inducing is None:
        model = gpflow.models.VGP((x, labels), kernel, likelihood)
        loss = model.training_loss
    else:
        if x.shape[1] == 1:
            z = np.linspace(x.min(), x.max(), num_inducing)[:, None]
        else:
            rng = np.random.default_rng(0)
            z = x[rng.choice(len(x), size=min(num_inducing, len(x)), replace=False)]
        model = gpflow.models.SVGP(kernel, likelihood, z, num_data=len(x))
        gpflow.set_trainable(model.inducing_variable, False)
        loss = model.training_loss_closure((x, labels))
    gpflow.set_trainable(model.kernel, False)
    gpflow.optimizers.Scipy().minimize(
        loss, model.trainable_variables, options={"maxiter": maxiter}
    )
    return model.predict_f(np.asarray(states, dtype=np.float64))[1].numpy().ravel()
