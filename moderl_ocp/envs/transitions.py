"""The ``Transitions`` data set: (s, a, s') triples plus hidden modes for evaluation."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def _as_2d(name: str, value: np.ndarray, width: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, D); got shape {arr.shape}")
    if width is not None and arr.shape[1] != width:
        raise ValueError(f"{name} must have {width} columns; got shape {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Transitions:
    """A data set of state transitions.

    Attributes:
        states: (N, Ds) states s_t.
        actions: (N, Du) actions a_t.
        next_states: (N, Ds) successor states s_{t+1}.
        modes: (N,) true mode at s_t, *for evaluation only* (never a training
            label); ``None`` when unknown. Use -1 for unknown entries.
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    modes: np.ndarray | None = None

    def __post_init__(self) -> None:
        states = _as_2d("states", self.states)
        actions = _as_2d("actions", self.actions)
        next_states = _as_2d("next_states", self.next_states, width=states.shape[1])
        n = states.shape[0]
        if actions.shape[0] != n or next_states.shape[0] != n:
            raise ValueError(
                "states, actions and next_states must have the same number of rows; got "
                f"{states.shape[0]}, {actions.shape[0]}, {next_states.shape[0]}"
            )
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "next_states", next_states)
        if self.modes is not None:
            modes = np.asarray(self.modes)
            if modes.shape != (n,):
                raise ValueError(f"modes must have shape ({n},); got {modes.shape}")
            object.__setattr__(self, "modes", modes.astype(np.int64))

    # ------------------------------------------------------------------ views
    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def state_dim(self) -> int:
        """Ds, the state dimension."""
        return int(self.states.shape[1])

    @property
    def action_dim(self) -> int:
        """Du, the action dimension."""
        return int(self.actions.shape[1])

    @property
    def inputs(self) -> np.ndarray:
        """(N, Ds + Du) state-action inputs ŝ = (s, a)."""
        return np.concatenate([self.states, self.actions], axis=1)

    @property
    def deltas(self) -> np.ndarray:
        """(N, Ds) state differences Δs = s' − s (the model's targets)."""
        return self.next_states - self.states

    def is_finite(self) -> bool:
        """True when no entry is NaN or inf."""
        return bool(
            np.isfinite(self.states).all()
            and np.isfinite(self.actions).all()
            and np.isfinite(self.next_states).all()
        )

    # ----------------------------------------------------------- combination
    @classmethod
    def empty(cls, state_dim: int, action_dim: int) -> Transitions:
        """An empty data set with the given dimensions."""
        return cls(
            np.zeros((0, state_dim)),
            np.zeros((0, action_dim)),
            np.zeros((0, state_dim)),
            np.zeros((0,), dtype=np.int64),
        )

    def concatenate(self, other: Transitions) -> Transitions:
        """A new data set with ``other``'s rows appended after this one's."""
        if other.state_dim != self.state_dim or other.action_dim != self.action_dim:
            raise ValueError(
                "cannot concatenate data sets of different dimensions: "
                f"(Ds={self.state_dim}, Du={self.action_dim}) and "
                f"(Ds={other.state_dim}, Du={other.action_dim})"
            )
        if self.modes is None or other.modes is None:
            modes = None
        else:
            modes = np.concatenate([self.modes, other.modes])
        return Transitions(
            np.concatenate([self.states, other.states]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.next_states, other.next_states]),
            modes,
        )

    def __add__(self, other: Transitions) -> Transitions:
        return self.concatenate(other)

    def subset(self, index: np.ndarray) -> Transitions:
        """Rows selected by an integer or boolean index."""
        return Transitions(
            self.states[index],
            self.actions[index],
            self.next_states[index],
            None if self.modes is None else self.modes[index],
        )

    # ------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path`` (``.npz``) atomically (temporary file, then rename)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        arrays = {
            "states": self.states,
            "actions": self.actions,
            "next_states": self.next_states,
        }
        if self.modes is not None:
            arrays["modes"] = self.modes
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Transitions:
        """Read a data set written by :meth:`save`."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no transitions file at {path}")
        with np.load(path) as data:
            missing = {"states", "actions", "next_states"} - set(data.files)
            if missing:
                raise ValueError(f"{path} is not a Transitions file: missing {sorted(missing)}")
            return cls(
                data["states"],
                data["actions"],
                data["next_states"],
                data["modes"] if "modes" in data.files else None,
            )
