"""The ``model.json`` contract: what another tool needs to use an export without moderl_ocp.

:func:`model_contract` builds the dictionary written as ``model.json`` (format version 2);
``model_schema.json`` next to this module is its JSON Schema, and docs/export.md explains
every field. The descriptions of the Functions live here, once.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

import casadi as ca

from moderl_ocp.export.snapshots import ModelSnapshot

__all__ = [
    "EXPORT_FORMAT",
    "EXPORT_VERSION",
    "function_description",
    "model_contract",
    "model_schema",
    "signal_names",
]

EXPORT_FORMAT = "moderl_ocp.export"
EXPORT_VERSION = 2
SCHEMA_FILE = "model_schema.json"

#: names and units of the quadcopter scenarios' signals (paper App. C: s = (x, y), a = (v_x, v_y)),
#: for snapshot files written before ``snapshot()`` recorded them in the metadata
_QUADCOPTER = {
    "state": [{"name": "x", "unit": "m"}, {"name": "y", "unit": "m"}],
    "action": [{"name": "vx", "unit": "m/s"}, {"name": "vy", "unit": "m/s"}],
    "time_unit": "s",
}

_COV_IN = (
    "state covariance; must be symmetric positive semi-definite. Guarded: the Function "
    "uses psd_guard(cov) (symmetrised; a non-PD matrix is replaced by a clipped L D+ L' "
    "factorisation), so any finite input gives finite outputs, and PD inputs pass through "
    "exactly (values and derivatives)"
)

MODE_PROBABILITY_MEANINGS = {
    "paper": (
        "Eq. 18b of the paper: Pr(alpha = k*) = Phi(gating_sign * mu_h(mean) / "
        "sqrt(1 + var_h(mean))), the gating GP evaluated at the state mean only; cov is unused"
    ),
    "integrated": (
        "Eq. 15 of the paper: h(s) for s ~ N(mean, cov) is moment matched (exact E[h] and "
        "Var[h] = E[var_h] + Var[mu_h]); Pr(alpha = k*) = Phi(gating_sign * E[h] / "
        "sqrt(1 + Var[h])). Accounts for the state uncertainty; slower"
    ),
}


def signal_names(
    snapshot: ModelSnapshot,
    state: list[dict[str, Any]] | None = None,
    action: list[dict[str, Any]] | None = None,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], str | None]:
    """Names and units of the state and action entries, in order, and the time unit.

    Precedence: the arguments, then ``snapshot.metadata["state"]``/``["action"]`` (where
    every snapshot ``snapshot()`` makes of a named task carries them), then, for snapshot
    files written before that, the quadcopter names when the scenario is a 2-D quadcopter
    scenario, then
    ``s0, s1, ...`` / ``a0, ...`` with unit ``None`` (unspecified).
    """
    scenario = snapshot.scenario or {}
    quad = (
        snapshot.state_dim == 2
        and snapshot.action_dim == 2
        and "regions" in scenario
        and "dt" in scenario
    )
    out = []
    for kind, given, dim, prefix in (
        ("state", state, snapshot.state_dim, "s"),
        ("action", action, snapshot.action_dim, "a"),
    ):
        entries = given if given is not None else snapshot.metadata.get(kind)
        if entries is None:
            entries = _QUADCOPTER[kind] if quad else [
                {"name": f"{prefix}{i}", "unit": None} for i in range(dim)
            ]  # fmt: skip
        if (
            not isinstance(entries, list | tuple)
            or len(entries) != dim
            or not all(isinstance(e, dict) and isinstance(e.get("name"), str) for e in entries)
        ):
            raise ValueError(
                f"{kind} must be a list of {dim} dicts with a 'name' (str) and a 'unit' "
                f"(str or None); got {entries!r}"
            )
        out.append([{"name": e["name"], "unit": e.get("unit")} for e in entries])
    time_unit = snapshot.metadata.get("time_unit", _QUADCOPTER["time_unit"] if quad else None)
    return out[0], out[1], time_unit


_Words = tuple[str, dict[str, str], dict[str, str], set[str]]  # meaning, ins, outs, psd


def _state_step_words(k: str) -> _Words:
    meaning = (
        f"one moment-matched step of the discrete-time dynamics of mode {k}: "
        f"s_next = s + f_{k}(s, a) + eps_{k} with s ~ N(mean, cov), a deterministic, and "
        f"eps_{k} ~ N(0, diag(noise_variance[{k}])) (App. A.3, Eqs. 30-32). Maps to the "
        "ABSOLUTE next state (not the change); noise is included in cov_next"
    )
    ins = {"mean": "state mean", "cov": _COV_IN, "action": "action (deterministic)"}
    outs = {
        "mean_next": "mean of the next state (absolute; the noise has zero mean)",
        "cov_next": (
            "covariance of the next state: cov + Cov[delta] + C + C' + diag(noise), with "
            "C = Cov(s, delta); includes the process noise"
        ),
    }
    return meaning, ins, outs, {"cov"}


def _moment_matching_words(k: str) -> _Words:
    meaning = (
        f"exact moments of the latent change f_{k}(x) of expert {k} for a Gaussian input "
        "x = (s, a) ~ N(mean, cov) (SE kernels; PILCO / Girard). No noise"
    )
    ins = {"mean": "input mean (state then action)", "cov": _COV_IN.replace("state", "input")}
    outs = {
        "mean": "E[f] (mean constant included)",
        "cov": "Cov[f] of the latent f (no likelihood noise)",
        "io_cov": "Cov(x, f), input-output cross-covariance",
    }
    return meaning, ins, outs, {"cov"}


def _sparse_gp_words(k: str) -> _Words:
    meaning = f"posterior of the latent change f_{k}(s, a) of expert {k} at one input"
    outs = {"mean": "posterior mean of the change", "var": "latent variance (no noise)"}
    return meaning, {"x": "input (state then action)"}, outs, set()


def _mode_probability_words(variant: str) -> _Words:
    meaning = (
        "Pr(alpha = k* | state distribution), the mode chance constraint: "
        + MODE_PROBABILITY_MEANINGS[variant]
    )
    outs = {"prob": "probability of being in the desired mode k*, in [0, 1]"}
    return meaning, {"mean": "state mean", "cov": _COV_IN}, outs, {"cov"}


_ENTROPY_MEANINGS = {
    "joint": (
        "joint entropy term log det(2 pi e (Sigma_h(S, S) + jitter I)) of the gating "
        "function over the trajectory of state means (Eq. 16/25; no factor 1/2)"
    ),
    "myopic": "mean over t of the marginal entropy 0.5 log(2 pi e var_h(s_t))",
    "aleatoric": "mean over t of the Bernoulli entropy of Pr(alpha_t = k* | s_t) (paper variant)",
}


def _entropy_words(kind: str) -> _Words:
    ins = {"means": "state means s_0..s_T, one per column"}
    return (
        _ENTROPY_MEANINGS[kind],
        ins,
        {"entropy": "the exploration term (to be maximised)"},
        set(),
    )


#: exact names of the gating posteriors -> their words
_GATING_WORDS: dict[str, _Words] = {
    "sparse_gp_gating": (
        "posterior of the gating function h(s) at one state",
        {"x": "state"}, {"mean": "mu_h(s)", "var": "var_h(s)"}, set(),
    ),
    "sparse_gp_joint_gating": (
        "joint posterior of the gating function over N states (one per column)",
        {"X": "states, one per column"},
        {"mean": "mu_h at each state", "cov": "joint covariance Sigma_h(X, X)"}, set(),
    ),
}  # fmt: skip
#: name prefix -> (the prefix of the name's last part, its words)
_FAMILY_WORDS = {
    "state_step_mode": ("mode", _state_step_words),
    "moment_matching_expert": ("expert", _moment_matching_words),
    "sparse_gp_expert": ("expert", _sparse_gp_words),
    "mode_probability_": ("", _mode_probability_words),
    "gating_entropy_": ("", _entropy_words),
}


def _function_words(name: str) -> _Words:
    if name in _GATING_WORDS:
        return _GATING_WORDS[name]
    rest = name.rpartition("_")[2]
    for prefix, (part, words) in _FAMILY_WORDS.items():
        if name.startswith(prefix):
            return words(rest.removeprefix(part))
    raise ValueError(f"name must be an exported Function name; got {name!r}")


def function_description(name: str, f: ca.Function) -> dict[str, Any]:
    """``meaning``, ``inputs`` and ``outputs`` (name, shape, meaning, psd) of one exported Function."""
    meaning, ins, outs, psd = _function_words(name)

    def rows(n: int, name_of, size_of, meanings: dict[str, str], inputs: bool) -> list[dict]:
        return [
            {
                "name": name_of(i),
                "shape": list(size_of(i)),
                "meaning": meanings[name_of(i)],
                "psd": inputs and name_of(i) in psd,
            }
            for i in range(n)
        ]

    return {
        "meaning": meaning,
        "inputs": rows(f.n_in(), f.name_in, f.size_in, ins, True),
        "outputs": rows(f.n_out(), f.name_out, f.size_out, outs, False),
    }


#: what every exported step means (``model.json`` "dynamics")
_DYNAMICS = {
    "time": "discrete",
    "step": (
        "s_{t+1} = s_t + f_k(s_t, a_t) + eps_k, eps_k ~ N(0, diag(noise_variance[k])), "
        "k = alpha(s_t) the hidden mode; each expert GP predicts the change f_k"
    ),
    "next_state": "absolute",
    "noise_in_mean_next": False,
    "noise_in_cov_next": True,
    "action_held_for": "one step of length dt (zero-order hold)",
}


def _mode_probability_words_for(
    num_experts: int, functions: dict[str, dict[str, Any]]
) -> tuple[str, dict[str, str]]:
    """The gating formula and the variants' meanings for K modes; for K ≥ 3 (the softmax
    gating of export/multimode.py) the mode-probability Functions' meanings are replaced."""
    if num_experts == 2:
        formula = "Pr(alpha = k* | h) = Phi(gating_sign * h), Phi the standard normal CDF"
        return formula, dict(MODE_PROBABILITY_MEANINGS)
    from moderl_ocp.export.multimode import SOFTMAX_FORMULA, SOFTMAX_MEANINGS

    for name, text in SOFTMAX_MEANINGS.items():
        if name in functions:
            functions[name]["meaning"] = text
    variants = {v: SOFTMAX_MEANINGS[f"mode_probability_{v}"] for v in ("paper", "integrated")}
    return SOFTMAX_FORMULA, variants


