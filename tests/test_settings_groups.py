"""AgentSettings as nested groups: a flat name and its dotted name make the same change in
the same group, every settings.json version reads to the same settings, wrong names are
refused by name, and ``--help`` lists no experimental lever."""

from __future__ import annotations

import dataclasses
import json

import pytest

from moderl_ocp.agent.decisions import gating_kernel_rule, learns_gating_kernel
from moderl_ocp.agent.setting_groups import FIELD_GROUP, GROUPS, PUBLIC_GROUPS, group_fields
from moderl_ocp.agent.settings import AgentSettings, flat_values

#: one change per group, to a value no preset has: (field, --set text, parsed value)
CHANGES = [
    ("seed", "3", 3),
    ("delta", "0.2", 0.2),
    ("max_epochs", "7", 7),
    ("risk", "joint", "joint"),
    ("probe_steps", "3", 3),
    ("exploit_delta", "0.05", 0.05),
    ("max_lost_episodes", "5", 5),
    ("mode_pessimism", "0.1", 0.1),
]


def test_every_group_is_changed():
    assert {FIELD_GROUP[f] for f, _, _ in CHANGES} == set(GROUPS)


@pytest.mark.parametrize("field,text,value", CHANGES)
def test_a_flat_and_a_dotted_set_make_the_same_change_in_its_group(field, text, value):
    base = AgentSettings()
    group = FIELD_GROUP[field]
    flat = base.with_overrides([f"{field}={text}"])
    nested = base.with_overrides([f"{group}.{field}={text}"])
    assert flat == nested == base.replace(**{field: value}) == AgentSettings(**{field: value})
    assert flat == dataclasses.replace(base, **{field: value})  # the stdlib way too
    assert getattr(getattr(flat, group), field) == value != getattr(getattr(base, group), field)
    for other in GROUPS:  # nothing else moved
        if other != group:
            assert getattr(flat, other) == getattr(base, other), other


def test_the_cli_reads_flat_and_dotted_set_alike():
    from moderl_ocp.agent.cli import _settings_from_args
    from moderl_ocp.cli import build_parser

    def settings(*sets: str) -> AgentSettings:
        argv = ["run", "--preset", "strict"] + [x for s in sets for x in ("--set", s)]
        return _settings_from_args(build_parser().parse_args(argv), demo=False)

    flat = settings("delta=0.2", "max_epochs=7", "mode_pessimism=0.1")
    nested = settings("schedule.delta=0.2", "model.max_epochs=7", "experimental.mode_pessimism=0.1")
    assert flat == nested
    assert (flat.schedule.delta, flat.model.max_epochs, flat.experimental.mode_pessimism) == (
        0.2, 7, 0.1,
    )  # fmt: skip
    assert flat.preset == "strict" and flat.probe.probe_steps == 4


def _version_2(settings: AgentSettings) -> dict:
    """The flat settings.json version 2 wrote for ``settings``."""
    flat = {"format_version": 2, **settings.flat()}
    rule = flat.pop("gating_kernel_rule")
    if rule is not None:
        flat["gating_kernel"] = rule  # version 2 had the one field
    return flat


@pytest.mark.parametrize(
    "settings",
    [
        AgentSettings.from_preset("paper", seed=4, gating_kernel="learned"),
        AgentSettings.from_preset(
            "strict",
            explore_target="frontier",
            frontier_level=0.6,
            risk_calibration=0.3,
            budget_pacing=True,
        ),  # fmt: skip
        AgentSettings(mode_pessimism=0.2, terminal_delta=0.05, gating_prior_mean=0.5),
    ],
)
def test_a_flat_version_2_file_loads_equal_to_its_nested_version_3_rewrite(settings):
    v2 = json.loads(json.dumps(_version_2(settings)))
    loaded = AgentSettings.from_dict(v2)
    v3 = json.loads(json.dumps(loaded.to_dict()))
    assert v3["format_version"] == 3 and set(v3) == {"format_version", "preset", *GROUPS}
    assert loaded == AgentSettings.from_dict(v3) == settings
    assert flat_values(v2) == flat_values(v3) == settings.flat()  # what a sweep compares


