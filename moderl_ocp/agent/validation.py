"""Up-front checks of :class:`~moderl_ocp.agent.settings.AgentSettings`.

Everything a run will use is checked when the settings are made, before D0 is collected:
each field's type and range, the values the δ and β schedules reach over the run's
episodes, the sizes whose cost would explode, and what the planner supports (2 ≤ K ≤ 5).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from moderl_ocp.checks import (
    MAX_INDUCING,
    MAX_INITIAL_TRAJECTORIES,
    MAX_SEED,
    finite_number,
    integer,
    is_number,
)

#: the most modes the planner exports (the softmax rule has n^K nodes)
MAX_MODES = 5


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
    finite_number("AgentSettings.delta_rate", s.delta_rate, low=0, low_open=True)
    finite_number("AgentSettings.beta_rate", s.beta_rate, low=0, low_open=True)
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
                f"{s.delta_steps}) reach {min(math.exp(log_last), math.inf):.4g} >= 1 by episode "
                f"{i_bad} of {s.episodes}; δ must stay in (0, 1) for every episode: use a "
                "delta_rate <= 1 (tightening) or fewer episodes"
            )
    if s.beta_rate > 1 and s.beta > 0:
        log_last = math.log(s.beta) + _last_exponent(s.episodes, s.beta_steps) * math.log(
            s.beta_rate
        )
        if log_last > math.log(1e12):
            raise ValueError(
                f"AgentSettings.beta_rate={s.beta_rate!r} makes the β schedule exceed 1e12 "
                f"within {s.episodes} episodes; use a beta_rate <= 1 or fewer episodes"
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
    integer("AgentSettings.solved_consecutive", s.solved_consecutive, low=0)
    finite_number("AgentSettings.solved_distance", s.solved_distance, low=0, low_open=True)
    if s.beta_after_reached is not None and not (
        is_number(s.beta_after_reached) and s.beta_after_reached >= 0
    ):
        raise ValueError(
            "AgentSettings.beta_after_reached must be None or a finite number >= 0; "
            f"got {s.beta_after_reached!r}"
        )
