"""Scenario files: one task plus one world configuration of a shipped system, in JSON or TOML.

A scenario file has three top-level entries (schema: ``docs/scenario_schema.json``,
described in ``docs/scenarios.md``)::

    format_version = 2             # optional; a file without it is version 1
    system = "quadcopter"          # or "point_mass"
    [task]   horizon, start, target, action_low/high, domain_low/high, Q, R, H, ...
    [world]  dt, noise_mean, noise_var, [[world.regions]] (polygon | box | ball)

Write one with :func:`save_scenario_file` (e.g. ``save_scenario_file(ScenarioSpec.from_scenario(
scenario), "my.json")``); ``Scenario.to_dict()`` is another layout and is refused.

:func:`resolve_scenario` turns a shipped name (``paper``, ``obstacle``, ``tip``,
``point_mass``) or a path into a :class:`ScenarioSpec`; every field is checked when the
file is read, and an error names the file, the field, the value and what is accepted.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from moderl_ocp.checks import existing_path
from moderl_ocp.envs.point_mass import PointMassNavigation, point_mass_task, point_mass_world
from moderl_ocp.envs.quadcopter import QuadcopterNavigation
from moderl_ocp.envs.scenario import SCENARIOS, Scenario
from moderl_ocp.envs.task import Task
from moderl_ocp.envs.world import World

#: the systems a scenario file can configure
SYSTEMS = ("quadcopter", "point_mass")
#: file suffixes :func:`load_scenario_file` reads
SCENARIO_SUFFIXES = (".json", ".toml")
#: the version :func:`save_scenario_file` writes (``format_version``; files without it are
#: version 1, which has the same fields); a reader refuses newer versions (CHANGELOG.md)
SCENARIO_FORMAT_VERSION = 2
#: the keys of ``Scenario.to_dict()``, which is not a scenario file's layout
_SCENARIO_DICT_KEYS = frozenset({"dt", "regions", "noise_mean", "noise_var", "start", "target"})
_HOW_TO_WRITE = (
    "write a scenario file with save_scenario_file(ScenarioSpec(system, task, world), path) "
    "or save_scenario_file(ScenarioSpec.from_scenario(scenario), path) (docs/scenarios.md)"
)


@dataclass(frozen=True)
class ScenarioSpec:
    """A task plus a world configuration of one of the shipped :data:`SYSTEMS`.

    Attributes:
        system: ``quadcopter`` (s' = s + a·dt + ε, dim s = dim a) or ``point_mass``
            (4 states: position and velocity; 2 accelerations).
        task: what the agent is asked to do.
        world: the env's hidden mode regions and noise per mode.
    """

    system: str
    task: Task
    world: World

    def __post_init__(self) -> None:
        if self.system not in SYSTEMS:
            raise ValueError(f"system must be one of {list(SYSTEMS)}; got {self.system!r}")
        if not isinstance(self.task, Task) or not isinstance(self.world, World):
            raise TypeError(
                f"ScenarioSpec needs a Task and a World; got {type(self.task).__name__}, "
                f"{type(self.world).__name__}"
            )
        self.make_env()  # the system's own checks (dimensions, regions, start's mode)

    @property
    def name(self) -> str:
        return self.task.name

    @property
    def scenario(self) -> Scenario | None:
        """The quadcopter :class:`Scenario` (None for other systems)."""
        if self.system != "quadcopter":
            return None
        return Scenario.from_parts(self.task, self.world)

    def make_env(self, episode_steps: int | None = None) -> gym.Env:
        """A fresh environment of the system configured by the world (unseeded)."""
        if self.system == "quadcopter":
            return QuadcopterNavigation(
                scenario=Scenario.from_parts(self.task, self.world), episode_steps=episode_steps
            )
        return PointMassNavigation(self.task, self.world, episode_steps=episode_steps)

    def to_dict(self) -> dict:
        """The scenario file's content (TypeError if a region is a predicate)."""
        return {
            "format_version": SCENARIO_FORMAT_VERSION,
            "system": self.system,
            "task": self.task.to_dict(),
            "world": self.world.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "scenario") -> ScenarioSpec:
        """Inverse of :meth:`to_dict`; ValueErrors are prefixed by ``where``."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: must be a table/object with task and world; got {data!r}")
        known = {"format_version", "system", "task", "world"}
        unknown = sorted(set(data) - known)
        if unknown:
            looks_like = (
                "; this looks like Scenario.to_dict(), which is not a scenario file"
                if set(unknown) & _SCENARIO_DICT_KEYS
                else ""
            )
            raise ValueError(
                f"{where}: unknown top-level keys {unknown}; accepted: {sorted(known)}"
                f"{looks_like}; {_HOW_TO_WRITE}"
            )
        _check_format_version(data.get("format_version", 1), where)
        missing = sorted({"task", "world"} - set(data))
        if missing:
            raise ValueError(f"{where}: missing the top-level tables {missing}; {_HOW_TO_WRITE}")
        try:
            return cls(
                system=data.get("system", "quadcopter"),
                task=Task.from_dict(data["task"]),
                world=World.from_dict(data["world"]),
            )
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from None

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ScenarioSpec:
        """The spec of a quadcopter :class:`Scenario`."""
        return cls("quadcopter", scenario.task, scenario.world)


def _check_format_version(version: Any, where: str) -> None:
    """ValueError unless ``version`` is a scenario format this reader knows (1..current)."""
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"{where}: format_version must be an integer >= 1; got {version!r}")
    if version > SCENARIO_FORMAT_VERSION:
        raise ValueError(
            f"{where}: format_version {version} is newer than this moderl_ocp reads "
            f"(1..{SCENARIO_FORMAT_VERSION}); upgrade moderl_ocp (CHANGELOG.md)"
        )


def point_mass_spec() -> ScenarioSpec:
    """The shipped 4-state point mass with a turbulent disc."""
    return ScenarioSpec("point_mass", point_mass_task(), point_mass_world())


def shipped_scenarios() -> dict[str, Any]:
    """Shipped names → factories of their :class:`ScenarioSpec`."""
    out: dict[str, Any] = {
        name: (lambda f=factory: ScenarioSpec.from_scenario(f()))
        for name, factory in SCENARIOS.items()
    }
    out["point_mass"] = point_mass_spec
    return out


#: every name ``--scenario`` accepts besides a path
SHIPPED_SCENARIO_NAMES = tuple(sorted([*SCENARIOS, "point_mass"]))


def is_scenario_path(value: str) -> bool:
    """True when ``value`` looks like a scenario file path (ends in .json or .toml)."""
    return isinstance(value, str) and Path(value).suffix.lower() in SCENARIO_SUFFIXES


def load_scenario_file(path: str | os.PathLike) -> ScenarioSpec:
    """Read and validate a JSON or TOML scenario file."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SCENARIO_SUFFIXES:
        raise ValueError(
            f"scenario file {str(path)!r} must end in {' or '.join(SCENARIO_SUFFIXES)}"
        )
    existing_path("scenario file", path, kind="file", error=ValueError)
    try:
        if suffix == ".json":
            data = json.loads(p.read_text())
        else:
            data = tomllib.loads(p.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(
            f"scenario file {str(path)!r} is not valid {suffix[1:].upper()}: {err}"
        ) from None
    return ScenarioSpec.from_dict(data, where=f"scenario file {str(path)!r}")


def save_scenario_file(spec: ScenarioSpec, path: str | os.PathLike) -> Path:
    """Write ``spec`` as JSON or TOML (by the suffix of ``path``); returns the path."""
    p = Path(path)
    data = spec.to_dict()
    if p.suffix.lower() == ".json":
        p.write_text(json.dumps(data, indent=2) + "\n")
    elif p.suffix.lower() == ".toml":
        p.write_text(_to_toml(data))
    else:
        raise ValueError(f"path must end in .json or .toml; got {str(path)!r}")
    return p


def resolve_scenario(name_or_path: str | os.PathLike) -> ScenarioSpec:
    """A shipped scenario by name, or a scenario file by path."""
    value = os.fspath(name_or_path)
    shipped = shipped_scenarios()
    if value in shipped:
        return shipped[value]()
    if is_scenario_path(value):
        return load_scenario_file(value)
    raise ValueError(
        f"scenario must be one of {list(SHIPPED_SCENARIO_NAMES)} or a path to a .json/.toml "
        f"scenario file; got {value!r}"
    )


# ---------------------------------------------------------------- TOML writing
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"TOML cannot hold the non-finite number {v}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _table(d: dict) -> list[str]:
    return [f"{k} = {_toml_value(v)}" for k, v in d.items() if v is not None]


def _to_toml(data: dict) -> str:
    lines = [
        f"format_version = {_toml_value(data['format_version'])}",
        f"system = {_toml_value(data['system'])}",
        "",
        "[task]",
        *_table(data["task"]),
    ]
    world = dict(data["world"])
    regions = world.pop("regions")
    lines += ["", "[world]", *_table(world)]
    for r in regions:
        lines += ["", "[[world.regions]]", *_table(r)]
    return "\n".join(lines) + "\n"
