"""The groups of :class:`~moderl_ocp.agent.settings.AgentSettings`: frozen dataclasses with a
docstring per field. The defaults are the ``safe`` preset's values. Field names are unique
across the groups, so a flat name (``delta``) names one field (``schedule.delta``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

from moderl_ocp.agent.schedules import ExponentialSchedule
from moderl_ocp.agent.validation import check_group
from moderl_ocp.ocp.problem import SCENARIO_STATE_BACKOFF, SCENARIO_STATE_MARGIN


@dataclass(frozen=True)
class RunSettings:
    """What the run is: its task, strategy, length and seed, and when it counts as solved.

    Attributes:
        scenario: a shipped scenario (``paper``, ``obstacle``, ``tip``, ``point_mass``), a
            path to a JSON/TOML scenario file (docs/scenarios.md), or ``custom``: the env and
            task were handed to ``ModeRLRun.start`` in Python.
        strategy: planning strategy: greedy, greedy_constrained, moderl, myopic, aleatoric.
        episodes: total number of episodes of the run (episode 0 trains on D0 only).
        seed: seeds D0 collection, the environment noise, and the model initialisation.
        num_initial_trajectories: N0, random trajectories in D0 (paper: 50).
        solved_distance: an episode reached the target when its final distance to the
            target is at most this (0.25); it is a *success* when it also never left the
            desired mode (judged by the environment's true mode, for evaluation only).
        solved_consecutive: stop early after this many consecutive successes
            (0 disables early stopping).
        stop_after_success: if set, stop this many episodes after the first success (the
            exploit phase that the results tables measure); None keeps going.
        progress: print one line per episode (``moderl-ocp run``; sweeps run quietly).
    """

    GROUP: ClassVar[str] = "run"

    scenario: str = "paper"
    strategy: str = "moderl"
    episodes: int = 30
    seed: int = 0
    num_initial_trajectories: int = 50
    solved_distance: float = 0.25
    solved_consecutive: int = 0
    stop_after_success: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class ScheduleSettings:
    """The constraint level δ_i and the exploration weight β_i of each episode.

    Attributes:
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
    """

    GROUP: ClassVar[str] = "schedule"

    delta: float = 0.3
    delta_rate: float = 1.0
    delta_steps: int = 10
    delta_min: float = 0.01
    beta: float = 10.0
    beta_rate: float = 0.96
    beta_steps: int = 10
    beta_after_reached: float | None = None

    def __post_init__(self) -> None:
        check_group(self)

    @property
    def delta_schedule(self) -> ExponentialSchedule:
        """δ_i schedule (constant unless ``delta_rate`` ≠ 1)."""
        return ExponentialSchedule(
            self.delta, self.delta_rate, self.delta_steps, minimum=self.delta_min
        )

    @property
    def beta_schedule(self) -> ExponentialSchedule:
        """β_i schedule (exponential decay, paper App. C)."""
        return ExponentialSchedule(self.beta, self.beta_rate, self.beta_steps)


@dataclass(frozen=True)
class ModelSettings:
    """The dynamics model (MoSVGPE) and its retraining each episode.

    Attributes:
        num_experts: K, number of dynamic modes of the model.
        num_inducing_experts: M_f, inducing points per expert (paper: 50).
        num_inducing_gating: M_h, inducing points of the gating network (paper: 90).
        gating_lengthscale: the gating kernel's lengthscale, fixed during training (paper:
            0.8); a smaller one lets the learned boundary follow sharper corners but
            extends the δ-region less far beyond the data.
        gating_variance: the gating kernel's variance σ²_h in (0, 100] (paper: 1; safe and
            strict: 9), fixed while the gating kernel is. A larger one lets the latent h
            grow further from 0 where data pin it down: the 1 − δ contour reaches further
            beyond the data, and a few transitions of another mode already mark their
            region.
        gating_kernel: ``fixed`` (the paper: ``gating_variance`` and ``gating_lengthscale``
            kept) or ``learned_after_reached`` (fixed while exploring, trained from the
            retraining after the first episode that reached the target on: once the way is
            known, the boundary along it may sharpen to the data's corners and tips).
        max_epochs: cap on training epochs per episode (paper: 20 000, early stopping).
        patience: early-stopping patience in epochs (paper: 50).
        refresh_inducing: before each retraining, move the gating network's inducing
            inputs onto a space-filling subset of all visited states (carrying the
            posterior over); the paper keeps them where D0 put them.
    """

    GROUP: ClassVar[str] = "model"

    num_experts: int = 2
    num_inducing_experts: int = 50
    num_inducing_gating: int = 90
    gating_lengthscale: float = 0.8
    gating_variance: float = 9.0
    gating_kernel: str = "learned_after_reached"
    max_epochs: int = 20000
    patience: int = 50
    refresh_inducing: bool = True

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class PlanSettings:
    """How each episode plans and executes: the constraint, the margins, the MPC.

    Attributes:
        use_mpc: execute the plan with receding-horizon MPC instead of open loop.
        mpc_horizon: ``shrinking`` (plan to the episode end, T − t steps) or ``receding``
            (always T steps ahead) when ``use_mpc``.
        mpc_scheme: how each MPC step solves (``MPCSettings.scheme``): ``ipopt`` (a full
            re-solve: what every preset was measured with) or ``rti`` (one real-time SQP
            iteration with zero-order uncertainty, the library's MPC default; in the loop's
            safety screen it succeeded on fewer tasks, so no preset uses it).
        mode_probability: ``paper`` (Eq. 18b) or ``integrated`` (Eq. 15) constraint.
        mode_margin: a margin r ≥ 0 (state units) around the learned mode boundary
            (``OCPProblem.mode_margin``; needs ``mode_probability="integrated"``): the mode
            probability integrates over N(μ_t, Σ_t + r² I), so a plan keeps about r away
            from where the gating falls steeply. 0 (the paper) plans right on the learned
            1 − δ contour.
        risk: ``per_step`` (paper), ``joint`` (Bonferroni δ/T per step) or ``episode``
            (one summed-risk budget per episode, kept across MPC re-plans; docs/agent.md).
        state_margin: the plan's predicted means keep this distance from the domain edge
            (the environment terminates an episode that leaves the domain).
        state_backoff: and, in addition, this many predicted standard deviations.
        violation_marks: None (off), or a length ℓ > 0 (state units): every plan's mode
            probability is multiplied by its expected clearance from each state where the
            agent attributed a transition to another mode (a Gaussian bump of width ℓ
            round it on the task's ``mode_axes``, :mod:`moderl_ocp.ocp.marks`; none within
            3ℓ of the start), so a spot once seen turbulent stays marked whatever a later
            retraining believes (``safe`` and ``strict``: 0.15).
    """

    GROUP: ClassVar[str] = "plan"

    use_mpc: bool = True
    mpc_horizon: str = "shrinking"
    mpc_scheme: str = "ipopt"
    mode_probability: str = "integrated"
    mode_margin: float = 0.2
    risk: str = "per_step"
    state_margin: float = SCENARIO_STATE_MARGIN
    state_backoff: float = SCENARIO_STATE_BACKOFF
    violation_marks: float | None = 0.15

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class ProbeSettings:
    """What the agent does after the T planned steps, to observe the mode at s_T.

    Attributes:
        terminal_probe: after the T planned steps take ``probe_steps`` more actions and keep
            the transitions, so the mode at the final state s_T is observed like every other
            (with one probe action, the zero action, its next state counts for neither
            return nor violation).
        probe_steps: how many actions the terminal probe takes (``safe``: 4; the paper's
            probe is 1, the zero action; with ``terminal_probe``). For n > 1 every probe action is the hover
            action (the smallest predicted drift under the desired expert): the agent
            dwells at s_T and keeps every transition. The states the dwell passes through
            after s_T count for ``violated``.
        dwell_guard: the dwell takes its next hover action only while the episode's model
            puts the current state at Pr(α = k*) ≥ the episode's level (1 − δ per step);
            a stopped dwell's last state counts for nothing, like the one-step probe's.
            Off in every preset: on the point mass at δ = 0.1 it removed the dwell's
            violations but brought no success (docs/results/safety_suite.md).
    """

    GROUP: ClassVar[str] = "probe"

    terminal_probe: bool = True
    probe_steps: int = 4
    dwell_guard: bool = False

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class ExploitSettings:
    """The exploit phase: when the agent stops exploring, and what it plans with then.

    Attributes:
        exploit_after: ``"success"`` (once it infers a success of its own: target reached
            and no transition it attributes to another mode), ``"reached"`` (once it has
            reached the target at all) or None (never; the paper). From then on it plans
            with β = 0, δ = ``exploit_delta`` and (``episode``) the uncalibrated budget.
        exploit_delta: δ of the exploit phase (None: the schedule's δ_i).
        exploit_when_reachable: every exploring episode first solves the exploit phase's
            problem (β = 0, ``exploit_delta``, the exploit margin); when that plan is
            feasible and its predicted final state is within ``solved_distance`` of the
            target, the episode exploits with it (marked ``exploit``) instead of exploring.
        exploit_margin: the mode margin r of the exploit phase (None: ``mode_margin``); it
            needs ``mode_probability="integrated"`` when > 0.
        exploit_model: ``"latest"`` (the model retrained on all data, every episode) or
            ``"success"`` (once the agent has judged an exploit-phase episode a success of
            its own, every later episode plans, and runs its MPC, with that episode's model
            snapshot, levels and plan as warm start; the model is still retrained and
            saved, but not planned with).
        exploit_starts: ``previous`` (the last plan, and the §5.1 warm start only if that
            solve fails) or ``both`` (every exploit-phase plan is also solved from the §5.1
            warm start and the better one is kept: feasible first, then converged, then the
            lower objective). A repeated success keeps its own plan. The episode's
            ``iterations`` are the kept solve's, its ``solve_time_s`` counts both.
        exploit_patience: with ``exploit_after="reached"``, a run that has reached the
            target but has no success of its own (it judged every arrival to have left the
            desired mode) explores again once this many exploit-phase episodes since the
            last arrival did not reach the target, until it arrives again (None: it
            exploits for good). Held episodes do not count. An exploring episode still
            tries the exploit problem first (``exploit_when_reachable``): a plan predicted
            to reach the target is taken, as an exploit episode.
    """

    GROUP: ClassVar[str] = "exploit"

    exploit_after: str | None = "reached"
    exploit_delta: float | None = 0.1
    exploit_when_reachable: bool = True
    exploit_margin: float | None = None
    exploit_model: str = "success"
    exploit_starts: str = "both"
    exploit_patience: int | None = 3

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class GuardSettings:
    """What the agent does when the task is not solved or the run lost its footing.

    Attributes:
        budget_guard: the agent counts the episodes it inferred (from the model's
            responsibilities, without labels) to have left the desired mode; once one more
            would take that count above ⌊δ0 · episodes⌋, it stops exploring. Every later
            episode repeats a success of its own if it has one (``exploit_model="success"``),
            and otherwise holds at the start with the hover action (no training, no plan),
            marked ``held`` in the metrics.
        footing_guard: an MPC step whose solve failed with a violated constraint executes
            the last feasible plan's next action (the hover when there is none); an episode
            whose retrained model puts the start state below the level holds at the start.
            Such episodes are marked ``lost_footing``; after ``max_lost_episodes`` of them
            the run stops exploring (held episodes, as for the budget guard).
        max_lost_episodes: see ``footing_guard`` (an episode has lost its footing when its
            start was refused or at least half of its MPC steps fell back).
    """

    GROUP: ClassVar[str] = "guard"

    budget_guard: bool = True
    footing_guard: bool = True
    max_lost_episodes: int = 3

    def __post_init__(self) -> None:
        check_group(self)


@dataclass(frozen=True)
class ExperimentalSettings:
    """Levers that were screened and did not pay (docs/results/screens.md names the commits
    that measured them), kept so that old runs resume and the screens can be repeated.
    ``moderl-ocp run --help`` does not list them; every preset leaves them at these values.

    Attributes:
        explore_target: ``"target"`` (the task's; the paper) or ``"frontier"``: exploring
            plans (β > 0) steer to the first state of an optimistic route to the target
            (greedy, every state at Pr(α = k*) ≥ ``frontier_level``) that lies below the
            episode's level 1 − δ; to the target when the whole route is known.
        frontier_level: the optimistic route's level (0.499: unexplored states, at the
            gating prior ½, pass); must lie below 1 − δ0.
        mode_pessimism: κ ≥ 0: every plan's mode probability uses the lower confidence bound
            μ_h − κσ_h of the gating latent; 0 (the paper) trusts the posterior mean. K = 2.
        terminal_delta: if set, the plan's final state must have Pr(α_T = k*) ≥ 1 − this
            (``OCPProblem.terminal_delta``); None: the level of every step.
        gating_kernel_rule: if set, replaces ``model.gating_kernel``: ``learned`` (trained
            from D0 on), ``lengthscales_after_reached`` (after the first arrival, the
            lengthscales only) or ``learned_after_violation`` (after the first episode the
            agent inferred to have left the desired mode). A flat ``gating_kernel=learned``
            (settings of older runs) sets it.
        gating_prior_mean: a constant prior mean c of the gating function h: unexplored
            states are at Pr(α = k*) = Φ(c / √(1 + σ²_h)) (0, the paper: ½). K = 2.
        risk_calibration: the rate η of the closed-loop calibration of the summed-risk
            budget (``episode``) or of the levels' δ (``per_step``/``joint``, capped at ½):
            b_i = δ_i · exp(η Σ_{j<i} (δ_j − v̂_j) / δ_j), v̂_j ∈ {0, 1} the agent's own
            judgement that episode j left the desired mode. 0 keeps b_i = δ_i.
        budget_pacing: while exploring, scale δ by the share of the violation allowance
            ⌊δ0 · episodes⌋ still unspent: δ · (allowed − inferred) / allowed.
    """

    GROUP: ClassVar[str] = "experimental"

    explore_target: str = "target"
    frontier_level: float = 0.499
    mode_pessimism: float = 0.0
    terminal_delta: float | None = None
    gating_kernel_rule: str | None = None
    gating_prior_mean: float = 0.0
    risk_calibration: float = 0.0
    budget_pacing: bool = False

    def __post_init__(self) -> None:
        check_group(self)


#: group name → its dataclass, in the order of settings.json
GROUPS: dict[str, type] = {
    cls.GROUP: cls
    for cls in (
        RunSettings, ScheduleSettings, ModelSettings, PlanSettings, ProbeSettings,
        ExploitSettings, GuardSettings, ExperimentalSettings,
    )
}  # fmt: skip

#: the groups ``--help`` lists (every group but ``experimental``)
PUBLIC_GROUPS: tuple[str, ...] = tuple(g for g in GROUPS if g != "experimental")

#: flat field name → its group (the names are unique across the groups)
FIELD_GROUP: dict[str, str] = {f.name: g for g, cls in GROUPS.items() for f in fields(cls)}


def group_fields(group: str) -> tuple[str, ...]:
    """The field names of ``group``, in their order."""
    return tuple(f.name for f in fields(GROUPS[group]))


def accepted_text(groups: tuple[str, ...] = PUBLIC_GROUPS) -> str:
    """``group: field, field, …`` for each of ``groups``, one ``;``-separated line."""
    return "; ".join(f"{g}: {', '.join(group_fields(g))}" for g in groups)
