"""Schedules for the exploration weight β and the constraint level δ (paper App. C)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ExponentialSchedule:
    """value(i) = initial · rate^(i / steps), optionally clipped from below.

    The paper decays β with rate 0.96 every 10 episodes (TensorFlow's
    ``ExponentialDecay`` without staircase); a δ schedule tightens the constraint the
    same way.

    Attributes:
        initial: value at episode 0.
        rate: multiplicative decay per ``steps`` episodes (1.0 = constant).
        steps: number of episodes over which the value is multiplied by ``rate`` (> 0).
        staircase: decay in whole steps (floor(i / steps)) instead of continuously.
        minimum: lower bound on the value (e.g. keep δ away from 0).
    """

    initial: float
    rate: float = 1.0
    steps: int = 10
    staircase: bool = False
    minimum: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"ExponentialSchedule.rate must be > 0; got {self.rate}")
        if not self.steps > 0:
            raise ValueError(f"ExponentialSchedule.steps must be > 0; got {self.steps}")

    def __call__(self, episode: int) -> float:
        """The value at episode ``episode`` (≥ 0)."""
        if episode < 0:
            raise ValueError(f"episode must be >= 0; got {episode}")
        exponent = episode // self.steps if self.staircase else episode / self.steps
        return max(self.minimum, float(self.initial * self.rate**exponent))

    def to_dict(self) -> dict:
        return {
            "initial": self.initial,
            "rate": self.rate,
            "steps": self.steps,
            "staircase": self.staircase,
            "minimum": self.minimum,
        }
