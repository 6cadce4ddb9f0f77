"""A GPflow SVGP taken apart, and its latent marginals: math on SVGPs alone, for any model
built of them (this module never imports the mixture model).

:func:`inducing_points` and :func:`latent_kernels` are the one place that peels an SVGP's
inducing variable and multi-output kernel; :func:`svgp_marginals` and
:func:`stacked_marginals` are the batched whitened-SE marginals the ELBO and the
predictions use (GPflow's ``predict_f``, without its per-output ``map_fn``).
"""

from __future__ import annotations

from collections.abc import Sequence

import gpflow
import tensorflow as tf
from gpflow.inducing_variables import InducingPoints, SharedIndependentInducingVariables
from gpflow.kernels import MultioutputKernel, SeparateIndependent, SharedIndependent

__all__ = ["inducing_points", "latent_kernels", "stacked_marginals", "svgp_marginals"]


def inducing_points(svgp: gpflow.models.SVGP) -> InducingPoints:
    """The ``InducingPoints`` of ``svgp`` (inside ``SharedIndependentInducingVariables``
    or alone); TypeError for other inducing variables."""
    iv = svgp.inducing_variable
    if isinstance(iv, SharedIndependentInducingVariables):
        iv = iv.inducing_variable
    if type(iv) is not InducingPoints:
        raise TypeError(
            "inducing_variable must be InducingPoints or "
            f"SharedIndependentInducingVariables(InducingPoints); got {type(iv).__name__}"
        )
    return iv


def latent_kernels(svgp: gpflow.models.SVGP) -> list[gpflow.kernels.Kernel]:
    """One kernel per latent GP of ``svgp`` (``num_latent_gps`` of them; a shared kernel
    is the same object each time); TypeError for other multi-output kernels."""
    kern, num = svgp.kernel, svgp.num_latent_gps
    if isinstance(kern, SeparateIndependent):
        return list(kern.kernels)
    if isinstance(kern, SharedIndependent):
        return [kern.kernel] * num
    if isinstance(kern, MultioutputKernel):
        raise TypeError(
            f"multi-output kernel {type(kern).__name__} is not supported; use SharedIndependent "
            "or SeparateIndependent of SquaredExponential kernels"
        )
    return [kern] * num


def _se_parts(svgp: gpflow.models.SVGP) -> tuple[tf.Tensor, ...]:
    """(Z (L, M, D), lengthscales (L, D), variances (L,), q_mu (L', M), q_sqrt (L', M, M));
    L = 1 when every latent GP shares one kernel (it broadcasts over the L' latents)."""
    kernels = latent_kernels(svgp)
    if all(k is kernels[0] for k in kernels):
        kernels = kernels[:1]
    z = inducing_points(svgp).Z
    ell = tf.stack([tf.broadcast_to(k.lengthscales, [z.shape[1]]) for k in kernels])
    var_f = tf.stack([k.variance for k in kernels])
    return tf.tile(z[None], [len(kernels), 1, 1]), ell, var_f, tf.transpose(svgp.q_mu), svgp.q_sqrt


def _whitened_se_marginals(
    z: tf.Tensor,
    ell: tf.Tensor,
    var_f: tf.Tensor,
    q_mu: tf.Tensor,
    q_sqrt: tf.Tensor,
    inputs: tf.Tensor,
) -> tuple[tf.Tensor, tf.Tensor]:
    """Batched whitened-SVGP marginals of L latent SE GPs: mean, variance (L, B).

    Args: Z (L, M, D), lengthscales (L, D), variances (L,), q_mu (L, M),
    q_sqrt (L, M, M) lower triangular, inputs (B, D).
    """
    zs = z / ell[:, None, :]
    xs = inputs[None] / ell[:, None, :]

    def sq_dist(a: tf.Tensor, b: tf.Tensor) -> tf.Tensor:
        a2 = tf.reduce_sum(tf.square(a), axis=-1)[:, :, None]
        b2 = tf.reduce_sum(tf.square(b), axis=-1)[:, None, :]
        return tf.maximum(a2 + b2 - 2.0 * tf.matmul(a, b, transpose_b=True), 0.0)

    kuu = var_f[:, None, None] * tf.exp(-0.5 * sq_dist(zs, zs))
    kuu += gpflow.config.default_jitter() * tf.eye(tf.shape(z)[1], dtype=tf.float64)[None]
    kuf = var_f[:, None, None] * tf.exp(-0.5 * sq_dist(zs, xs))  # (L, M, B)
    a = tf.linalg.triangular_solve(tf.linalg.cholesky(kuu), kuf, lower=True)  # (L, M, B)
    mean = tf.reduce_sum(a * q_mu[:, :, None], axis=1)  # (L, B)
    sa = tf.matmul(q_sqrt, a, transpose_a=True)  # (L, M, B)
    var = (
        var_f[:, None] - tf.reduce_sum(tf.square(a), axis=1) + tf.reduce_sum(tf.square(sa), axis=1)
    )
    return mean, var


def svgp_marginals(svgp: gpflow.models.SVGP, inputs: tf.Tensor) -> tuple[tf.Tensor, tf.Tensor]:
    """Mean and variance (B, L) of a whitened SE-kernel SVGP's latent marginals at (B, D).

    Equal to ``svgp.predict_f(inputs)`` for the model's structures (SE or
    ``SeparateIndependent`` SE kernels, inducing inputs shared by the L latent GPs,
    ``whiten=True``), but batched over the L outputs instead of GPflow's ``map_fn``,
    which makes a training step several times faster.
    """
    mean, var = _whitened_se_marginals(*_se_parts(svgp), inputs)
    mean = tf.transpose(mean)
    if svgp.mean_function is not None:
        mean += svgp.mean_function(inputs)
    return mean, tf.transpose(var)


def stacked_marginals(
    svgps: Sequence[gpflow.models.SVGP], inputs: tf.Tensor
) -> tuple[tf.Tensor, tf.Tensor]:
    """Means and variances (K, B, P) of K SVGPs of P latents each (constant or no mean
    function) at inputs (B, D). When all have the same number of inducing points, the
    K·P latent GPs are computed in one batch."""
    parts = [_se_parts(s) for s in svgps]
    k, p = len(svgps), svgps[0].num_latent_gps
    batched = len({int(z.shape[1]) for z, *_ in parts}) == 1 and all(
        int(ell.shape[0]) == p == s.num_latent_gps
        for (_, ell, *_), s in zip(parts, svgps, strict=True)
    )
    if not batched:  # different sizes, or kernels shared by the latents
        moments = [svgp_marginals(s, inputs) for s in svgps]
        return tf.stack([m for m, _ in moments]), tf.stack([v for _, v in moments])
    mean, var = _whitened_se_marginals(
        *(tf.concat(c, axis=0) for c in zip(*parts, strict=True)), inputs
    )
    consts = tf.stack([_constant(s, p) for s in svgps])  # (K, P)
    mean = tf.transpose(tf.reshape(mean, [k, p, -1]), [0, 2, 1]) + consts[:, None, :]
    return mean, tf.transpose(tf.reshape(var, [k, p, -1]), [0, 2, 1])


def _constant(svgp: gpflow.models.SVGP, p: int) -> tf.Tensor:
    mf = svgp.mean_function
    if mf is None or isinstance(mf, gpflow.functions.Zero):
        return tf.zeros([p], dtype=tf.float64)
    return tf.broadcast_to(tf.reshape(mf.c, [-1]), [p])
