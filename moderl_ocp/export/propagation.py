"""Cheaper state-propagation steps than exact moment matching.

Both have the signature of :func:`moderl_ocp.export.moments.state_propagation_step`:
``(mean (Ds, 1), cov (Ds, Ds), action (Du, 1)) -> (mean_next (Ds, 1), cov_next (Ds, Ds))``
for s' = s + f_k(s, a) + ε, with μ_f, σ²_f the sparse GP's marginal posterior at the mean
input x̄ = (mean, action) and J = ∂μ_f/∂s at x̄:

* ``linearized`` (first-order Taylor of the GP mean, as in GP-MPC / safe-control-gym)::

      mean_next = mean + μ_f(x̄)
      cov_next  = (I + J) Σ (I + J)ᵀ + diag(σ²_f(x̄)) + diag(noise_k)

* ``mean`` (no propagation of the state uncertainty through the dynamics)::

      mean_next = mean + μ_f(x̄)
      cov_next  = Σ + diag(σ²_f(x̄)) + diag(noise_k)

  (Σ only accumulates the one-step predictive variances, so it stays positive definite
  and the back-off sqrt(diag Σ) stays smooth.)

Their errors against Monte Carlo are measured in ``tests/test_ocp_scaling.py`` and stated
in docs/ocp.md.
"""

from __future__ import annotations

import casadi as ca

from moderl_ocp.export.moments import step_inputs
from moderl_ocp.export.snapshots import ModelSnapshot
from moderl_ocp.export.sparse_gp import sparse_gp_expr

__all__ = ["PROPAGATIONS", "approximate_propagation_step"]

PROPAGATIONS = ("exact", "linearized", "mean")
"""Names of the state-propagation variants (``exact`` = moment matching)."""


def approximate_propagation_step(
    snapshot: ModelSnapshot, kind: str, mode: int | None = None, name: str | None = None
) -> ca.Function:
    """The ``linearized`` or ``mean`` propagation step of expert ``mode`` (see module doc).

    Args:
        snapshot: the model; kind: ``linearized`` or ``mean``.
        mode: the expert k (None → ``snapshot.desired_mode``).
        name: the Function's name (default ``state_step_{kind}_mode{k}``).

    Raises:
        ValueError: an unknown ``kind``.
    """
    if kind not in ("linearized", "mean"):
        raise ValueError(f"kind must be 'linearized' or 'mean'; got {kind!r}")
    snapshot, gp, k, mu, S_in, a = step_inputs(snapshot, mode)
    Ds = snapshot.state_dim
    S = 0.5 * (S_in + S_in.T)
    m, v = sparse_gp_expr(gp, ca.vertcat(mu, a))
    noise = ca.diag(ca.DM(gp.likelihood_variance) + v)
    if kind == "linearized":
        F = ca.DM.eye(Ds) + ca.jacobian(m, mu)
        cov_next = ca.mtimes([F, S, F.T]) + noise
    else:
        cov_next = S + noise
    return ca.Function(
        name or f"state_step_{kind}_mode{k}",
        [mu, S_in, a],
        [mu + m, cov_next],
        ["mean", "cov", "action"],
        ["mean_next", "cov_next"],
    )
