"""What a run's checkpoint holds besides the data and the model (``state.json``), and the
bookkeeping of the agent's own successes."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class RunState:
    """What a checkpoint holds besides the data and the model."""

    completed_episodes: int
    metrics: list[dict]
    last_actions: list | None
    env_rng: dict
    consecutive_solved: int
    desired_mode: int
    risk_log_offset: float = 0.0
    agent_succeeded: bool = False
    first_success: int | None = None
    agent_success_episode: int | None = None  # the exploit_model="success" repeats this one
    agent_success_actions: list | None = None  # that episode's planned actions
    marks: list = field(default_factory=list)  # plan.violation_marks: the marked states

    def to_dict(self) -> dict:
        return asdict(self)


def note_agent_success(state: RunState, metrics: dict, actions, inferred: bool) -> None:
    """A success the agent can tell itself (reached, no transition attributed to another
    mode) sets ``agent_succeeded``; the first one of the exploit phase becomes the episode
    that ``exploit_model="success"`` repeats (an exploring one is not: its entropy term makes
    the problem multi-modal, and a repeat can end in another optimum, far from the target).
    An exploit episode after it that the agent infers to have left the desired mode drops
    it: a success that fails when repeated is not repeated again (nor does it exempt the
    run from the violation budget's hold)."""
    chosen = state.agent_success_episode
    repeat = chosen is not None and metrics["episode"] > chosen and metrics["exploit"]
    if repeat and inferred and not metrics.get("held"):
        state.agent_success_episode, state.agent_success_actions = None, None
    if not metrics["reached_target"] or inferred:
        return
    state.agent_succeeded = True
    if metrics["exploit"] and state.agent_success_episode is None:
        state.agent_success_episode = int(metrics["episode"])
        state.agent_success_actions = np.asarray(actions).tolist()
