"""The toolkit's vocabulary, defined once: every module that checks one of these names
imports it from here (pure Python, so ``moderl-ocp --help`` stays instant)."""

from __future__ import annotations

from typing import Literal, get_args

Strategy = Literal["greedy", "greedy_constrained", "moderl", "myopic", "aleatoric"]
"""The type of a strategy name (``OCPProblem.strategy``); :data:`STRATEGIES` lists it."""

Risk = Literal["per_step", "joint", "episode"]
"""The type of a risk name (``OCPProblem.risk``); :data:`RISKS` lists it."""

ModeProbabilityVariant = Literal["paper", "integrated"]
"""The type of a mode-probability variant; :data:`MODE_PROBABILITY_VARIANTS` lists it."""

STRATEGIES: tuple[str, ...] = get_args(Strategy)
"""Planning strategies, in the order of the paper's experiments."""

RISKS: tuple[str, ...] = get_args(Risk)
"""What δ bounds: each step (paper), each step at δ/T (Bonferroni), or the episode's
summed risk Σ_t (1 − p_t) ≤ δ with the allocation over the steps left to the optimiser."""

ENTROPY_KINDS: tuple[str, ...] = ("joint", "myopic", "aleatoric")
"""The exploration terms: joint gating entropy, mean marginal entropy, mode-indicator entropy."""

MODE_PROBABILITY_VARIANTS: tuple[str, ...] = get_args(ModeProbabilityVariant)
"""Pr(α = k*): gating GP at the state mean (Eq. 18b) or integrated over the state (Eq. 15)."""

HORIZON_MODES: tuple[str, ...] = ("receding", "shrinking")
"""MPC horizons: always T steps ahead, or to the episode's end."""

MPC_SCHEMES: tuple[str, ...] = ("rti", "ipopt")
"""How an MPC step solves: one real-time SQP iteration with zero-order uncertainty, or a
full IPOPT re-solve."""

EXPLOIT_AFTER: tuple[str, ...] = ("success", "reached")
"""When a ModeRL run stops exploring: after a success it infers itself, or after any arrival."""

GATING_KERNELS: tuple[str, ...] = ("fixed", "learned_after_reached")
"""The gating kernel's hyperparameters in a ModeRL run: fixed (the paper), or learned from
the first retraining after any arrival at the target."""

EXPERIMENTAL_GATING_KERNELS: tuple[str, ...] = (
    "learned",
    "lengthscales_after_reached",
    "learned_after_violation",
)
"""Screened gating-kernel rules that did not pay (``experimental.gating_kernel_rule``):
learned from the start, after an arrival its lengthscales only (the variance kept), or
learned from the first retraining after an episode the agent judged to have left the
desired mode."""

EXPLORE_TARGETS: tuple[str, ...] = ("target", "frontier")
"""What an exploring plan (β > 0) steers to: the task's target, or the frontier point of an
optimistic route to it (the first of its states outside the 1 − δ region)."""

EXPLOIT_STARTS: tuple[str, ...] = ("previous", "both")
"""Where an exploit-phase plan starts: the last plan, or both it and the §5.1 warm start."""

EXPLOIT_MODELS: tuple[str, ...] = ("latest", "success")
"""What the exploit phase plans with: the latest retrained model, or the model (and plan)
of the first episode the agent judged a success."""
