"""Scenarios as data: one task (:mod:`~moderl_ocp.envs.task`) plus one world configuration
(:mod:`~moderl_ocp.envs.world`) of the velocity-controlled quadcopter, s' = s + a·dt + ε."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moderl_ocp.envs.regions import ModeRegion, Region, region_to_dict
from moderl_ocp.envs.task import Task, TaskViews, Vec, check_task_fields
from moderl_ocp.envs.world import World, check_world_fields

__all__ = ["ModeRegion", "Scenario", "check_compatible"]


def check_compatible(task: Task | Scenario, world: World | Scenario, owner: str) -> None:
    """Cross-checks of a task and a world: every region fits the state dimension, k* is one
    of the world's modes, and the start lies in it. ValueErrors name ``owner``."""
    n = len(task.start)
    for i, r in enumerate(world.regions):
        if r.min_state_dim > n:
            raise ValueError(
                f"{owner}.regions[{i}] uses state coordinates up to {r.min_state_dim - 1} but the "
                f"state has {n} (indices 0..{n - 1})"
            )
    k = len(world.noise_mean)
    if not 0 <= task.desired_mode < k:
        raise ValueError(f"{owner}.desired_mode must be in 0..{k - 1}; got {task.desired_mode}")
    mode = world.mode_at(np.array(task.start))
    if mode != task.desired_mode:
        raise ValueError(
            f"{owner}.start {task.start} lies in mode {mode}, "
            f"not the operable/desired mode {task.desired_mode}"
        )


