"""Settings of a ModeRL run (Algorithm 1): a few frozen, documented groups
(:mod:`moderl_ocp.agent.setting_groups`) and the preset they were built from. The groups'
defaults are the ``safe`` preset (:mod:`moderl_ocp.agent.presets`).

A field is read as ``settings.<group>.<field>`` (``settings.schedule.delta``). It is changed
by its flat name or its dotted name: ``AgentSettings(delta=0.2)``,
``settings.replace(delta=0.2)``, ``--set delta=0.2`` and ``--set schedule.delta=0.2`` are
the same change (the field names are unique across the groups).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, fields
from typing import Any

from moderl_ocp.agent.presets import PAPER, PRESET_NAMES, preset_groups
from moderl_ocp.agent.setting_groups import (
    FIELD_GROUP,
    GROUPS,
    ExperimentalSettings,
    ExploitSettings,
    GuardSettings,
    ModelSettings,
    PlanSettings,
    ProbeSettings,
    RunSettings,
    ScheduleSettings,
    accepted_text,
)
from moderl_ocp.agent.validation import check_agent_settings, check_combinations, parse_override
from moderl_ocp.checks import choice
from moderl_ocp.words import EXPERIMENTAL_GATING_KERNELS

#: the version of ``settings.json`` this code writes: 3 holds one object per group; 2 is
#: flat; 1 (flat, no ``format_version`` key) was written before the presets, and its
#: missing fields take the values of that time, not the safe preset's
SETTINGS_FORMAT_VERSION = 3
#: the versions this code reads
READ_VERSIONS = (1, 2, 3)

#: the values a version-1 settings.json meant for fields it may lack: the defaults of its time
_V1_DEFAULTS: dict = {
    **{k: v for values in PAPER.values() for k, v in values.items()}, "budget_pacing": False,
}  # fmt: skip


#: fields added after settings.json version 3: a file without one ran without the lever,
#: so it reads (and resumes) with the value that turns it off
_ADDED_LATER: dict = {"exploit_patience": None, "violation_marks": None}


def _with_added_later(data: dict, version: int) -> dict:
    """``data`` with the :data:`_ADDED_LATER` fields it lacks set to their off values."""
    if version < 3:
        return {**_ADDED_LATER, **data}
    data = dict(data)
    for field, value in _ADDED_LATER.items():
        group = FIELD_GROUP[field]
        given = data.get(group, {})
        if isinstance(given, dict):
            data[group] = {field: value, **given}
    return data


def _accepted() -> str:
    return (
        f"a group ({', '.join(GROUPS)}) or a field, flat or as GROUP.FIELD ("
        f"{accepted_text()}; and the experimental group's, docs/agent.md)"
    )


def route(name: str, value: Any = None) -> tuple[str, str, Any]:
    """(group, field, value) that the flat or dotted ``name`` sets to ``value``; ValueError
    naming the name, the value and what is accepted. A flat ``gating_kernel`` with an
    experimental word (settings of older runs) sets ``experimental.gating_kernel_rule``."""
    group, dot, field = name.rpartition(".")
    if dot:
        if group not in GROUPS:
            raise ValueError(
                f"AgentSettings has no group {group!r} (in {name}={value!r}); accepted: "
                f"{_accepted()}"
            )
        if FIELD_GROUP.get(field) != group:
            where = f" (it is {FIELD_GROUP[field]}.{field})" if field in FIELD_GROUP else ""
            raise ValueError(
                f"AgentSettings.{group} has no field {field!r}{where} (in {name}={value!r}); "
                f"accepted: {accepted_text((group,))}"
            )
        return group, field, value
    if field == "gating_kernel" and value in EXPERIMENTAL_GATING_KERNELS:
        return "experimental", "gating_kernel_rule", value
    if field == "preset":
        raise ValueError(
            f"the preset is chosen with --preset NAME or AgentSettings.from_preset(NAME), not "
            f"as a setting (got {name}={value!r})"
        )
    if field not in FIELD_GROUP:
        raise ValueError(
            f"AgentSettings has no field {name!r} (got {name}={value!r}); accepted: {_accepted()}"
        )
    return FIELD_GROUP[field], field, value


@dataclass(frozen=True, init=False)
class AgentSettings:
    """Everything that defines a ModeRL run; saved as ``settings.json`` in the run directory.

    ``AgentSettings()`` is the ``safe`` preset; :meth:`from_preset` builds the others
    (``strict``, ``paper``). Keyword arguments are groups (instances or dicts) or fields,
    by flat or dotted name, applied on top of the groups: ``AgentSettings(delta=0.2)``.

    Attributes:
        preset: the preset these settings were built from (``safe``, ``strict``,
            ``paper``; ``custom`` for a run written before the presets). Recorded in
            settings.json, so a resumed run keeps it; it selects nothing by itself.
        run: the task, strategy, episodes, seed and when the run is solved.
        schedule: δ_i and β_i.
        model: the dynamics model and its retraining.
        plan: the constraint, margins and MPC of every plan.
        probe: the terminal probe after the planned steps.
        exploit: the exploit phase.
        guard: the violation budget and the lost-footing guard.
        experimental: screened levers that did not pay (not listed by ``--help``).
    """

    preset: str
    run: RunSettings
    schedule: ScheduleSettings
    model: ModelSettings
    plan: PlanSettings
    probe: ProbeSettings
    exploit: ExploitSettings
    guard: GuardSettings
    experimental: ExperimentalSettings

    def __init__(self, preset: str = "safe", **changes: Any) -> None:
        groups: dict[str, Any] = {}
        for g, cls in GROUPS.items():  # a group given whole: an instance or its dict
            given = changes.pop(g, None)
            if isinstance(given, dict):
                given = _group_from_dict(g, given)
            if given is not None and not isinstance(given, cls):
                raise ValueError(
                    f"AgentSettings.{g} must be a {cls.__name__} or a dict of its fields; "
                    f"got {given!r}"
                )
            groups[g] = given if given is not None else cls()
        per_group: dict[str, dict[str, Any]] = {}
        for name, value in changes.items():  # then the fields, flat or dotted, on top
            g, field, value = route(name, value)
            per_group.setdefault(g, {})[field] = value
            if name == "gating_kernel":  # the flat name of older runs names either group
                if field == "gating_kernel":  # a public word clears an experimental rule
                    per_group.setdefault("experimental", {}).setdefault("gating_kernel_rule", None)
                else:  # an experimental word: the rule, over a fixed kernel
                    per_group.setdefault("model", {}).setdefault("gating_kernel", "fixed")
        for g, values in per_group.items():
            groups[g] = dataclasses.replace(groups[g], **values)
        object.__setattr__(self, "preset", preset)
        for g, value in groups.items():
            object.__setattr__(self, g, value)
        self._check()

    def _check(self) -> None:
        from moderl_ocp.agent.system import settings_task

        choice("AgentSettings.preset", self.preset, (*PRESET_NAMES, "custom"))
        check_combinations(self)  # fields that need another field's value
        task = settings_task(self.run.scenario)  # the shipped/file task; None for "custom"
        if task is not None:  # the planner's own checks now, not after D0 and episode 0
            from moderl_ocp.ocp.problem import OCPProblem

            try:
                OCPProblem.from_scenario(
                    task, state_margin=self.plan.state_margin,
                    state_backoff=self.plan.state_backoff,
                )  # fmt: skip
            except (TypeError, ValueError) as err:
                raise ValueError(str(err)) from err
        check_agent_settings(self)  # schedules over the whole run, sizes, K

    def __getattr__(self, name: str) -> Any:
        if name in FIELD_GROUP:  # a flat read of a grouped field: say where it lives
            raise AttributeError(
                f"AgentSettings has no attribute {name!r}: it is "
                f"settings.{FIELD_GROUP[name]}.{name}"
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @classmethod
    def from_preset(cls, name: str = "safe", **changes: Any) -> AgentSettings:
        """The settings of preset ``name`` (``safe``, ``strict``, ``paper``), with ``changes``
        to any field on top (``AgentSettings.from_preset("paper", episodes=10)``)."""
        groups = preset_groups(name)
        base = {g: GROUPS[g](**values) for g, values in groups.items()}
        return cls(preset=name, **base).replace(**changes)

    def flat(self) -> dict[str, Any]:
        """Every field by its flat name (``preset`` too): the form of settings.json 2."""
        return {"preset": self.preset, **{k: v for g in GROUPS for k, v in
                                         asdict(getattr(self, g)).items()}}  # fmt: skip

    def to_dict(self) -> dict:
        """The settings.json content: ``format_version``, ``preset`` and one object per group."""
        return {"format_version": SETTINGS_FORMAT_VERSION, "preset": self.preset,
                **{g: asdict(getattr(self, g)) for g in GROUPS}}  # fmt: skip

    @classmethod
    def from_dict(cls, data: dict) -> AgentSettings:
        """Inverse of :meth:`to_dict`, for every version this code reads: 3 (nested), 2
        (flat) and 1 (flat, without ``format_version``, written before the presets: the
        fields it lacks get the values of its time, :func:`missing_field_values`); unknown
        names and a newer version are refused."""
        data = dict(data)
        version = data.pop("format_version", 1)
        if version not in READ_VERSIONS:
            raise ValueError(
                f"settings format_version {version!r} is not one this version reads "
                f"({', '.join(map(str, READ_VERSIONS))}); upgrade moderl_ocp to read it"
            )
        data = _with_added_later(data, version)
        if version == 3:
            unknown = sorted(set(data) - set(GROUPS) - {"preset"})
            if unknown:
                raise ValueError(
                    f"unknown AgentSettings fields in a version-3 settings file: {unknown} "
                    f"(it holds preset and the groups {list(GROUPS)})"
                )
            return cls(**data)
        unknown = sorted(set(data) - set(FIELD_GROUP) - {"preset", "gating_kernel_rule"})
        if unknown:
            raise ValueError(
                f"unknown AgentSettings fields in a version-{version} settings file: {unknown}"
            )
        old = {k: v for k, v in _V1_DEFAULTS.items() if k not in data} if version == 1 else {}
        preset = data.pop("preset", "custom" if version == 1 else "safe")
        return cls(preset=preset, **old, **data)

    def with_overrides(self, overrides: list[str]) -> AgentSettings:
        """Apply ``FIELD=VALUE`` or ``GROUP.FIELD=VALUE`` strings (the CLI's ``--set``),
        converting to each field's type."""
        changes: dict = {}
        for item in overrides:
            name, sep, text = item.partition("=")
            name = name.strip().replace("-", "_")
            if not sep:
                raise ValueError(
                    f"--set expects FIELD=VALUE or GROUP.FIELD=VALUE; got {item!r} (accepted: "
                    f"{_accepted()})"
                )
            g, field, _ = route(name, text)
            if name == "gating_kernel":
                field = "gating_kernel"  # the flat alias: its word picks the group
            kind = {f.name: f.type for f in fields(GROUPS[g])}.get(field, "str")
            changes[name] = parse_override(name, kind, text)
        return self.replace(**changes)

    def replace(self, **changes: Any) -> AgentSettings:
        """A copy with ``changes`` (groups, or fields by flat or dotted name), validated like
        a new instance."""
        current = {"preset": self.preset, **{g: getattr(self, g) for g in GROUPS}}
        return AgentSettings(**{**current, **changes})


def settings_keys() -> set[str]:
    """Every top-level key a settings.json of some version may hold."""
    return {"format_version", "preset", *GROUPS, *FIELD_GROUP}


def _group_from_dict(group: str, data: dict) -> Any:
    """A group from its settings.json object; unknown names refused by name."""
    names = {f.name for f in fields(GROUPS[group])}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(
            f"unknown AgentSettings.{group} fields: {unknown}; accepted: {accepted_text((group,))}"
        )
    return GROUPS[group](**data)


def missing_field_values(data: dict, version: int) -> dict:
    """``group.field`` → value, for the fields a settings.json of ``version`` does not hold:
    the defaults of its time for version 1 (the paper's values where the safe preset
    changed them), the current defaults otherwise."""
    present: set[str] = set()
    if version == 3:
        for g in GROUPS:
            if isinstance(data.get(g), dict):
                present.update(data[g])
    else:
        present = set(data)
        if data.get("gating_kernel") in EXPERIMENTAL_GATING_KERNELS:
            present.add("gating_kernel_rule")
    defaults = {f.name: f.default for cls in GROUPS.values() for f in fields(cls)}
    defaults.update(_ADDED_LATER)
    if version == 1:
        defaults.update(_V1_DEFAULTS)
    return {
        f"{FIELD_GROUP[k]}.{k}": v for k, v in defaults.items()
        if k not in present and not (version < 3 and k == "gating_kernel_rule")
    }  # fmt: skip


def flat_values(data: dict) -> dict:
    """The flat field values of a settings.json of any version, missing fields filled in
    (:func:`missing_field_values`), without validating them: for comparing a saved run's
    settings with requested ones by field name."""
    version = data.get("format_version", 1)
    flat = {"preset": "custom" if version == 1 else "safe"}  # as from_dict reads them
    if version == 3:
        flat.update({k: v for g in GROUPS if isinstance(data.get(g), dict)
                     for k, v in data[g].items()})  # fmt: skip
        flat["preset"] = data.get("preset", "safe")
    else:
        flat.update({k: v for k, v in data.items() if k != "format_version"})
        if flat.get("gating_kernel") in EXPERIMENTAL_GATING_KERNELS:  # as AgentSettings does
            flat["gating_kernel_rule"], flat["gating_kernel"] = flat["gating_kernel"], "fixed"
        flat.setdefault("gating_kernel_rule", None)
    missing = {k.rpartition(".")[2]: v for k, v in missing_field_values(data, version).items()}
    return {**missing, **flat}
