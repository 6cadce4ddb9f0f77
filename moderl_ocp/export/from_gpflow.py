"""Convert GPflow SVGPs and the trained mixture into snapshots (GPflow imported lazily)."""

from __future__ import annotations

from typing import Any

import numpy as np

from moderl_ocp.export.kernels import se_kernel
from moderl_ocp.export.snapshots import SUPPORTED_KERNELS, ModelSnapshot, SparseGPSnapshot

__all__ = [
    "from_gpflow_svgp",
    "parameter_record",
    "precompute_posterior",
    "snapshot",
    "training_data_record",
]


def precompute_posterior(
    variance: np.ndarray,
    lengthscales: np.ndarray,
    Z: np.ndarray,
    q_mu: np.ndarray,
    q_sqrt: np.ndarray,
    whiten: bool,
    jitter: float,
) -> tuple[np.ndarray, np.ndarray]:
    """alpha = Kzz⁻¹ m (M, P) and B = Kzz⁻¹ (S − Kzz) Kzz⁻¹ (P, M, M) for each output.

    Args:
        variance: (P,) kernel variances; lengthscales: (P, D); Z: (M, D).
        q_mu: (M, P) variational means; q_sqrt: (P, M, M) lower Cholesky factors.
        whiten: whether (q_mu, q_sqrt) parameterise u = L v (L = chol(Kzz)).
        jitter: added to the diagonal of Kzz (as GPflow does).
    """
    P, M = variance.shape[0], Z.shape[0]
    alpha = np.empty((M, P))
    B = np.empty((P, M, M))
    eye = np.eye(M)
    for p in range(P):
        Kzz = se_kernel(Z, Z, variance[p], lengthscales[p]) + jitter * eye
        L = np.linalg.cholesky(Kzz)
        Linv = np.linalg.solve(L, eye)  # L⁻¹ (lower)
        Lq = np.tril(q_sqrt[p])
        if whiten:
            alpha[:, p] = Linv.T @ q_mu[:, p]
            inner = Lq @ Lq.T - eye
            B[p] = Linv.T @ inner @ Linv
        else:
            Kinv = Linv.T @ Linv
            alpha[:, p] = Kinv @ q_mu[:, p]
            B[p] = Kinv @ (Lq @ Lq.T) @ Kinv - Kinv
        B[p] = 0.5 * (B[p] + B[p].T)
    return alpha, B


def _se_params(kernel: Any, input_dim: int) -> tuple[float, np.ndarray]:
    import gpflow

    if not isinstance(kernel, gpflow.kernels.SquaredExponential):
        raise TypeError(
            f"kernel {type(kernel).__name__} has no closed-form moments; supported kernels: "
            f"{', '.join(SUPPORTED_KERNELS)} (alone, or inside SharedIndependent / "
            "SeparateIndependent)"
        )
    active = kernel.active_dims
    if not (
        isinstance(active, slice)
        and active == slice(None, None, None)
        or np.array_equal(np.asarray(active), np.arange(input_dim))
    ):
        raise ValueError(
            f"kernel active_dims must cover all {input_dim} inputs in order; got {active!r}"
        )
    ls = np.broadcast_to(np.asarray(kernel.lengthscales.numpy(), dtype=np.float64), (input_dim,))
    return float(kernel.variance.numpy()), np.array(ls)


