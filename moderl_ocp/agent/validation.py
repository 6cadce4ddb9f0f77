"""Up-front checks of :class:`~moderl_ocp.agent.settings.AgentSettings`.

Everything a run will use is checked when the settings are made, before D0 is collected:
each field's type and range, the values the δ and β schedules reach over the run's
episodes, the sizes whose cost would explode, and what the planner supports (2 ≤ K ≤ 5).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from moderl_ocp.agent.presets import PRESET_NAMES
from moderl_ocp.checks import (
    MAX_BETA,
    MAX_INDUCING,
    MAX_INITIAL_TRAJECTORIES,
    MAX_SEED,
    as_value_error,
    choice,
    finite_number,
    integer,
)
from moderl_ocp.words import (
    EXPLOIT_AFTER,
    EXPLOIT_MODELS,
    EXPLOIT_STARTS,
    EXPLORE_TARGETS,
    GATING_KERNELS,
    HORIZON_MODES,
    MODE_PROBABILITY_VARIANTS,
    MPC_SCHEMES,
    RISKS,
    STRATEGIES,
)

#: field -> (low, high, low_open, high_open) of the real-valued fields; the ``| None``
#: fields among them may also be None
_RANGES: dict[str, tuple[float | None, float | None, bool, bool]] = {
    "delta": (0.0, 1.0, True, True),
    "delta_min": (0.0, 1.0, True, True),
    "delta_rate": (0.0, None, True, False),
    "beta": (0.0, MAX_BETA, False, False),
    "beta_rate": (0.0, None, True, False),
    "beta_after_reached": (0.0, MAX_BETA, False, False),
    "solved_distance": (0.0, None, True, False),
    "gating_lengthscale": (0.0, None, True, False),
    "gating_variance": (0.0, 100.0, True, False),
    "gating_prior_mean": (-5.0, 5.0, False, False),
    "mode_margin": (0.0, 10.0, False, False),
    "mode_pessimism": (0.0, 10.0, False, False),
    "risk_calibration": (0.0, 100.0, False, True),
    "terminal_delta": (0.0, 1.0, True, True),
    "exploit_delta": (0.0, 1.0, True, True),
    "exploit_margin": (0.0, 10.0, False, False),
    "frontier_level": (0.0, 1.0, True, True),
}
#: field -> the smallest accepted value of the integer fields not checked with a reason below
_INTEGERS: dict[str, int] = {
    "episodes": 1, "max_epochs": 1, "patience": 1, "solved_consecutive": 0,
    "stop_after_success": 0, "max_lost_episodes": 1,
}  # fmt: skip
#: field -> the accepted words
_CHOICES: dict[str, tuple[str, ...]] = {
    "strategy": STRATEGIES,
    "mode_probability": MODE_PROBABILITY_VARIANTS,
    "mpc_horizon": HORIZON_MODES,
    "mpc_scheme": MPC_SCHEMES,
    "risk": RISKS,
    "exploit_model": EXPLOIT_MODELS,
    "exploit_starts": EXPLOIT_STARTS,
    "explore_target": EXPLORE_TARGETS,
    "gating_kernel": GATING_KERNELS,
    "preset": (*PRESET_NAMES, "custom"),
}


#: the most modes the planner exports (the softmax rule has n^K nodes)
MAX_MODES = 5
#: the most actions the terminal probe takes
MAX_PROBE_STEPS = 50


def check_field_types(settings: Any) -> None:
    """ValueError naming the field when a value does not have its annotated type
    (``int``, ``float``, ``bool``, ``str`` or ``float | None``) or is not finite
    (AgentSettings reports every bad value as a ValueError)."""
    try:
        _check_field_types(settings)
    except TypeError as err:
        raise ValueError(str(err)) from None


def _check_field_types(settings: Any) -> None:
    for f in fields(settings):
        value = getattr(settings, f.name)
        kind = str(f.type)
        name = f"AgentSettings.{f.name}"
        if kind == "bool":
            if not isinstance(value, bool):
                raise TypeError(f"{name} must be true or false; got {value!r}")
        elif kind == "int":
            integer(name, value)
        elif kind == "float":
            finite_number(name, value)
        elif kind == "float | None":
            if value is not None:
                finite_number(name, value)
        elif kind == "str" and not isinstance(value, str):
            raise TypeError(f"{name} must be a string; got {value!r}")


def check_field_ranges(s: Any) -> None:
    """ValueError naming the field, its value and the accepted range or words, for each
    field on its own (after :func:`check_field_types`)."""
    for name, (low, high, low_open, high_open) in _RANGES.items():
        value = getattr(s, name)
        if value is not None:
            as_value_error(finite_number, f"AgentSettings.{name}", value, low=low, high=high,
                            low_open=low_open, high_open=high_open)  # fmt: skip
    for name, low in _INTEGERS.items():
        value = getattr(s, name)
        if value is not None:
            as_value_error(integer, f"AgentSettings.{name}", value, low=low)
    for name, words in _CHOICES.items():
        choice(f"AgentSettings.{name}", getattr(s, name), words)
    if s.exploit_after is not None and s.exploit_after not in EXPLOIT_AFTER:
        raise ValueError(
            f"AgentSettings.exploit_after must be None or one of {list(EXPLOIT_AFTER)}; "
            f"got {s.exploit_after!r}"
        )


#: the exploit phase's settings and their defaults (no effect without ``exploit_after``)
_EXPLOIT_DEFAULTS = {
    "exploit_delta": None, "exploit_margin": None, "exploit_model": "latest",
    "exploit_starts": "previous", "exploit_when_reachable": False,
}  # fmt: skip


def check_combinations(s: Any) -> None:
    """ValueError when a field needs another field's value: a mode margin needs the
    integrated mode probability; the exploit phase's settings need ``exploit_after``;
    pessimism and a gating prior mean need the probit (K = 2)."""
    for name in ("mode_margin", "exploit_margin"):
        if (getattr(s, name) or 0) > 0 and s.mode_probability != "integrated":
            raise ValueError(
                f"AgentSettings.{name}={getattr(s, name)} needs mode_probability='integrated'; "
                f"got mode_probability={s.mode_probability!r}"
            )
    if s.exploit_after is None:
        unused = [
            f"{name}={getattr(s, name)!r}"
            for name, default in _EXPLOIT_DEFAULTS.items()
            if getattr(s, name) != default
        ]
        if unused:
            raise ValueError(
                f"AgentSettings.{', '.join(unused)} set the exploit phase, which needs "
                "exploit_after ('reached' or 'success'); got exploit_after=None (no exploit "
                "phase: these would do nothing)"
            )
    if s.explore_target == "frontier" and s.frontier_level >= 1 - s.delta:
        raise ValueError(
            f"AgentSettings.frontier_level={s.frontier_level!r} must lie below the level "
            f"1 - delta = {1 - s.delta:.4g}: the optimistic route must be allowed where the "
            "episode's plan is not"
        )
    for name in ("mode_pessimism", "gating_prior_mean"):
        if getattr(s, name) != 0 and s.num_experts != 2:
            raise ValueError(
                f"AgentSettings.{name}={getattr(s, name)} needs num_experts=2 (probit gating); "
                f"got num_experts={s.num_experts}"
            )


def _exp_text(log_value: float) -> str:
    """exp(log_value) as text, without overflowing (e.g. ``1e+600``)."""
    if log_value < 700:
        return f"{math.exp(log_value):.4g}"
    return f"1e+{log_value / math.log(10):.0f}"


def _last_exponent(episodes: int, steps: int) -> float:
    return (episodes - 1) / steps


def check_agent_settings(s: Any) -> None:
    """The range and combination checks of an AgentSettings (after :func:`check_field_types`)."""
    integer("AgentSettings.seed", s.seed, low=0, high=MAX_SEED)
    for name in ("delta_steps", "beta_steps"):
        integer(
            f"AgentSettings.{name}",
            getattr(s, name),
            low=1,
            why="episodes per decay step of the schedule",
        )
    if s.delta < s.delta_min:
        raise ValueError(
            f"AgentSettings.delta={s.delta!r} is below delta_min={s.delta_min!r}, the floor "
            "of the δ schedule (every episode would plan at delta_min): lower delta_min too"
        )
    # δ_i = max(δ_min, δ0 · rate^(i / steps)) for i = 0 .. episodes-1 must stay in (0, 1):
    # only a growing schedule (rate > 1) can leave it, at the last episode.
    if s.delta_rate > 1:
        log_last = math.log(s.delta) + _last_exponent(s.episodes, s.delta_steps) * math.log(
            s.delta_rate
        )
        if log_last >= 0:
            i_bad = math.ceil(-math.log(s.delta) / math.log(s.delta_rate) * s.delta_steps)
            raise ValueError(
                f"AgentSettings.delta_rate={s.delta_rate!r} makes the δ schedule δ0·rate^(i/"
                f"{s.delta_steps}) reach {_exp_text(log_last)} >= 1 by episode "
                f"{i_bad} of {s.episodes}; δ must stay in (0, 1) for every episode: use a "
                "delta_rate <= 1 (tightening) or fewer episodes"
            )
    if s.beta_rate > 1 and s.beta > 0:
        log_last = math.log(s.beta) + _last_exponent(s.episodes, s.beta_steps) * math.log(
            s.beta_rate
        )
        if log_last > math.log(MAX_BETA):
            raise ValueError(
                f"AgentSettings.beta_rate={s.beta_rate!r} makes the β schedule exceed "
                f"{MAX_BETA:g} within {s.episodes} episodes; use a beta_rate <= 1 or fewer "
                "episodes"
            )
    if not 2 <= s.num_experts <= MAX_MODES:
        raise ValueError(
            f"AgentSettings.num_experts must be in 2..{MAX_MODES}; got {s.num_experts!r}: K = 2 "
            "uses the probit gating, K >= 3 the softmax gating, whose mode probability is a "
            f"Gauss-Hermite rule with n^K nodes (export/multimode.py), limited to K <= {MAX_MODES}"
        )
    for name in ("num_inducing_experts", "num_inducing_gating"):
        integer(
            f"AgentSettings.{name}",
            getattr(s, name),
            low=1,
            high=MAX_INDUCING,
            why=f"training costs O(M³) per epoch and each planning step O(M²); "
            f"the paper uses 50/90, the limit is {MAX_INDUCING}",
        )
    integer(
        "AgentSettings.num_initial_trajectories",
        s.num_initial_trajectories,
        low=1,
        high=MAX_INITIAL_TRAJECTORIES,
        why=f"the paper uses 50; D0 is collected and trained on in full, limit "
        f"{MAX_INITIAL_TRAJECTORIES}",
    )
    integer(
        "AgentSettings.probe_steps", s.probe_steps, low=1, high=MAX_PROBE_STEPS,
        why=f"probe actions after the T planned steps; the limit is {MAX_PROBE_STEPS}",
    )  # fmt: skip
    if s.probe_steps != 1 and not s.terminal_probe:
        raise ValueError(
            f"AgentSettings.probe_steps={s.probe_steps} needs terminal_probe=True; got "
            "terminal_probe=False (no probe is taken)"
        )


#: how ``--set`` describes what each field type accepts
_KIND_WORDS = {
    "bool": "a boolean (true/false, yes/no or 1/0)",
    "int": "an integer",
    "float": "a number",
    "float | None": "a number or none",
    "int | None": "an integer or none",
}


def parse_override(name: str, kind: object, text: str) -> object:
    """The value of ``--set name=text`` for a field of type ``kind`` (ValueError saying what
    is accepted)."""
    try:
        if kind in ("bool", bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            value = text.lower() in ("true", "1", "yes")
        elif kind in ("int", int):
            value = int(text)
        elif kind in ("float", float):
            value = float(text)
        elif kind == "float | None":
            value = None if text.lower() in ("none", "") else float(text)
        elif kind == "str | None":
            value = None if text.lower() in ("none", "") else text
        elif kind == "int | None":
            value = None if text.lower() in ("none", "") else int(text)
        else:
            value = text
    except ValueError as err:
        raise ValueError(
            f"--set {name}: cannot read {text!r} as {_KIND_WORDS.get(str(kind), kind)}"
        ) from err
    return value
