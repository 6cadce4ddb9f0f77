"""Named presets of :class:`~moderl_ocp.agent.settings.AgentSettings`: how users pick
behaviour. ``safe`` is the default; ``strict`` serves small δ; ``paper`` reproduces the
paper's configuration (App. C, Table 1).

A preset is a set of field values that does not depend on the task: every shipped task,
scenario file and user env runs the same preset. ``AgentSettings()`` is the ``safe``
preset (its field defaults are that preset's values); the other presets change the fields
listed below.
"""

from __future__ import annotations

from typing import Any

#: the paper's settings (Algorithm 1, App. C): per-step δ, open loop, no exploit phase,
#: no guards; every field a safe or strict preset changes is listed here
PAPER: dict[str, Any] = {
    "delta": 0.3,
    "use_mpc": False,
    "solved_consecutive": 3,
    "mode_probability": "paper",
    "mode_margin": 0.0,
    "refresh_inducing": False,
    "terminal_probe": False,
    "probe_steps": 1,
    "gating_variance": 1.0,
    "gating_kernel": "fixed",
    "exploit_after": None,
    "exploit_delta": None,
    "exploit_when_reachable": False,
    "exploit_model": "latest",
    "exploit_starts": "previous",
    "budget_guard": False,
    "budget_pacing": False,
    "footing_guard": False,
}

#: the safe preset (the field defaults): MPC, a dwell of four hover actions at the final
#: state (the gating sees more evidence where a plan meets the frontier), an inducing-input
#: refresh, a margin round the learned boundary, an exploit phase from the first arrival
#: (or as soon as an exploit-level plan reaches the target) that repeats its own
#: successes, and the two guards (violation budget, lost footing)
SAFE: dict[str, Any] = {
    "delta": 0.3,
    "use_mpc": True,
    "solved_consecutive": 0,
    "mode_probability": "integrated",
    "mode_margin": 0.2,
    "refresh_inducing": True,
    "terminal_probe": True,
    "probe_steps": 4,
    "gating_variance": 1.0,
    "gating_kernel": "learned_after_reached",
    "exploit_after": "reached",
    "exploit_delta": 0.1,
    "exploit_when_reachable": True,
    "exploit_model": "success",
    "exploit_starts": "both",
    "budget_guard": True,
    "budget_pacing": False,
    "footing_guard": True,
}

#: the strict preset, for δ = 0.1: the safe preset with a larger gating variance and a
#: tighter exploit level
STRICT: dict[str, Any] = {
    **SAFE,
    "delta": 0.1,
    "gating_variance": 9.0,
    "exploit_delta": 0.03,
}

PRESETS: dict[str, dict[str, Any]] = {"safe": SAFE, "strict": STRICT, "paper": PAPER}
"""Preset name → the field values it sets."""

PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
"""The accepted preset names, the default first."""

DEFAULT_PRESET = "safe"


def preset_fields(name: str) -> dict[str, Any]:
    """The field values of preset ``name`` (ValueError naming the accepted names)."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {list(PRESET_NAMES)}; got {name!r}")
    return {**PRESETS[name], "preset": name}