def from_gpflow_svgp(svgp: Any) -> SparseGPSnapshot:
    """A :class:`SparseGPSnapshot` of a ``gpflow.models.SVGP`` with SE kernels.

    Supported: kernel ``SquaredExponential`` (one latent GP or ``num_latent_gps`` copies),
    ``SharedIndependent(SquaredExponential)`` or ``SeparateIndependent([SquaredExponential])``;
    inducing variable ``InducingPoints`` or ``SharedIndependentInducingVariables(InducingPoints)``;
    mean function ``Zero`` or ``Constant``; likelihood ``Gaussian`` (scalar or (P,) variance),
    ``Bernoulli`` with the probit link; ``whiten`` True or
    False; full or diagonal ``q_sqrt``.

    Raises:
        TypeError: for other models, kernels, inducing variables, mean functions or
            likelihoods (the message names what is supported).
    """
    import gpflow

    from moderl_ocp.dynamics.svgp import inducing_points, latent_kernels

    if not isinstance(svgp, gpflow.models.SVGP):
        raise TypeError(f"svgp must be a gpflow.models.SVGP; got {type(svgp).__name__}")
    Z = np.asarray(inducing_points(svgp).Z.numpy(), dtype=np.float64)
    M, D = Z.shape
    q_mu = np.asarray(svgp.q_mu.numpy(), dtype=np.float64)
    P = q_mu.shape[1]
    q_sqrt = np.asarray(svgp.q_sqrt.numpy(), dtype=np.float64)
    if q_sqrt.ndim == 2:  # q_diag: (M, P) standard deviations
        q_sqrt = np.stack([np.diag(q_sqrt[:, p]) for p in range(P)])
    kernels = latent_kernels(svgp)
    if len(kernels) != P:
        raise ValueError(f"the kernel has {len(kernels)} outputs but q_mu has {P} columns")
    params = [_se_params(k, D) for k in kernels]
    variance = np.array([v for v, _ in params])
    lengthscales = np.stack([ls for _, ls in params])
    mean_constant = _mean_constant(svgp.mean_function, P)
    name, lik_var = _likelihood(svgp.likelihood, P)
    jitter = float(gpflow.config.default_jitter())
    whiten = bool(svgp.whiten)
    alpha, B = precompute_posterior(variance, lengthscales, Z, q_mu, q_sqrt, whiten, jitter)
    return SparseGPSnapshot(
        variance=variance,
        lengthscales=lengthscales,
        Z=Z,
        mean_constant=np.array(mean_constant),
        alpha=alpha,
        B=B,
        q_mu=q_mu,
        q_sqrt=q_sqrt,
        likelihood_variance=None if lik_var is None else np.array(lik_var),
        likelihood=name,
        whiten=whiten,
        jitter=jitter,
    )


def _mean_constant(mf: Any, P: int) -> np.ndarray:
    """The (P,) constant of a Zero or Constant mean function."""
    import gpflow

    if isinstance(mf, gpflow.functions.Zero):
        return np.zeros(P)
    if isinstance(mf, gpflow.functions.Constant):
        return np.broadcast_to(np.asarray(mf.c.numpy(), dtype=np.float64).ravel(), (P,))
    raise TypeError(
        f"mean function {type(mf).__name__} is not supported; use gpflow.functions.Zero or "
        "gpflow.functions.Constant"
    )


def _likelihood(lik: Any, P: int) -> tuple[str, np.ndarray | None]:
    """The likelihood's name in the snapshot and its (P,) variance (Gaussian only)."""
    import gpflow

    if isinstance(lik, gpflow.likelihoods.Gaussian):
        var = np.asarray(lik.variance.numpy(), dtype=np.float64).ravel()
        return "gaussian", np.broadcast_to(var, (P,))
    if isinstance(lik, gpflow.likelihoods.Bernoulli):
        if lik.invlink is not gpflow.likelihoods.utils.inv_probit:
            raise TypeError("a Bernoulli likelihood must use the probit link (inv_probit)")
        return "bernoulli_probit", None
    if isinstance(lik, gpflow.likelihoods.Softmax):
        return "softmax", None  # the K >= 3 gating (export/multimode.py)
    raise TypeError(
        f"likelihood {type(lik).__name__} is not supported; use gpflow.likelihoods.Gaussian "
        "(scalar or per-output variance), gpflow.likelihoods.Bernoulli (probit link) or "
        "gpflow.likelihoods.Softmax"
    )


def parameter_record(model: Any) -> dict[str, Any]:
    """Which GPflow parameters of ``model`` were learned (trainable) and which were fixed.

    Returns ``{"learned": [name, ...], "fixed": [{"name": ..., "value": ...}, ...]}`` with
    names such as ``expert1.likelihood.variance`` or ``gating.kernel.lengthscales``; values of
    fixed parameters are listed when they have at most 16 entries.
    """
    import gpflow

    gps = {f"expert{k}": e for k, e in enumerate(model.experts)}
    gps["gating"] = model.gating
    learned: list[str] = []
    fixed: list[dict[str, Any]] = []
    for prefix, gp in gps.items():
        for path, param in gpflow.utilities.parameter_dict(gp).items():
            name = f"{prefix}{path}"
            if param.trainable:
                learned.append(name)
            else:
                value = np.asarray(param.numpy(), dtype=np.float64)
                entry: dict[str, Any] = {"name": name, "shape": list(value.shape)}
                if value.size <= 16:
                    entry["value"] = value.tolist()
                fixed.append(entry)
    return {"learned": learned, "fixed": fixed}


