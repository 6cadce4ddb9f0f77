"""A run's ``settings.json``: read it (verified, every version) and derive the settings a
resume continues with."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from moderl_ocp.agent.settings import AgentSettings, missing_field_values
from moderl_ocp.runfiles import DamagedRunError, read_json

log = logging.getLogger(__name__)


def read_settings(path: str | os.PathLike) -> tuple[dict, AgentSettings]:
    """(raw dict, AgentSettings) of a run's ``settings.json``; errors name the file."""
    raw = read_json(path)
    try:
        return raw, AgentSettings.from_dict(raw)
    except (TypeError, ValueError) as err:
        raise DamagedRunError(f"{path}: {err}") from None


def resumed_settings(
    path: Path, overrides: list[str] | None, episodes: int | None
) -> tuple[AgentSettings, AgentSettings]:
    """(saved, resumed) AgentSettings of a run: the saved ones with the overrides and the new
    total of episodes; fields an older version did not write get the values of its time,
    named in a warning."""
    raw, saved = read_settings(path)
    missing = missing_field_values(raw, raw.get("format_version", 1))
    if missing:
        log.warning(
            "%s was written by an older version without %s; the resumed run uses the "
            "values of its time (%s)", path, ", ".join(sorted(missing)),
            ", ".join(f"{k}={v!r}" for k, v in sorted(missing.items())),
        )  # fmt: skip
    settings = saved.with_overrides(list(overrides or []))
    if episodes is not None:
        settings = settings.replace(episodes=episodes)
    if settings.run.scenario != saved.run.scenario:
        raise ValueError(
            f"scenario={settings.run.scenario!r} cannot be set on resume: the run's data and "
            f"system are those of {saved.run.scenario!r} (start a new run for another scenario)"
        )
    return saved, settings
