"""The task: what the user wants from the system (horizon, start, target, weights, bounds).

A :class:`Task` knows nothing about the world's modes or noise (that is the environment's
business, :mod:`moderl_ocp.envs.world`); it is everything the agent needs to pose its
trajectory problems, at any state and action dimension.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

import numpy as np

from moderl_ocp.checks import as_value_error, finite_vector, state_indices, symmetric_psd

Vec = tuple[float, ...]


def vector(owner: str, name: str, value: object, size: int | None = None) -> Vec:
    """A finite, non-empty float vector (of ``size`` entries); ValueError naming
    ``owner.name`` otherwise."""
    arr = as_value_error(finite_vector, f"{owner}.{name}", value, size, nonempty=True)
    return tuple(float(v) for v in arr)


def weight_matrix(owner: str, name: str, value: object, size: int) -> tuple[Vec, ...]:
    """A symmetric PSD (size, size) matrix given in full or as its diagonal."""
    arr = as_value_error(symmetric_psd, f"{owner}.{name}", value, size, tol=1e-8, diagonal_ok=True)
    return tuple(tuple(float(v) for v in row) for row in arr)


def _identity(n: int, scale: float = 1.0) -> tuple[Vec, ...]:
    return tuple(tuple(scale if i == j else 0.0 for j in range(n)) for i in range(n))


class ArrayViews:
    """The dimensions and weight matrices of anything with ``start``, ``action_low`` and
    Q/R/H fields (a :class:`Task`, a ``Scenario``, an ``OCPProblem``)."""

    start: tuple[float, ...]
    action_low: tuple[float, ...]
    Q: tuple
    R: tuple
    H: tuple

    @property
    def state_dim(self) -> int:
        """Ds."""
        return len(self.start)

    @property
    def action_dim(self) -> int:
        """Du."""
        return len(self.action_low)

    @property
    def Q_matrix(self) -> np.ndarray:
        """(Ds, Ds) state weight."""
        return np.array(self.Q)

    @property
    def R_matrix(self) -> np.ndarray:
        """(Du, Du) control weight."""
        return np.array(self.R)

    @property
    def H_matrix(self) -> np.ndarray:
        """(Ds, Ds) terminal weight."""
        return np.array(self.H)


class TaskViews(ArrayViews):
    """What a task's fields give (shared by :class:`Task` and ``Scenario``): on top of the
    arrays, the domain and S0 tests and the paper's rewards (Eq. 33)."""

    target: tuple[float, ...]
    domain_low: tuple[float, ...]
    domain_high: tuple[float, ...]
    initial_width: float

    # ------------------------------------------------------------- geometry
    def in_domain(self, state: np.ndarray) -> bool:
        """True when the (Ds,) state lies inside the closed domain box."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        return bool(np.all(s >= self.domain_low) and np.all(s <= self.domain_high))

    def in_initial_region(self, states: np.ndarray) -> np.ndarray:
        """(N,) membership of the open initial region S0 = s0 ± initial_width."""
        pts = np.atleast_2d(np.asarray(states, dtype=np.float64))
        return np.all(np.abs(pts - np.array(self.start)) < self.initial_width, axis=1)

    def reward(self, state: np.ndarray, action: np.ndarray) -> float:
        """Stage reward −(s − s_f)ᵀQ(s − s_f) − aᵀRa (paper Eq. 33)."""
        e = np.asarray(state, dtype=np.float64) - np.array(self.target)
        a = np.asarray(action, dtype=np.float64)
        return float(-(e @ self.Q_matrix @ e) - a @ self.R_matrix @ a)

    def terminal_reward(self, state: np.ndarray) -> float:
        """Terminal reward −(s_T − s_f)ᵀH(s_T − s_f)."""
        e = np.asarray(state, dtype=np.float64) - np.array(self.target)
        return float(-(e @ self.H_matrix @ e))


@dataclass(frozen=True)
class Task(TaskViews):
    """A mode-constrained reaching task, as plain data (any state/action dimension).

    Attributes:
        name: short identifier (run directories, figure titles).
        horizon: episode length T (≥ 1).
        start: (Ds,) start state s0 (the env's ``reset`` must return it).
        target: (Ds,) target state s_f.
        action_low: (Du,) lower action bounds.
        action_high: (Du,) upper action bounds (≥ action_low).
        domain_low: (Ds,) lower corner of the state domain (the plan keeps inside it).
        domain_high: (Ds,) upper corner (> domain_low).
        Q: (Ds, Ds) state cost weight, or its diagonal (default identity).
        R: (Du, Du) control cost weight, or its diagonal; positive definite (default I).
        H: (Ds, Ds) terminal cost weight, or its diagonal (default 100·I).
        initial_width: half-width of the initial region S0 = s0 ± width (D0 lives there).
        desired_mode: the mode k* the agent must stay in (0 by convention).
        state_names: (Ds,) names of the state coordinates (default s0, s1, ...).
        plot_axes: the two state indices that figures project on (default (0, 1)).
        mode_axes: the state indices the modes depend on, when the user knows them (e.g. a
            point mass's position, not its velocity), or None (default: all of them). The
            agent's violation marks measure distance on these coordinates only, and its
            dwell at s_T holds them (a point mass brakes). Opt-in: the shipped and
            generated tasks leave it None (on point masses it cut violations but not the
            failures; docs/results/safety_suite.md).
    """

    name: str
    horizon: int
    start: Vec
    target: Vec
    action_low: Vec
    action_high: Vec
    domain_low: Vec
    domain_high: Vec
    Q: tuple[Vec, ...] | None = None
    R: tuple[Vec, ...] | None = None
    H: tuple[Vec, ...] | None = None
    initial_width: float = 1.0
    desired_mode: int = 0
    state_names: tuple[str, ...] | None = None
    plot_axes: tuple[int, int] = (0, 1)
    mode_axes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        check_task_fields(self, "Task")

    # ---------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        """A JSON-serialisable description (the ``task`` table of a scenario file)."""
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = [list(r) if isinstance(r, tuple) else r for r in v]
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Task:
        """Inverse of :meth:`to_dict`; unknown keys are refused by name."""
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict):
            raise ValueError(f"task must be a table/object; got {data!r}")
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"task has unknown fields {unknown}; accepted: {sorted(known)}")
        required = {f.name for f in fields(cls) if f.default is MISSING}
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"task is missing the required fields {missing}")
        return cls(**data)


def check_task_fields(obj, owner: str, names_and_axes: bool = True) -> None:
    """Validate and normalise the task fields of ``obj`` (a Task or a Scenario) in place;
    ValueErrors name ``owner.field``, the value and what is accepted. ``names_and_axes``:
    ``obj`` has the ``state_names`` and ``plot_axes`` fields too."""
    set_ = object.__setattr__
    if not isinstance(obj.name, str) or not obj.name:
        raise ValueError(f"{owner}.name must be a non-empty string; got {obj.name!r}")
    h = obj.horizon
    if isinstance(h, bool) or not isinstance(h, int | float | np.integer) or int(h) != h or h < 1:
        raise ValueError(f"{owner}.horizon must be an integer >= 1; got {h!r}")
    set_(obj, "horizon", int(h))
    start = vector(owner, "start", obj.start)
    n = len(start)
    set_(obj, "start", start)
    for name in ("target", "domain_low", "domain_high"):
        set_(obj, name, vector(owner, name, getattr(obj, name), n))
    action_low = vector(owner, "action_low", obj.action_low)
    set_(obj, "action_low", action_low)
    set_(obj, "action_high", vector(owner, "action_high", obj.action_high, len(action_low)))
    dl, dh = np.array(obj.domain_low), np.array(obj.domain_high)
    if np.any(dl >= dh):
        raise ValueError(
            f"{owner}.domain_low {obj.domain_low} must be < domain_high {obj.domain_high}"
        )
    if np.any(np.array(obj.action_low) > np.array(obj.action_high)):
        raise ValueError(
            f"{owner}.action_low {obj.action_low} must be <= action_high {obj.action_high}"
        )
    _check_weights(obj, owner, n, len(action_low))
    w = obj.initial_width
    if isinstance(w, bool) or not isinstance(w, int | float) or not (np.isfinite(w) and w > 0):
        raise ValueError(f"{owner}.initial_width must be a positive number; got {w!r}")
    k = obj.desired_mode
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
        raise ValueError(f"{owner}.desired_mode must be an integer >= 0; got {k!r}")
    set_(obj, "desired_mode", int(k))
    if not obj.in_domain(np.array(start)):
        raise ValueError(
            f"{owner}.start {start} lies outside the domain [{obj.domain_low}, {obj.domain_high}]"
        )
    if names_and_axes:
        _check_names_and_axes(obj, owner, n)


def _check_weights(obj, owner: str, n: int, m: int) -> None:
    """Q, R, H as symmetric PSD matrices of their sizes (identity, identity, 100·I when
    None); R positive definite."""
    defaults = {"Q": _identity(n), "R": _identity(m), "H": _identity(n, 100.0)}
    for name, size in (("Q", n), ("R", m), ("H", n)):
        value = getattr(obj, name)
        value = defaults[name] if value is None else value
        object.__setattr__(obj, name, weight_matrix(owner, name, value, size))
    if np.linalg.eigvalsh(np.array(obj.R)).min() <= 0:
        raise ValueError(f"{owner}.R must be positive definite; got {obj.R}")


def _check_names_and_axes(obj, owner: str, n: int) -> None:
    """``state_names``: n distinct non-empty strings (s0, s1, … when None); ``plot_axes``:
    two distinct state indices."""
    names = obj.state_names
    if names is None:
        names = tuple(f"s{i}" for i in range(n))
    if (
        isinstance(names, str)
        or not all(isinstance(s, str) and s for s in names)
        or len(names) != n
        or len(set(names)) != n
    ):
        raise ValueError(
            f"{owner}.state_names must be {n} distinct non-empty strings; got {names!r}"
        )
    object.__setattr__(obj, "state_names", tuple(names))
    axes = obj.plot_axes
    try:
        axes = tuple(int(a) for a in axes)
        ok = len(axes) == 2 and axes[0] != axes[1] and all(0 <= a < n for a in axes)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(
            f"{owner}.plot_axes must be two distinct state indices in 0..{n - 1}; "
            f"got {obj.plot_axes!r}"
        )
    object.__setattr__(obj, "plot_axes", axes)
    mode_axes = state_indices(f"{owner}.mode_axes", obj.mode_axes, n)
    object.__setattr__(obj, "mode_axes", None if mode_axes is None else tuple(sorted(mode_axes)))


def task_field_names() -> tuple[str, ...]:
    """The names of the task's fields, in order."""
    return tuple(f.name for f in fields(Task))