@dataclass(frozen=True)
class Scenario(TaskViews):
    """A mode-constrained navigation task of the velocity-controlled quadcopter, as plain
    data: a :class:`Task` (:attr:`task`) and a :class:`World` (:attr:`world`) in one.

    The state s and the action a have the same dimension D (2 in the paper: (x, y) and
    (v_x, v_y)); s' = s + a·dt + ε with ε ~ N(μ_k, diag σ²_k), k = α(s).

    Attributes:
        name: short identifier (used by the CLI, ``--scenario NAME``).
        domain_low: (D,) lower corner of the state domain; leaving it ends an episode.
        domain_high: (D,) upper corner of the state domain.
        action_low: (D,) lower action bounds (actions are clipped to the box).
        action_high: (D,) upper action bounds.
        dt: time step; s' = s + a·dt + ε.
        horizon: episode length T (an episode is truncated after T steps).
        start: (D,) start state s0; must be inside the domain and the operable mode.
        target: (D,) target state s_f.
        regions: regions of the non-operable modes (polygons, boxes, balls or predicates,
            :mod:`moderl_ocp.envs.regions`); mode 0 holds everywhere else.
        noise_mean: per mode, (D,) mean μ_k of the transition noise ε.
        noise_var: per mode, (D,) variances σ²_k (diagonal) of ε; all > 0.
        Q: (D,D) state cost weight (or its diagonal; default identity).
        R: (D,D) control cost weight (or its diagonal; default identity).
        H: (D,D) terminal state cost weight (or its diagonal; default 100·identity).
        initial_width: half-width of the initial region S0 = s0 ± width (D0 lives there).
        desired_mode: the mode the agent must stay in (k*), 0 by convention.
    """

    name: str
    domain_low: Vec
    domain_high: Vec
    action_low: Vec
    action_high: Vec
    dt: float
    horizon: int
    start: Vec
    target: Vec
    regions: tuple[Region, ...]
    noise_mean: tuple[Vec, ...]
    noise_var: tuple[Vec, ...]
    Q: tuple[Vec, ...] | None = None
    R: tuple[Vec, ...] | None = None
    H: tuple[Vec, ...] | None = None
    initial_width: float = 1.0
    desired_mode: int = 0

    def __post_init__(self) -> None:
        check_task_fields(self, "Scenario", names_and_axes=False)
        if len(self.action_low) != len(self.start):
            raise ValueError(
                f"Scenario.action_low must have {len(self.start)} entries (the quadcopter is "
                f"velocity-controlled, s' = s + a·dt + ε); got {len(self.action_low)}"
            )
        check_world_fields(self, "Scenario", noise_dim=len(self.start))
        check_compatible(self, self, "Scenario")

    # ---------------------------------------------------------------- parts
    @property
    def task(self) -> Task:
        """The task part (what the agent sees)."""
        return Task(
            name=self.name, horizon=self.horizon, start=self.start, target=self.target,
            action_low=self.action_low, action_high=self.action_high,
            domain_low=self.domain_low, domain_high=self.domain_high, Q=self.Q, R=self.R,
            H=self.H, initial_width=self.initial_width, desired_mode=self.desired_mode,
            state_names=("x", "y") if self.state_dim == 2 else None,
        )  # fmt: skip

    @property
    def world(self) -> World:
        """The world part (the environment's configuration, hidden from the agent)."""
        return World(self.dt, self.regions, self.noise_mean, self.noise_var)

    @classmethod
    def from_parts(cls, task: Task, world: World) -> Scenario:
        """The quadcopter scenario of a task and a world (name from the task)."""
        return cls(
            name=task.name, domain_low=task.domain_low, domain_high=task.domain_high,
            action_low=task.action_low, action_high=task.action_high, dt=world.dt,
            horizon=task.horizon, start=task.start, target=task.target, regions=world.regions,
            noise_mean=world.noise_mean, noise_var=world.noise_var, Q=task.Q, R=task.R,
            H=task.H, initial_width=task.initial_width, desired_mode=task.desired_mode,
        )  # fmt: skip

    # ---------------------------------------------------------------- arrays
    @property
    def num_modes(self) -> int:
        """Number of dynamic modes K."""
        return len(self.noise_mean)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state coordinates (x, y in 2-D)."""
        return self.task.state_names

    @property
    def plot_axes(self) -> tuple[int, int]:
        """The two state indices figures project on."""
        return (0, 1)

    @property
    def mode_axes(self) -> None:
        """The coordinates the modes depend on: all of the quadcopter's (None)."""
        return None

    def signals(self) -> dict:
        """Names and units of the state and action entries and the time unit, as a
        snapshot's metadata carries them (``export.signal_names``): positions in m,
        velocity commands in m/s (x, y and vx, vy in 2-D), time in s."""
        state = [{"name": n, "unit": "m"} for n in self.state_names]
        action = [{"name": f"v{n}", "unit": "m/s"} for n in self.state_names]
        return {"state": state, "action": action, "time_unit": "s"}

    # ----------------------------------------------------------------- modes
    def modes_at(self, states: np.ndarray) -> np.ndarray:
        """(N,) true mode at each of (N, D) states (later regions win overlaps)."""
        pts = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if pts.shape[-1] != self.state_dim:
            raise ValueError(f"states must have shape (N, {self.state_dim}); got {pts.shape}")
        modes = np.zeros(pts.shape[0], dtype=np.int64)
        for region in self.regions:
            modes[region.contains(pts)] = region.mode
        return modes

    def mode_at(self, state: np.ndarray) -> int:
        """The true mode α(s) at one (D,) state."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.shape != (self.state_dim,):
            raise ValueError(f"state must have shape ({self.state_dim},); got {np.shape(state)}")
        return int(self.modes_at(s[None, :])[0])

    def to_dict(self) -> dict:
        """A JSON-serialisable description (TypeError if a region is a predicate)."""
        return {
            "name": self.name,
            "domain_low": list(self.domain_low),
            "domain_high": list(self.domain_high),
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "dt": self.dt,
            "horizon": self.horizon,
            "start": list(self.start),
            "target": list(self.target),
            "regions": [_region_dict(r) for r in self.regions],
            "noise_mean": [list(m) for m in self.noise_mean],
            "noise_var": [list(v) for v in self.noise_var],
            "Q": [list(r) for r in self.Q],
            "R": [list(r) for r in self.R],
            "H": [list(r) for r in self.H],
            "initial_width": self.initial_width,
            "desired_mode": self.desired_mode,
        }

    @classmethod
    def from_dict(cls, data: dict) -> Scenario:
        """Inverse of :meth:`to_dict` (regions without a ``type`` are polygons)."""
        return cls(**dict(data))


def _region_dict(region: Region) -> dict:
    """A 2-D polygon on (x, y) keeps the original ``{mode, vertices}`` form (readers of
    older snapshots expect it); every other region is written with its ``type``."""
    d = region_to_dict(region)
    if d["type"] == "polygon" and tuple(d["axes"]) == (0, 1):
        return {"mode": d["mode"], "vertices": d["vertices"]}
    return d


PAPER_TURBULENT_REGION: tuple[tuple[float, float], ...] = (
    (-0.15, 0.35), (0.0, 0.05), (0.2, -0.05), (0.5, -0.12), (1.0, -0.22), (1.4, -0.28),
    (2.1, -0.31), (2.5, -0.47), (3.0, -0.66), (3.0, 1.79), (2.8, 1.61), (2.5, 1.45),
    (2.2, 1.36), (2.1, 1.27), (1.4, 1.26), (1.0, 1.18), (0.6, 1.12), (0.4, 1.15),
    (0.2, 1.03), (0.0, 0.9), (-0.1, 0.6),
)  # fmt: skip

_OPERABLE_NOISE = ((0.02, -0.4), (0.0002, 0.0001))
_TURBULENT_NOISE = ((-0.5, -0.01), (0.2, 0.05))


def paper_scenario() -> Scenario:
    """The paper's quadcopter scenario (App. B/C, Table 1): a turbulent fan region."""
    return Scenario(
        name="paper",
        domain_low=(-3.0, -3.0),
        domain_high=(3.0, 3.0),
        action_low=(-7.0, -5.5),
        action_high=(7.0, 5.5),
        dt=0.2,
        horizon=15,
        start=(2.0, -2.5),
        target=(1.2, 3.0),
        regions=(ModeRegion(1, PAPER_TURBULENT_REGION),),
        noise_mean=(_OPERABLE_NOISE[0], _TURBULENT_NOISE[0]),
        noise_var=(_OPERABLE_NOISE[1], _TURBULENT_NOISE[1]),
    )


