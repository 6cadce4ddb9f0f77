"""Named presets of :class:`~moderl_ocp.agent.settings.AgentSettings`: how users pick
behaviour. ``safe`` is the default; ``strict`` serves small δ; ``paper`` reproduces the
paper's configuration (App. C, Table 1).

A preset is a set of field values per settings group (``run``, ``schedule``, ``model``,
``plan``, ``probe``, ``exploit``, ``guard``) that does not depend on the task: every shipped
task, scenario file and user env runs the same preset. ``AgentSettings()`` is the ``safe``
preset (the groups' field defaults are that preset's values); the other presets change the
fields listed below. No preset sets an ``experimental`` field.
"""

from __future__ import annotations

from typing import Any

#: the paper's settings (Algorithm 1, App. C): per-step δ, open loop, no exploit phase,
#: no guards; every field a safe or strict preset changes is listed here
PAPER: dict[str, dict[str, Any]] = {
    "run": {"solved_consecutive": 3},
    "schedule": {"delta": 0.3},
    "model": {"gating_variance": 1.0, "gating_kernel": "fixed", "refresh_inducing": False},
    "plan": {
        "use_mpc": False,
        "mode_probability": "paper",
        "mode_margin": 0.0,
        "violation_marks": None,
    },  # fmt: skip
    "probe": {"terminal_probe": False, "probe_steps": 1},
    "exploit": {
        "exploit_after": None,
        "exploit_delta": None,
        "exploit_when_reachable": False,
        "exploit_model": "latest",
        "exploit_starts": "previous",
        "exploit_patience": None,
    },  # fmt: skip
    "guard": {"budget_guard": False, "footing_guard": False},
}

#: the safe preset (the field defaults): MPC, a dwell of four hover actions at the final
#: state (the gating sees more evidence where a plan meets the frontier), a gating variance
#: of 9 (one violating episode already marks its region), an inducing-input refresh, a
#: margin round the learned boundary, violation marks (every plan keeps clear of the
#: states the agent attributed to another mode), an exploit phase from the first arrival
#: (or as soon as an exploit-level plan reaches the target) that repeats its own
#: successes, and the two guards (violation budget, lost footing)
SAFE: dict[str, dict[str, Any]] = {
    "run": {"solved_consecutive": 0},
    "schedule": {"delta": 0.3},
    "model": {
        "gating_variance": 9.0,
        "gating_kernel": "learned_after_reached",
        "refresh_inducing": True,
    },  # fmt: skip
    "plan": {
        "use_mpc": True,
        "mode_probability": "integrated",
        "mode_margin": 0.2,
        "violation_marks": 0.15,
    },  # fmt: skip
    "probe": {"terminal_probe": True, "probe_steps": 4},
    "exploit": {
        "exploit_after": "reached",
        "exploit_delta": 0.1,
        "exploit_when_reachable": True,
        "exploit_model": "success",
        "exploit_starts": "both",
        "exploit_patience": 3,
    },  # fmt: skip
    "guard": {"budget_guard": True, "footing_guard": True},
}

#: the strict preset, for δ = 0.1: the safe preset with a tighter exploit level
STRICT: dict[str, dict[str, Any]] = {
    **SAFE,
    "schedule": {**SAFE["schedule"], "delta": 0.1},
    "exploit": {**SAFE["exploit"], "exploit_delta": 0.03},
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {"safe": SAFE, "strict": STRICT, "paper": PAPER}
"""Preset name → group → the field values it sets in that group."""

PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
"""The accepted preset names, the default first."""

DEFAULT_PRESET = "safe"


def preset_groups(name: str) -> dict[str, dict[str, Any]]:
    """Group → field values of preset ``name`` (ValueError naming the accepted names)."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {list(PRESET_NAMES)}; got {name!r}")
    return {group: dict(values) for group, values in PRESETS[name].items()}


def preset_fields(name: str) -> dict[str, Any]:
    """The flat field values of preset ``name`` (the field names are unique across the
    groups), plus ``preset``."""
    flat = {k: v for values in preset_groups(name).values() for k, v in values.items()}
    return {**flat, "preset": name}
