"""Presets: the safe default, the paper's settings, strict, the settings.json versions, and
the CLI's --preset."""

from __future__ import annotations

import json
from dataclasses import fields

import pytest

from moderl_ocp.agent.presets import PAPER, PRESETS, SAFE, STRICT, preset_fields
from moderl_ocp.agent.setting_groups import GROUPS, ExperimentalSettings
from moderl_ocp.agent.settings import SETTINGS_FORMAT_VERSION, AgentSettings


def test_the_defaults_are_the_safe_preset():
    assert AgentSettings() == AgentSettings.from_preset("safe")
    for group, values in SAFE.items():
        defaults = {f.name: f.default for f in fields(GROUPS[group])}
        for name, value in values.items():
            assert defaults[name] == value, f"{group}.{name}"
    assert AgentSettings().preset == "safe"
    for values in PRESETS.values():  # no preset sets an experimental lever
        assert "experimental" not in values
    assert AgentSettings.from_preset("paper").experimental == ExperimentalSettings()


def test_the_paper_preset_is_the_papers_configuration():
    """App. C / Table 1: δ = 0.3, β0 = 10 decaying at 0.96 every 10 episodes, M_f = 50,
    M_h = 90, N0 = 50, gating lengthscale 0.8 (fixed), per-step δ, open loop, Eq. 18b,
    no exploit phase, no guards."""
    p = AgentSettings.from_preset("paper")
    assert (p.schedule.delta, p.schedule.beta, p.schedule.beta_rate, p.schedule.beta_steps) == (
        0.3,
        10.0,
        0.96,
        10,
    )
    assert (p.model.num_inducing_experts, p.model.num_inducing_gating, p.run.num_initial_trajectories) == (
        50, 90, 50,
    )  # fmt: skip
    assert (p.model.gating_lengthscale, p.model.gating_variance, p.model.gating_kernel) == (
        0.8,
        1.0,
        "fixed",
    )
    assert (p.plan.risk, p.plan.mode_probability, p.plan.mode_margin) == ("per_step", "paper", 0.0)
    assert not p.plan.use_mpc and p.exploit.exploit_after is None
    assert not (
        p.probe.terminal_probe
        or p.model.refresh_inducing
        or p.guard.budget_guard
        or p.guard.footing_guard
    )


def test_strict_is_safe_tightened_and_presets_are_task_free():
    s = AgentSettings.from_preset("strict")
    assert s.schedule.delta == 0.1 and s.probe.probe_steps == 4 and s.model.gating_variance == 9.0
    assert (
        s.exploit.exploit_delta < s.schedule.delta
        and s.guard.budget_guard
        and s.guard.footing_guard
    )
    assert set(STRICT) == set(SAFE) == set(PAPER)  # every preset sets the same groups
    flat = [set(preset_fields(name)) for name in PRESETS]
    assert flat[0] == flat[1] == flat[2]  # and the same fields
    for name in PRESETS:  # no field of a preset names a task
        assert "scenario" not in preset_fields(name) and "episodes" not in preset_fields(name)


def test_a_preset_takes_changes_on_top_and_unknown_names_are_refused():
    s = AgentSettings.from_preset("paper", episodes=7, scenario="tip")
    assert (s.run.episodes, s.run.scenario, s.preset, s.plan.use_mpc) == (7, "tip", "paper", False)
    with pytest.raises(ValueError, match=r"preset must be one of \['safe', 'strict', 'paper'\]"):
        AgentSettings.from_preset("bold")
    with pytest.raises(ValueError, match="AgentSettings.preset"):
        AgentSettings(preset="bold")