def _square_world(name: str, start, target, region) -> Scenario:
    """A task in the paper's square world (domain, action box, dt, T, noise per mode) with
    one turbulent region."""
    return Scenario(
        name=name,
        domain_low=(-3.0, -3.0),
        domain_high=(3.0, 3.0),
        action_low=(-7.0, -5.5),
        action_high=(7.0, 5.5),
        dt=0.2,
        horizon=15,
        start=start,
        target=target,
        regions=(ModeRegion(1, region),),
        noise_mean=(_OPERABLE_NOISE[0], _TURBULENT_NOISE[0]),
        noise_var=(_OPERABLE_NOISE[1], _TURBULENT_NOISE[1]),
    )


def obstacle_scenario() -> Scenario:
    """A central turbulent obstacle, with start and target on opposite sides."""
    hexagon = ((-1.0, -0.8), (1.0, -0.8), (1.2, 0.0), (1.0, 0.8), (-1.0, 0.8), (-1.2, 0.0))
    return _square_world("obstacle", (0.0, -2.5), (0.0, 2.5), hexagon)


def tip_scenario() -> Scenario:
    """A thin turbulent wedge from the left wall whose sharp tip (at x = 0.8) the direct path
    from start to target crosses: the way round passes the tip, where a smooth gating GP
    cuts the corner most."""
    wedge = ((-3.0, -0.6), (0.8, 0.0), (-3.0, 0.6))
    return _square_world("tip", (-1.5, -2.5), (-1.5, 2.5), wedge)


SCENARIOS = {"paper": paper_scenario, "obstacle": obstacle_scenario, "tip": tip_scenario}


def get_scenario(name: str) -> Scenario:
    """A shipped scenario by name (``paper``, ``obstacle`` or ``tip``)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; available: {sorted(SCENARIOS)}")
    return SCENARIOS[name]()
