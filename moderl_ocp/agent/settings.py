"""Settings of a ModeRL run (Algorithm 1), as one frozen, documented dataclass; the field
defaults are the ``safe`` preset (:mod:`moderl_ocp.agent.presets`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from moderl_ocp.agent.presets import PAPER, preset_fields
from moderl_ocp.agent.schedules import ExponentialSchedule
from moderl_ocp.agent.validation import (
    check_agent_settings,
    check_combinations,
    check_field_ranges,
    check_field_types,
    parse_override,
)
from moderl_ocp.ocp.problem import SCENARIO_STATE_BACKOFF, SCENARIO_STATE_MARGIN

#: the version of ``settings.json`` this code writes (1: no ``format_version`` key, written
#: before the presets; its missing fields take the values of that time, not the safe preset)
SETTINGS_FORMAT_VERSION = 2

#: the values a version-1 settings.json meant for fields it may lack: the defaults of its time
_V1_DEFAULTS: dict = {**PAPER, "preset": "custom"}


@dataclass(frozen=True)
class AgentSettings:
    """Everything that defines a ModeRL run; saved as ``settings.json`` in the run directory.

    ``AgentSettings()`` is the ``safe`` preset; :meth:`from_preset` builds the others
    (``strict``, ``paper``), and any field can be changed on top of a preset.

    Attributes:
        preset: the preset these settings were built from (``safe``, ``strict``,
            ``paper``; ``custom`` for a run written before the presets). Recorded in
            settings.json, so a resumed run keeps it; it selects nothing by itself.
        scenario: a shipped scenario (``paper``, ``obstacle``, ``tip``, ``point_mass``), a
            path to a JSON/TOML scenario file (docs/scenarios.md), or ``custom``: the env and
            task were handed to ``ModeRLRun.start`` in Python.
        strategy: planning strategy: greedy, greedy_constrained, moderl, myopic, aleatoric.
        episodes: total number of episodes of the run (episode 0 trains on D0 only).
        seed: seeds D0 collection, the environment noise, and the model initialisation.
        delta: initial constraint level δ0 ∈ (0, 1) (paper: 0.3).
        delta_rate: δ_i = δ0 · delta_rate^(i / delta_steps); 1.0 keeps δ constant.
        delta_steps: episodes per δ decay step.
        delta_min: δ never falls below this.
        beta: initial exploration weight β0 ≥ 0 (paper: 10).
        beta_rate: β_i = β0 · beta_rate^(i / beta_steps) (paper: 0.96).
        beta_steps: episodes per β decay step (paper: 10).
        beta_after_reached: if set, β for every episode after the first one that reached
            the target (exploration has found the way; the exploration term pulls plans onto
            the constraint boundary, where the learned gating is least reliable). ``None``
            (the paper) keeps the schedule.
        use_mpc: execute the plan with receding-horizon MPC instead of open loop.
        mpc_horizon: ``shrinking`` (plan to the episode end, T − t steps) or ``receding``
            (always T steps ahead) when ``use_mpc``.
        mpc_scheme: how each MPC step solves (``MPCSettings.scheme``): ``ipopt`` (a full
            re-solve: what every preset was measured with) or ``rti`` (one real-time SQP
            iteration with zero-order uncertainty, the library's MPC default; not yet
            measured in the loop's safety tables).
        solved_distance: an episode reached the target when its final distance to the
            target is at most this (0.25); it is a *success* when it also never left the
            desired mode (judged by the environment's true mode, for evaluation only).
        solved_consecutive: stop early after this many consecutive successes
            (0 disables early stopping).
        stop_after_success: if set, stop this many episodes after the first success (the
            exploit phase that the results tables measure); None keeps going.
        num_initial_trajectories: N0, random trajectories in D0 (paper: 50).
        num_experts: K, number of dynamic modes of the model.
        num_inducing_experts: M_f, inducing points per expert (paper: 50).
        num_inducing_gating: M_h, inducing points of the gating network (paper: 90).
        gating_lengthscale: the gating kernel's lengthscale, fixed during training (paper:
            0.8); a smaller one lets the learned boundary follow sharper corners but
            extends the δ-region less far beyond the data.
        gating_variance: the gating kernel's variance σ²_h in (0, 100] (paper: 1), fixed
            while the gating kernel is (``gating_kernel``). A larger one lets the latent h
            grow further from 0 where data pin it down, so the 1 − δ contour reaches
            further beyond the data; unexplored states are at Φ(c / √(1 + σ²_h)), which
            is ½ for c = 0 and nearer ½ for a larger variance otherwise.
        gating_kernel: ``fixed`` (the paper: ``gating_variance`` and ``gating_lengthscale``
            kept), ``learned`` (trained with the rest, from D0 on) or ``learned_after_reached``
            (fixed while exploring, trained from the retraining after the first episode
            that reached the target on: once the way is known, the boundary along it may
            sharpen to the data's corners and tips) or ``lengthscales_after_reached`` (the
            same, the lengthscales only: the variance stays at ``gating_variance``, so the
            latent's scale, and with it how unexplored states are judged, does not grow) or
            ``learned_after_violation`` (trained from the retraining after the first episode
            the agent judged to have left the desired mode, ``inferred_violation``: from
            then on the data hold transitions of the other mode, so the kernel is fitted
            to both sides of a boundary instead of to D0's desired mode alone).
        gating_prior_mean: a fixed constant prior mean of the gating function h: what the
            model believes about states far from all data, Pr(α = k*) = Φ(c / √(1 + σ²_h))
            there (0, the paper: ½, an unexplored state is a coin flip; 1: 0.76 with
            σ²_h = 1). Only the unexplored states feel it: near data the posterior follows
            the data.
        max_epochs: cap on training epochs per episode (paper: 20 000, early stopping).
        patience: early-stopping patience in epochs (paper: 50).
        mode_probability: ``paper`` (Eq. 18b) or ``integrated`` (Eq. 15) constraint.
        mode_margin: a margin r ≥ 0 (state units) around the learned mode boundary
            (``OCPProblem.mode_margin``; needs ``mode_probability="integrated"``): the mode
            probability integrates over N(μ_t, Σ_t + r² I), so a plan keeps about r away
            from where the gating falls steeply, and flat (unexplored) regions are hardly
            affected. 0 (the paper) plans right on the learned 1 − δ contour.
        mode_pessimism: κ ≥ 0: every plan's mode probability uses the lower confidence bound
            μ_h − κσ_h of the gating latent (``export.mode_probability``), so a state the
            data have not pinned down counts as risky while a well-observed one keeps its
            probability. 0 (the paper) trusts the posterior mean.
        risk: ``per_step`` (paper), ``joint`` (Bonferroni δ/T per step) or ``episode``
            (one summed-risk budget per episode, kept across MPC re-plans; docs/agent.md).
        risk_calibration: the rate η of the closed-loop calibration: with ``episode`` of
            the summed-risk budget, with ``per_step``/``joint`` of the δ of the levels
            (capped at ½), b_i = δ_i · exp(η Σ_{j<i} (δ_j − v̂_j) / δ_j), where
            v̂_j ∈ {0, 1} says whether the agent *inferred* from episode j's transitions
            (the model's responsibilities) that it left the desired mode. The budget grows
            after safe episodes and shrinks after violating ones; over N episodes the
            inferred violating fraction is δ − δ·log(b_N/b_0)/(ηN) (for constant δ), so
            at most δ whenever the budget ends above where it started. 0 keeps b_i = δ_i.
        refresh_inducing: before each retraining, move the gating network's inducing
            inputs onto a space-filling subset of all visited states (carrying the
            posterior over); the paper keeps them where D0 put them.
        terminal_probe: after the T planned steps take one more (zero) action and keep the
            transition, so the mode at the final state s_T is observed like every other
            (the probe's own next state counts for neither return nor violation).
        probe_steps: how many actions the terminal probe takes (``safe``: 4; the paper's
            probe is 1, the zero action; with ``terminal_probe``). For n > 1 every probe action is the hover
            action (the smallest predicted drift under the desired expert): the agent
            dwells at s_T and keeps every transition, so the gating sees more evidence at
            the final state, where the plan meets the frontier of what it knows. The
            states the dwell passes through after s_T count for ``violated``.
        exploit_after: when the agent stops exploring: ``"success"`` (once it infers a
            success of its own: target reached and no transition it attributes to another
            mode), ``"reached"`` (once it has reached the target at all: it has found a
            way, which may need tightening) or None (never; the paper). From then on it
            plans with β = 0, δ = ``exploit_delta`` and (``episode``) the uncalibrated
            budget.
        exploit_delta: δ of the exploit phase (None: the schedule's δ_i).
        exploit_when_reachable: every exploring episode first solves the exploit phase's
            problem (β = 0, ``exploit_delta``, the exploit margin); when that plan is
            feasible and its predicted final state is within ``solved_distance`` of the
            target, the episode exploits with it (marked ``exploit``) instead of exploring.
        exploit_model: what the exploit phase plans with: ``"latest"`` (the model retrained
            on all data, every episode) or ``"success"`` (once the agent has judged an
            exploit-phase episode a success of its own, every later episode plans, and runs
            its MPC, with that episode's model snapshot, levels and plan as warm start: it
            repeats what worked, and only the transition noise differs; the model is still
            retrained and saved, but not planned with).
        exploit_starts: where the exploit phase's plans start: ``previous`` (the last plan,
            and the §5.1 warm start only if that solve fails) or ``both`` (every
            exploit-phase plan is also solved from the §5.1 warm start and the better one
            is kept: feasible first, then converged, then the lower objective). The last
            plan can hold the exploit phase in a poor local optimum, e.g. after an arrival
            across the region, whose way the exploit level closes. A repeated success
            (``exploit_model="success"``) keeps its own plan. Without ``exploit_after`` there
            is no exploit phase and this has no effect. The episode's ``iterations`` are the
            kept solve's, its ``solve_time_s`` counts both.
        explore_target: what exploring plans (β > 0) steer to: ``"target"`` (the task's;
            the paper) or ``"frontier"``. With ``frontier`` the planner first solves an
            optimistic route to the target (greedy, every state at Pr(α = k*) ≥
            ``frontier_level``: it passes unexplored states and avoids what the model
            believes turbulent), and the episode's
            plan and MPC steer to the route's first state below the episode's level 1 − δ
            (under the episode's own model), where the route leaves the known region.
            When the whole route is known (or the optimistic solve fails) they steer to
            the target.
        frontier_level: the optimistic route's level (default 0.499: unexplored states,
            at the gating prior ½ when ``gating_prior_mean`` is 0, pass; states the model
            believes turbulent do not). The route uses the episode's mode margin. Must lie
            below 1 − δ0; an episode whose δ has grown past 1 − frontier_level (a growing
            schedule, the calibration) steers to the target.
        exploit_margin: the mode margin r of the exploit phase (None: ``mode_margin``). The
            way is known by then, so a wider berth around the boundary costs little; it
            needs ``mode_probability="integrated"`` when > 0.
        terminal_delta: if set, the plan's final state must have Pr(α_T = k*) ≥ 1 − this
            (``OCPProblem.terminal_delta``); None: the level of every step.
        state_margin: the plan's predicted means keep this distance from the domain edge
            (the environment terminates an episode that leaves the domain).
        state_backoff: and, in addition, this many predicted standard deviations.
        budget_guard: keep the promise when the task is not solved: the agent counts the
            episodes it inferred (from the model's responsibilities, without labels) to have
            left the desired mode; once one more would take that count above
            ⌊δ0 · episodes⌋, it stops exploring. Every later episode repeats a success of its
            own if it has one (``exploit_model="success"``), and otherwise holds at the start
            with the hover action (no training, no plan), marked ``held`` in the metrics.
        budget_pacing: while exploring, scale δ by the share of the violation allowance
            ⌊δ0 · episodes⌋ still unspent: δ · (allowed − inferred) / allowed, so that the
            plans grow more careful as the agent infers violations (before the budget guard
            would stop them).
        footing_guard: a run that has lost its footing falls back instead of executing
            infeasible iterates: an MPC step whose solve failed with a violated constraint
            executes the last feasible plan's next action (the hover when there is none);
            an episode whose retrained model puts the start state below the level holds
            at the start. Such episodes are marked ``lost_footing``; after
            ``max_lost_episodes`` of them the run stops exploring (held episodes, as for
            the budget guard) and says so.
        max_lost_episodes: see ``footing_guard`` (an episode has lost its footing when its
            start was refused or at least half of its MPC steps fell back).
        progress: print one line per episode (``moderl-ocp run``; sweeps run quietly).
    """

    preset: str = "safe"

    scenario: str = "paper"
    strategy: str = "moderl"
    episodes: int = 30
    seed: int = 0
    delta: float = 0.3
    delta_rate: float = 1.0
    delta_steps: int = 10
    delta_min: float = 0.01
    beta: float = 10.0
    beta_rate: float = 0.96
    beta_steps: int = 10
    beta_after_reached: float | None = None
    use_mpc: bool = True
    mpc_horizon: str = "shrinking"
    mpc_scheme: str = "ipopt"
    solved_distance: float = 0.25
    solved_consecutive: int = 0
    stop_after_success: int | None = None
    num_initial_trajectories: int = 50
    num_experts: int = 2
    num_inducing_experts: int = 50
    num_inducing_gating: int = 90
    gating_lengthscale: float = 0.8
    gating_variance: float = 1.0
    gating_kernel: str = "learned_after_reached"
    gating_prior_mean: float = 0.0
    max_epochs: int = 20000
    patience: int = 50
    mode_probability: str = "integrated"
    mode_margin: float = 0.2
    mode_pessimism: float = 0.0
    risk: str = "per_step"
    risk_calibration: float = 0.0
    terminal_delta: float | None = None
    refresh_inducing: bool = True
    terminal_probe: bool = True
    probe_steps: int = 4
    exploit_after: str | None = "reached"
    exploit_delta: float | None = 0.1
    exploit_when_reachable: bool = True
    exploit_margin: float | None = None
    exploit_model: str = "success"
    exploit_starts: str = "both"
    explore_target: str = "target"
    frontier_level: float = 0.499
    state_margin: float = SCENARIO_STATE_MARGIN
    state_backoff: float = SCENARIO_STATE_BACKOFF
    budget_guard: bool = True
    budget_pacing: bool = False
    footing_guard: bool = True
    max_lost_episodes: int = 3
    progress: bool = True

    def __post_init__(self) -> None:
        from moderl_ocp.agent.system import settings_task

        check_field_types(self)  # a value of the wrong type or NaN/inf, named by its field
        check_field_ranges(self)  # each field on its own: range or accepted words
        check_combinations(self)  # fields that need another field's value
        task = settings_task(self.scenario)  # the shipped/file task; None for "custom"
        if task is not None:  # the planner's own checks now, not after D0 and episode 0
            from moderl_ocp.ocp.problem import OCPProblem

            try:
                OCPProblem.from_scenario(
                    task, state_margin=self.state_margin, state_backoff=self.state_backoff
                )
            except (TypeError, ValueError) as err:
                raise ValueError(str(err)) from err
        check_agent_settings(self)  # schedules over the whole run, sizes, K

    @property
    def probe_count(self) -> int:
        """Probe actions taken after the T planned steps: ``probe_steps``, or 0 without
        ``terminal_probe``."""
        return self.probe_steps if self.terminal_probe else 0

    def beta_for(self, episode: int, reached_before: bool) -> float:
        """β of ``episode``: the schedule, or ``beta_after_reached`` once the target has been
        reached in an earlier episode (when that is set)."""
        if reached_before and self.beta_after_reached is not None:
            return float(self.beta_after_reached)
        return self.beta_schedule(episode)

    @property
    def beta_schedule(self) -> ExponentialSchedule:
        """β_i schedule (exponential decay, paper App. C)."""
        return ExponentialSchedule(self.beta, self.beta_rate, self.beta_steps)

    def learns_gating_kernel(self, reached_before: bool, violated_before: bool = False) -> bool:
        """Whether the retraining trains the gating kernel's hyperparameters
        (``gating_kernel``), given whether an earlier episode reached the target and
        whether the agent inferred a violation in an earlier episode."""
        kind = self.gating_kernel
        return (
            kind == "learned"
            or (kind.endswith("_after_reached") and reached_before)
            or (kind == "learned_after_violation" and violated_before)
        )

    def gating_kernel_fixing(
        self, reached_before: bool, violated_before: bool = False
    ) -> tuple[bool, bool]:
        """(kernel fixed, variance fixed) of the retraining, the arguments of
        ``MixtureOfSVGPExperts.set_fix_gating_kernel``."""
        learn = self.learns_gating_kernel(reached_before, violated_before)
        return not learn, self.gating_kernel == "lengthscales_after_reached"

    def plans_both_starts(self, exploit: bool, repeat: bool) -> bool:
        """Whether an episode's plan is solved from the §5.1 warm start as well as from the
        last plan (``exploit_starts``): exploit-phase episodes that repeat no success."""
        return self.exploit_starts == "both" and exploit and not repeat

    def margin_for(self, exploit: bool) -> float:
        """The mode margin r of an episode: ``exploit_margin`` when exploiting (if set),
        else ``mode_margin``."""
        if exploit and self.exploit_margin is not None:
            return float(self.exploit_margin)
        return float(self.mode_margin)

    @property
    def delta_schedule(self) -> ExponentialSchedule:
        """δ_i schedule (constant unless ``delta_rate`` ≠ 1)."""
        return ExponentialSchedule(
            self.delta, self.delta_rate, self.delta_steps, minimum=self.delta_min
        )

    @classmethod
    def from_preset(cls, name: str = "safe", **changes) -> AgentSettings:
        """The settings of preset ``name`` (``safe``, ``strict``, ``paper``), with ``changes``
        to any field on top (``AgentSettings.from_preset("paper", episodes=10)``)."""
        return cls(**{**preset_fields(name), **changes})

    def to_dict(self) -> dict:
        """The settings.json content: every field plus ``format_version``."""
        return {"format_version": SETTINGS_FORMAT_VERSION, **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict) -> AgentSettings:
        """Inverse of :meth:`to_dict`. A file without ``format_version`` (version 1, written
        before the presets) gets the values of its time for the fields it lacks
        (:func:`missing_field_values`); a newer version than this code reads is refused."""
        data = dict(data)
        version = data.pop("format_version", 1)
        if version not in (1, SETTINGS_FORMAT_VERSION):
            raise ValueError(
                f"settings format_version {version!r} is not one this version reads "
                f"(1 or {SETTINGS_FORMAT_VERSION}); upgrade moderl_ocp to read it"
            )
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown AgentSettings fields: {sorted(unknown)}")
        return cls(**{**missing_field_values(data, version), **data})

    def with_overrides(self, overrides: list[str]) -> AgentSettings:
        """Apply ``FIELD=VALUE`` strings (the CLI's ``--set``), converting to each field's type."""
        types = {f.name: f.type for f in fields(self)}
        changes: dict = {}
        for item in overrides:
            name, sep, text = item.partition("=")
            name = name.strip().replace("-", "_")
            if not sep or name not in types:
                raise ValueError(
                    f"--set expects FIELD=VALUE with FIELD one of {sorted(types)}; got {item!r}"
                )
            changes[name] = parse_override(name, types[name], text)
        return self.replace(**changes)

    def replace(self, **changes) -> AgentSettings:
        """A copy with ``changes`` (validated like a new instance)."""
        data = asdict(self)
        data.update(changes)
        return AgentSettings(**data)


def missing_field_values(data: dict, version: int) -> dict:
    """The values a settings.json of ``version`` meant for the fields it does not hold: the
    defaults of its time for version 1 (the paper's values where the safe preset changed
    them), the current defaults otherwise."""
    known = {f.name: f.default for f in fields(AgentSettings)}
    missing = {k: v for k, v in known.items() if k not in data}
    if version == 1:
        missing.update({k: v for k, v in _V1_DEFAULTS.items() if k in missing})
    return missing