def test_settings_json_versions():
    s = AgentSettings.from_preset("strict", seed=4)
    d = s.to_dict()
    assert d["format_version"] == SETTINGS_FORMAT_VERSION
    assert AgentSettings.from_dict(json.loads(json.dumps(d))) == s
    assert set(d) == {"format_version", "preset", *GROUPS}  # nested: one object per group
    # a version-1 file (flat, no format_version, written before the presets) lacking
    # fields: those take the values of its time, not the safe preset's
    old = {
        k: v
        for k, v in AgentSettings.from_preset("paper").flat().items()
        if k not in ("preset", "budget_guard", "footing_guard", "exploit_starts", "use_mpc")
    }
    loaded = AgentSettings.from_dict(old)
    assert (loaded.preset, loaded.guard.budget_guard, loaded.guard.footing_guard) == (
        "custom", False, False,
    )  # fmt: skip
    assert loaded.exploit.exploit_starts == "previous" and loaded.plan.use_mpc is False
    # a version-2 file (flat) lacking a field gets today's default
    new = {"format_version": 2, **AgentSettings().flat()}
    del new["exploit_starts"]
    assert AgentSettings.from_dict(new).exploit.exploit_starts == "both"
    # a version-3 file lacking a field of a group gets today's default too
    nested = AgentSettings.from_preset("strict", max_epochs=500).to_dict()
    del nested["model"]["max_epochs"]
    assert AgentSettings.from_dict(nested) == AgentSettings.from_preset("strict")
    with pytest.raises(ValueError, match="format_version 4"):
        AgentSettings.from_dict({**d, "format_version": 4})


def _args(argv):
    from moderl_ocp.cli import build_parser

    return build_parser().parse_args(argv)


def test_cli_preset_selects_the_settings():
    from moderl_ocp.agent.cli import _settings_from_args

    assert _settings_from_args(_args(["run"]), demo=False) == AgentSettings(episodes=30)
    strict = _settings_from_args(_args(["run", "--preset", "strict", "--seed", "2"]), False)
    assert strict == AgentSettings.from_preset("strict", seed=2)
    paper = _settings_from_args(_args(["run", "--preset", "paper", "--mpc"]), demo=False)
    assert paper.preset == "paper" and paper.plan.use_mpc and paper.exploit.exploit_after is None
    demo = _settings_from_args(_args(["demo"]), demo=True)
    assert demo.preset == "safe" and demo.run.scenario == "obstacle" and demo.guard.budget_guard


def test_cli_refuses_preset_with_resume_and_unknown_presets(tmp_path, capsys):
    from moderl_ocp.cli import main

    with pytest.raises(SystemExit) as err:
        main(["run", "--preset", "bold"])
    assert err.value.code == 2
    assert "invalid choice: 'bold'" in capsys.readouterr().err
    assert main(["run", "--resume", str(tmp_path), "--preset", "paper"]) == 2
    assert "--preset cannot be combined with --resume" in capsys.readouterr().err


def test_the_presets_run_the_mpc_scheme_they_were_measured_with():
    """Every preset's MPC is the IPOPT re-solve (the scheme of the safety tables); the
    library's MPC default is the real-time scheme, selectable with mpc_scheme."""
    from moderl_ocp.agent.planning import Planner
    from moderl_ocp.envs import paper_scenario
    from moderl_ocp.ocp import MPCSettings
    from moderl_ocp.testing.models import synthetic_snapshot

    assert MPCSettings().scheme == "rti"
    snap = synthetic_snapshot(num_inducing=10, num_gating_inducing=20)
    for name in ("safe", "strict", "paper"):
        s = AgentSettings.from_preset(name)
        assert s.plan.mpc_scheme == "ipopt"
    for scheme in ("ipopt", "rti"):
        planner = Planner(paper_scenario(), AgentSettings(mpc_scheme=scheme))
        plan = planner.plan(snap, beta=0.0, delta=0.3)
        assert planner.mpc_policy(snap, plan, beta=0.0, delta=0.3).settings.scheme == scheme
    with pytest.raises(ValueError, match="AgentSettings.plan.mpc_scheme"):
        AgentSettings(mpc_scheme="fast")