def training_data_record(data: Any) -> dict[str, Any]:
    """Size and bounding box of a training set with ``states`` (N, Ds), ``actions`` (N, Du)
    and ``next_states`` (N, Ds) (e.g. a ``Transitions``): where the model is backed by data."""
    for attr in ("states", "actions", "next_states"):
        if not hasattr(data, attr):
            raise TypeError(
                f"data must have .states, .actions and .next_states (a Transitions); "
                f"got {type(data).__name__}"
            )
    s, a, n = (
        np.asarray(getattr(data, k), dtype=np.float64) for k in ("states", "actions", "next_states")
    )
    if s.ndim != 2 or len(s) == 0 or a.shape[0] != len(s) or n.shape != s.shape:
        raise ValueError(
            f"data must hold N >= 1 transitions of consistent shapes; got states {s.shape}, "
            f"actions {a.shape}, next_states {n.shape}"
        )
    return {
        "num_transitions": int(len(s)),
        "state_low": s.min(0).tolist(),
        "state_high": s.max(0).tolist(),
        "action_low": a.min(0).tolist(),
        "action_high": a.max(0).tolist(),
        "next_state_low": n.min(0).tolist(),
        "next_state_high": n.max(0).tolist(),
    }


def snapshot(
    model: Any, scenario: Any = None, metadata: dict | None = None, data: Any = None
) -> ModelSnapshot:
    """A :class:`ModelSnapshot` of a trained ``MixtureOfSVGPExperts``.

    Args:
        model: an object with ``.experts`` (K GPflow SVGPs on ŝ = (s, a) → Δs), ``.gating``
            (a GPflow SVGP on s; for K = 2 one latent GP with Pr(α = 0 | h) = Φ(h)),
            ``.desired_mode``, ``.state_dim`` and ``.action_dim``.
        scenario: optional ``Scenario`` or its ``to_dict()``; defaults to ``model.scenario``
            when the model has one.
        metadata: optional JSON-serialisable information stored with the snapshot. A
            scenario with ``signals()`` (the quadcopter's ``Scenario``) adds the names and
            units of its state and action entries and the time unit (``state``,
            ``action``, ``time_unit``) where ``metadata`` does not give them.
        data: optional training set (a ``Transitions``); its size and bounding box are
            stored as ``metadata["training_data"]`` (see :func:`training_data_record`).

    ``metadata["parameters"]`` records which parameters were learned and which were fixed
    (:func:`parameter_record`). Both end up in ``model.json`` on export.
    """
    for attr in ("experts", "gating", "desired_mode", "state_dim", "action_dim"):
        if not hasattr(model, attr):
            raise TypeError(
                f"model must be a trained MixtureOfSVGPExperts (with .{attr}); "
                f"got {type(model).__name__}"
            )
    experts = tuple(from_gpflow_svgp(e) for e in model.experts)
    gating = from_gpflow_svgp(model.gating)
    K = len(experts)
    k_star = int(model.desired_mode)
    if K == 2:
        if gating.output_dim != 1:
            raise ValueError(f"for K = 2 the gating GP needs 1 latent GP; got {gating.output_dim}")
        sign = 1.0 if k_star == 0 else -1.0
    else:
        sign = 1.0
    if scenario is None:
        scenario = getattr(model, "scenario", None)
    meta = dict(metadata or {})
    if callable(getattr(scenario, "signals", None)):  # the scenario names its signals
        for key, value in scenario.signals().items():
            meta.setdefault(key, value)
    if scenario is not None and hasattr(scenario, "to_dict"):
        scenario = scenario.to_dict()
    meta["parameters"] = parameter_record(model)
    if data is not None:
        meta["training_data"] = training_data_record(data)
    return ModelSnapshot(
        experts=experts,
        gating=gating,
        desired_mode=k_star,
        state_dim=int(model.state_dim),
        action_dim=int(model.action_dim),
        gating_sign=sign,
        scenario=scenario,
        metadata=meta,
    )