def test_the_experimental_levers_of_an_old_file_land_in_the_experimental_group():
    old = _version_2(AgentSettings.from_preset("paper"))
    old.update(gating_kernel="learned_after_violation", explore_target="frontier",
               frontier_level=0.5, budget_pacing=True)  # fmt: skip
    s = AgentSettings.from_dict(old)
    assert s.experimental.gating_kernel_rule == "learned_after_violation"
    assert s.model.gating_kernel == "fixed"  # the rule replaces it
    assert gating_kernel_rule(s) == "learned_after_violation"
    assert learns_gating_kernel(s, reached_before=False, violated_before=True)
    assert (s.experimental.explore_target, s.experimental.budget_pacing) == ("frontier", True)
    # a public word by its flat name clears the experimental rule again
    back = s.replace(gating_kernel="learned_after_reached")
    assert back.experimental.gating_kernel_rule is None
    assert gating_kernel_rule(back) == "learned_after_reached"


@pytest.mark.parametrize(
    "overrides,match",
    [
        (
            ["bogus=1"],
            r"AgentSettings has no field 'bogus' \(got bogus='1'\); accepted: a group \(run, ",
        ),
        (["plan.delta=0.2"], r"AgentSettings.plan has no field 'delta' \(it is schedule.delta\)"),
        (["nope.delta=0.2"], r"AgentSettings has no group 'nope' \(in nope.delta='0.2'\)"),
        (["schedule.delta"], r"--set expects FIELD=VALUE or GROUP.FIELD=VALUE; got "),
        (["model.gating_kernel=learned"], r"AgentSettings.model.gating_kernel must be one of"),
        (["experimental.gating_kernel_rule=fixed"], r"gating_kernel_rule must be None or one of"),
    ],
)
def test_a_wrong_name_is_refused_naming_it_and_what_is_accepted(overrides, match):
    with pytest.raises(ValueError, match=match):
        AgentSettings().with_overrides(overrides)


def test_wrong_names_in_python_and_in_files_are_refused_by_name():
    with pytest.raises(ValueError, match=r"no field 'bogus' \(got bogus=1\); accepted: .*delta"):
        AgentSettings(bogus=1)
    with pytest.raises(ValueError, match="AgentSettings.schedule must be a ScheduleSettings"):
        AgentSettings(schedule=0.3)
    nested = AgentSettings().to_dict()
    with pytest.raises(ValueError, match=r"unknown AgentSettings.plan fields: \['typo'\]"):
        AgentSettings.from_dict({**nested, "plan": {**nested["plan"], "typo": 1}})
    with pytest.raises(ValueError, match=r"version-3 settings file: \['delta'\]"):
        AgentSettings.from_dict({**nested, "delta": 0.2})  # version 3 holds groups only
    with pytest.raises(ValueError, match=r"version-2 settings file: \['typo'\]"):
        AgentSettings.from_dict({"format_version": 2, "typo": 1})
    with pytest.raises(AttributeError, match="it is settings.schedule.delta"):
        AgentSettings().delta  # noqa: B018  (a flat read says where the field lives)


def test_help_lists_the_public_groups_and_no_experimental_lever(capsys):
    from moderl_ocp.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--help"])
    text = capsys.readouterr().out
    for group in PUBLIC_GROUPS:
        assert f"{group}: {group_fields(group)[0]}" in text
    assert "experimental" not in text
    for name in group_fields("experimental"):
        assert name not in text, name
    # still accepted by --set
    s = AgentSettings().with_overrides(["experimental.mode_pessimism=0.1", "budget_pacing=true"])
    assert s.experimental.mode_pessimism == 0.1 and s.experimental.budget_pacing


def test_a_preset_builds_its_groups():
    from moderl_ocp.agent.presets import PRESETS

    for name, groups in PRESETS.items():
        s = AgentSettings.from_preset(name)
        for group, values in groups.items():
            assert getattr(s, group) == GROUPS[group](**values), (name, group)


def test_the_figures_read_a_field_of_every_settings_json_version():
    from moderl_ocp.runfiles import setting

    s = AgentSettings(scenario="tip", risk="joint")
    for data in (s.to_dict(), _version_2(s), s.flat()):
        assert setting(data, "run", "scenario") == "tip"
        assert setting(data, "plan", "risk") == "joint"
    assert setting({"format_version": 3, "run": {}}, "run", "scenario", "paper") == "paper"


def test_the_preset_is_no_setting_and_the_probe_says_how_to_turn_it_off():
    with pytest.raises(ValueError, match=r"the preset is chosen with --preset NAME"):
        AgentSettings.from_preset("safe").with_overrides(["preset=paper"])
    with pytest.raises(ValueError, match=r"set probe.probe_steps=1 as well"):
        AgentSettings(terminal_probe=False)
    assert AgentSettings(terminal_probe=False, probe_steps=1).probe.terminal_probe is False
    with pytest.raises(ValueError, match=r"are experimental.gating_kernel_rule"):
        AgentSettings(gating_kernel="bogus")
