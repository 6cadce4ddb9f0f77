"""Up-front checks of :class:`~moderl_ocp.agent.settings.AgentSettings` and its groups.

Everything a run will use is checked when the settings are made, before D0 is collected:
each field's type and range, the values the δ and β schedules reach over the run's
episodes, the sizes whose cost would explode, and what the planner supports (2 ≤ K ≤ 5).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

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
    EXPERIMENTAL_GATING_KERNELS,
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
    "violation_marks": (0.0, 10.0, True, False),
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
    "stop_after_success": 0, "max_lost_episodes": 1, "exploit_patience": 1,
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
}
#: field -> the accepted words of the fields that may also be None
_OPTIONAL_CHOICES: dict[str, tuple[str, ...]] = {
    "exploit_after": EXPLOIT_AFTER,
    "gating_kernel_rule": EXPERIMENTAL_GATING_KERNELS,
}


#: the most modes the planner exports (the softmax rule has n^K nodes)
MAX_MODES = 5
#: the most actions the terminal probe takes
MAX_PROBE_STEPS = 50


def check_group(group: Any) -> None:
    """ValueError naming the field (``AgentSettings.<group>.<field>``), its value and what is
    accepted, for each field of one settings group on its own: its annotated type, its
    range or its accepted words (AgentSettings reports every bad value as a ValueError)."""
    where = f"AgentSettings.{type(group).GROUP}"
    try:
        _check_field_types(group, where)
    except TypeError as err:
        raise ValueError(str(err)) from None
    _check_field_ranges(group, where)


def _check_field_types(group: Any, where: str) -> None:
    for f in fields(group):
        value = getattr(group, f.name)
        kind = str(f.type)
        name = f"{where}.{f.name}"
        if kind == "bool":
            if not isinstance(value, bool):
                raise TypeError(f"{name} must be true or false; got {value!r}")
        elif kind in ("int", "int | None"):
            if value is not None or kind == "int":
                integer(name, value)
        elif kind == "float":
            finite_number(name, value)
        elif kind == "float | None":
            if value is not None:
                finite_number(name, value)
        elif kind in ("str", "str | None"):
            if not isinstance(value, str) and (value is not None or kind == "str"):
                raise TypeError(f"{name} must be a string; got {value!r}")


def _check_field_ranges(group: Any, where: str) -> None:
    names = {f.name for f in fields(group)}
    for name, (low, high, low_open, high_open) in _RANGES.items():
        value = getattr(group, name) if name in names else None
        if value is not None:
            as_value_error(finite_number, f"{where}.{name}", value, low=low, high=high,
                            low_open=low_open, high_open=high_open)  # fmt: skip
    for name, low in _INTEGERS.items():
        value = getattr(group, name) if name in names else None
        if value is not None:
            as_value_error(integer, f"{where}.{name}", value, low=low)
    for name, words in _CHOICES.items():
        if name in names:
            try:
                choice(f"{where}.{name}", getattr(group, name), words)
            except ValueError as err:
                if name != "gating_kernel":
                    raise
                raise ValueError(
                    f"{err} (the screened rules {list(EXPERIMENTAL_GATING_KERNELS)} are "
                    "experimental.gating_kernel_rule)"
                ) from None
    for name, words in _OPTIONAL_CHOICES.items():
        value = getattr(group, name) if name in names else None
        if value is not None and value not in words:
            raise ValueError(f"{where}.{name} must be None or one of {list(words)}; got {value!r}")


#: the exploit phase's settings and their defaults (no effect without ``exploit_after``)
_EXPLOIT_DEFAULTS = {
    "exploit_delta": None, "exploit_margin": None, "exploit_model": "latest",
    "exploit_starts": "previous", "exploit_when_reachable": False,
    "exploit_patience": None,
}  # fmt: skip


def check_combinations(s: Any) -> None:
    """ValueError when a field needs another field's value: a mode margin needs the
    integrated mode probability; the exploit phase's settings need ``exploit_after``;
    pessimism and a gating prior mean need the probit (K = 2)."""
    plan, exploit, exp = s.plan, s.exploit, s.experimental
    for name, value in (("plan.mode_margin", plan.mode_margin),
                        ("exploit.exploit_margin", exploit.exploit_margin)):  # fmt: skip
        if (value or 0) > 0 and plan.mode_probability != "integrated":
            raise ValueError(
                f"AgentSettings.{name}={value} needs mode_probability='integrated' "
                f"(plan.mode_probability); "
                f"got mode_probability={plan.mode_probability!r}"
            )
    if exploit.exploit_after is None:
        unused = [
            f"{name}={getattr(exploit, name)!r}"
            for name, default in _EXPLOIT_DEFAULTS.items()
            if getattr(exploit, name) != default
        ]
        if unused:
            raise ValueError(
                f"AgentSettings.exploit.{', '.join(unused)} set the exploit phase, which needs "
                "exploit_after ('reached' or 'success'); got exploit_after=None (no exploit "
                "phase: these would do nothing)"
            )
    if exp.explore_target == "frontier" and exp.frontier_level >= 1 - s.schedule.delta:
        raise ValueError(
            f"AgentSettings.experimental.frontier_level={exp.frontier_level!r} must lie below "
            f"the level 1 - delta = {1 - s.schedule.delta:.4g}: the optimistic route must be "
            "allowed where the episode's plan is not"
        )
    for name in ("mode_pessimism", "gating_prior_mean"):
        if getattr(exp, name) != 0 and s.model.num_experts != 2:
            raise ValueError(
                f"AgentSettings.experimental.{name}={getattr(exp, name)} needs "
                f"model.num_experts=2 (probit gating); got num_experts={s.model.num_experts}"
            )


def _exp_text(log_value: float) -> str:
    """exp(log_value) as text, without overflowing (e.g. ``1e+600``)."""
    if log_value < 700:
        return f"{math.exp(log_value):.4g}"
    return f"1e+{log_value / math.log(10):.0f}"


def _last_exponent(episodes: int, steps: int) -> float:
    return (episodes - 1) / steps


def check_agent_settings(s: Any) -> None:
    """The checks of an AgentSettings over its groups: the schedules over the whole run,
    the sizes, K, the probe (after each group's own :func:`check_group`)."""
    run, sch, model, probe = s.run, s.schedule, s.model, s.probe
    integer("AgentSettings.run.seed", run.seed, low=0, high=MAX_SEED)
    for name in ("delta_steps", "beta_steps"):
        integer(
            f"AgentSettings.schedule.{name}",
            getattr(sch, name),
            low=1,
            why="episodes per decay step of the schedule",
        )
    if sch.delta < sch.delta_min:
        raise ValueError(
            f"AgentSettings.schedule.delta={sch.delta!r} is below delta_min={sch.delta_min!r}, "
            "the floor of the δ schedule (every episode would plan at delta_min): lower "
            "delta_min too"
        )
    # δ_i = max(δ_min, δ0 · rate^(i / steps)) for i = 0 .. episodes-1 must stay in (0, 1):
    # only a growing schedule (rate > 1) can leave it, at the last episode.
    if sch.delta_rate > 1:
        log_last = math.log(sch.delta) + _last_exponent(run.episodes, sch.delta_steps) * math.log(
            sch.delta_rate
        )
        if log_last >= 0:
            i_bad = math.ceil(-math.log(sch.delta) / math.log(sch.delta_rate) * sch.delta_steps)
            raise ValueError(
                f"AgentSettings.schedule.delta_rate={sch.delta_rate!r} makes the δ schedule "
                f"δ0·rate^(i/{sch.delta_steps}) reach {_exp_text(log_last)} >= 1 by episode "
                f"{i_bad} of {run.episodes}; δ must stay in (0, 1) for every episode: use a "
                "delta_rate <= 1 (tightening) or fewer episodes"
            )
    if sch.beta_rate > 1 and sch.beta > 0:
        log_last = math.log(sch.beta) + _last_exponent(run.episodes, sch.beta_steps) * math.log(
            sch.beta_rate
        )
        if log_last > math.log(MAX_BETA):
            raise ValueError(
                f"AgentSettings.schedule.beta_rate={sch.beta_rate!r} makes the β schedule "
                f"exceed {MAX_BETA:g} within {run.episodes} episodes; use a beta_rate <= 1 or "
                "fewer episodes"
            )
    if not 2 <= model.num_experts <= MAX_MODES:
        raise ValueError(
            f"AgentSettings.model.num_experts must be in 2..{MAX_MODES}; got "
            f"{model.num_experts!r}: K = 2 uses the probit gating, K >= 3 the softmax gating, "
            "whose mode probability is a Gauss-Hermite rule with n^K nodes "
            f"(export/multimode.py), limited to K <= {MAX_MODES}"
        )
    for name in ("num_inducing_experts", "num_inducing_gating"):
        integer(
            f"AgentSettings.model.{name}",
            getattr(model, name),
            low=1,
            high=MAX_INDUCING,
            why=f"training costs O(M³) per epoch and each planning step O(M²); "
            f"the paper uses 50/90, the limit is {MAX_INDUCING}",
        )
    integer(
        "AgentSettings.run.num_initial_trajectories",
        run.num_initial_trajectories,
        low=1,
        high=MAX_INITIAL_TRAJECTORIES,
        why=f"the paper uses 50; D0 is collected and trained on in full, limit "
        f"{MAX_INITIAL_TRAJECTORIES}",
    )
    integer(
        "AgentSettings.probe.probe_steps", probe.probe_steps, low=1, high=MAX_PROBE_STEPS,
        why=f"probe actions after the T planned steps; the limit is {MAX_PROBE_STEPS}",
    )  # fmt: skip
    if probe.probe_steps != 1 and not probe.terminal_probe:
        raise ValueError(
            f"AgentSettings.probe.probe_steps={probe.probe_steps} needs terminal_probe=True; "
            "got terminal_probe=False (no probe is taken; to turn the probe off, set "
            "probe.probe_steps=1 as well)"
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