def model_contract(
    snapshot: ModelSnapshot,
    fns: dict[str, ca.Function],
    num_points: int,
    c_info: dict[str, Any],
    files: list[str],
    state: list[dict[str, Any]] | None = None,
    action: list[dict[str, Any]] | None = None,
    dt: float | None = None,
) -> dict[str, Any]:
    """The ``model.json`` dictionary (format version :data:`EXPORT_VERSION`)."""
    from moderl_ocp import __version__

    scenario = snapshot.scenario or {}
    if dt is None:
        dt = scenario.get("dt", snapshot.metadata.get("dt"))
    if dt is not None and not (isinstance(dt, int | float) and dt > 0):
        raise ValueError(f"dt must be a positive number (the time step) or None; got {dt!r}")
    states, actions, time_unit = signal_names(snapshot, state, action)
    meta = dict(snapshot.metadata)
    parameters = meta.pop("parameters", None)
    training = meta.pop("training_data", None)
    for key in ("state", "action", "time_unit", "dt"):
        meta.pop(key, None)
    K = snapshot.num_experts
    functions = {}
    for name, f in fns.items():
        functions[name] = {"file": f"{name}.casadi", **function_description(name, f)}
    formula, variants = _mode_probability_words_for(K, functions)
    return {
        "format": EXPORT_FORMAT,
        "version": EXPORT_VERSION,
        "casadi_version": ca.__version__,
        "moderl_ocp_version": __version__,
        "state": states,
        "action": actions,
        "state_dim": snapshot.state_dim,
        "action_dim": snapshot.action_dim,
        "dt": None if dt is None else float(dt),
        "time_unit": time_unit,
        "dynamics": dict(_DYNAMICS),
        "num_experts": K,
        "desired_mode": snapshot.desired_mode,
        "gating_sign": snapshot.gating_sign,
        "mode_probability": {
            "formula": formula,
            "variants": variants,
        },
        "noise_variance": [e.likelihood_variance.tolist() for e in snapshot.experts],
        "parameters": parameters,
        "training_data": training,
        "num_inducing": {
            **{f"expert{k}": e.num_inducing for k, e in enumerate(snapshot.experts)},
            "gating": snapshot.gating.num_inducing,
        },
        "num_points": num_points,
        "horizon": num_points - 1,
        "functions": functions,
        "files": sorted(files),
        "c_code": c_info,
        "scenario": snapshot.scenario,
        "metadata": meta,
    }


@cache
def _schema_text() -> str:
    return resources.files("moderl_ocp.export").joinpath(SCHEMA_FILE).read_text()


def model_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``model.json``, from ``model_schema.json``."""
    return json.loads(_schema_text())
