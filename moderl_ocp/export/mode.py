"""The probit mode constraint Pr(α = k* | ·) as a CasADi Function (paper Eqs. 14–15, 18b, 28)."""

from __future__ import annotations

import casadi as ca

from moderl_ocp.checks import finite_number
from moderl_ocp.export.moments import _check_snapshot, moment_matching_expr
from moderl_ocp.export.psd import psd_guard
from moderl_ocp.export.snapshots import ModelSnapshot
from moderl_ocp.export.sparse_gp import sparse_gp_expr

__all__ = ["MODE_PROBABILITY_VARIANTS", "mode_probability", "normal_cdf"]

from moderl_ocp.words import MODE_PROBABILITY_VARIANTS  # noqa: E402  (re-exported)


def normal_cdf(x: ca.MX) -> ca.MX:
    """Φ(x) = ½ (1 + erf(x / √2))."""
    return 0.5 * (1.0 + ca.erf(x / ca.sqrt(2.0)))


def require_binary_gating(snapshot: ModelSnapshot) -> None:
    """ValueError unless the model has K = 2 experts and one probit gating GP."""
    if snapshot.num_experts != 2 or snapshot.gating.output_dim != 1:
        raise ValueError(
            "closed-form mode probabilities need K = 2 experts with one probit gating GP; "
            f"got K = {snapshot.num_experts} and {snapshot.gating.output_dim} gating outputs"
        )


def mode_probability(
    snapshot: ModelSnapshot,
    variant: str = "paper",
    name: str | None = None,
    pessimism: float = 0.0,
) -> ca.Function:
    """Pr(α = k* | state distribution) as a CasADi Function.

    Inputs: ``mean`` (Ds, 1), ``cov`` (Ds, Ds). Output: ``prob`` (1, 1).

    * ``paper`` (Eq. 18b): Φ(sign · μ_h(mean) / √(1 + σ²_h(mean))); ``cov`` is unused.
    * ``integrated`` (Eq. 15): the gating GP h(s) for s ~ N(mean, cov) is moment matched
      (exact mean and variance of h), then Φ(sign · E[h] / √(1 + Var[h])). ``cov`` must be
      symmetric PSD; other inputs are guarded by :func:`~moderl_ocp.export.psd.psd_guard`.

    ``sign`` = ``snapshot.gating_sign`` (+1 when k* = 0, as Pr(α = 0 | h) = Φ(h)).

    ``pessimism`` κ ≥ 0 lowers the gating latent by κ epistemic standard deviations:
    Φ((sign · μ_h − κ σ_h) / √(1 + σ²_h)), a lower confidence bound that leaves states the
    data pin down alone (σ_h ≈ 0) and pulls unexplored ones (σ_h ≈ 1) towards 0. κ = 0 is
    the probability itself.

    K ≥ 3 (softmax gating): :func:`moderl_ocp.export.multimode.softmax_mode_probability`
    (``pessimism`` lowers the desired mode's latent h_{k*} there).
    """
    finite_number("pessimism", pessimism, low=0)
    snapshot = _check_snapshot(snapshot)
    if variant not in MODE_PROBABILITY_VARIANTS:
        raise ValueError(f"variant must be one of {MODE_PROBABILITY_VARIANTS}; got {variant!r}")
    if snapshot.num_experts > 2:
        from moderl_ocp.export.multimode import softmax_mode_probability

        return softmax_mode_probability(snapshot, variant, name, pessimism=pessimism)
    require_binary_gating(snapshot)
    Ds = snapshot.state_dim
    mu = ca.MX.sym("mean", Ds, 1)
    S_in = ca.MX.sym("cov", Ds, Ds)
    if variant == "paper":
        m, v = sparse_gp_expr(snapshot.gating, mu)
    else:
        m, v, _ = moment_matching_expr(snapshot.gating, mu, psd_guard(Ds)(S_in))
    lower = snapshot.gating_sign * m
    if pessimism > 0:
        lower = lower - float(pessimism) * ca.sqrt(ca.fmax(v, 0.0))
    prob = normal_cdf(lower / ca.sqrt(1.0 + v))
    return ca.Function(
        name or f"mode_probability_{variant}", [mu, S_in], [prob], ["mean", "cov"], ["prob"]
    )
