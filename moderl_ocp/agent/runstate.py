"""What a run's checkpoint holds besides the data and the model (``state.json``), and the
bookkeeping of the agent's own successes and of its violation marks."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np

log = logging.getLogger(__name__)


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


def planning_marks(state: RunState, length: float | None) -> np.ndarray | None:
    """The (N, Ds) marks an episode plans with under ``plan.violation_marks`` = ``length``;
    None when the marks are off (a run resumed with them off plans with none)."""
    return None if length is None else np.asarray(state.marks, dtype=np.float64)


def remember_marks(
    state: RunState, states: np.ndarray, start, length: float | None,
    axes: tuple[int, ...] | None = None,
) -> None:  # fmt: skip
    """``plan.violation_marks``: keep the states the agent attributed to another mode as
    marks (:func:`~moderl_ocp.ocp.marks.merge_marks`) for every later plan, except those
    within :data:`~moderl_ocp.ocp.marks.START_CLEARANCE` ℓ of the start (D0 was collected
    there, in the desired mode: such an attribution is the model's error, and a mark there
    would hold every later episode). Distances are on the task's ``mode_axes`` (None: all
    coordinates)."""
    if length is None or len(states) == 0:
        return
    from moderl_ocp.ocp.marks import START_CLEARANCE, mark_axes, merge_marks

    idx = mark_axes(axes, states.shape[1])
    s0 = np.asarray(start, dtype=np.float64).reshape(1, -1)
    keep = np.linalg.norm((states - s0)[:, idx], axis=1) > START_CLEARANCE * length
    if not np.all(keep):
        log.warning("not marking %d attributed state(s) within %.2f of the start",
                    int(np.sum(~keep)), START_CLEARANCE * length)  # fmt: skip
    old = np.asarray(state.marks, dtype=np.float64).reshape(-1, states.shape[1])
    state.marks = merge_marks(old, states[keep], length, axes).tolist()
