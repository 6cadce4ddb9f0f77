"""Scenarios as data: domain, bounds, start/target, mode regions, noise per mode, weights."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from moderl_ocp.envs.geometry import is_simple_polygon, points_in_polygon, polygon_area

Vec = tuple[float, ...]


@dataclass(frozen=True)
class ModeRegion:
    """A polygonal region of the state space governed by one dynamic mode.

    Attributes:
        mode: index of the mode that governs states inside the polygon (≥ 1; mode
            0 is the operable mode everywhere outside every region).
        vertices: polygon vertices ((x, y), ...) in order; at least 3, non-degenerate
            and not self-intersecting.
    """

    mode: int
    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        verts = tuple((float(x), float(y)) for x, y in self.vertices)
        object.__setattr__(self, "vertices", verts)
        if self.mode < 1:
            raise ValueError(f"ModeRegion.mode must be >= 1 (0 is the background); got {self.mode}")
        if len(verts) < 3:
            raise ValueError(f"ModeRegion.vertices needs at least 3 vertices; got {len(verts)}")
        arr = np.asarray(verts)
        if abs(polygon_area(arr)) < 1e-12:
            raise ValueError(f"ModeRegion.vertices is degenerate (zero area): {verts}")
        if not is_simple_polygon(arr):
            raise ValueError(f"ModeRegion.vertices is self-intersecting: {verts}")

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) boolean membership of (N, 2) points."""
        return points_in_polygon(points, np.asarray(self.vertices))


def _vec(name: str, value, size: int | None = None) -> Vec:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if size is not None and arr.size != size:
        raise ValueError(f"Scenario.{name} must have {size} entries; got {arr.size}: {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"Scenario.{name} must be finite; got {value!r}")
    return tuple(float(v) for v in arr)


def _mat(name: str, value, size: int) -> tuple[Vec, ...]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(
            f"Scenario.{name} must be ({size},{size}) or a diagonal of {size}; got {arr.shape}"
        )
    if not np.allclose(arr, arr.T):
        raise ValueError(f"Scenario.{name} must be symmetric; got {arr.tolist()}")
    if np.linalg.eigvalsh(arr).min() < -1e-12:
        raise ValueError(f"Scenario.{name} must be positive semi-definite; got {arr.tolist()}")
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True)
class Scenario:
    """A mode-constrained navigation task, as plain data.

    Attributes:
        name: short identifier (used by the CLI, ``--scenario NAME``).
        domain_low: (2,) lower corner of the state domain; leaving it ends an episode.
        domain_high: (2,) upper corner of the state domain.
        action_low: (2,) lower action bounds (actions are clipped to the box).
        action_high: (2,) upper action bounds.
        dt: time step; s' = s + a·dt + ε.
        horizon: episode length T (an episode is truncated after T steps).
        start: (2,) start state s0; must be inside the domain and the operable mode.
        target: (2,) target state s_f.
        regions: polygons of the non-operable modes; mode 0 holds everywhere else.
        noise_mean: per mode, (2,) mean μ_k of the transition noise ε.
        noise_var: per mode, (2,) variances σ²_k (diagonal) of ε; all > 0.
        Q: (2,2) state cost weight (or its diagonal).
        R: (2,2) control cost weight (or its diagonal).
        H: (2,2) terminal state cost weight (or its diagonal).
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
    regions: tuple[ModeRegion, ...]
    noise_mean: tuple[Vec, ...]
    noise_var: tuple[Vec, ...]
    Q: tuple[Vec, ...] = field(default=((1.0, 0.0), (0.0, 1.0)))
    R: tuple[Vec, ...] = field(default=((1.0, 0.0), (0.0, 1.0)))
    H: tuple[Vec, ...] = field(default=((100.0, 0.0), (0.0, 100.0)))
    initial_width: float = 1.0
    desired_mode: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("domain_low", "domain_high", "action_low", "action_high", "start", "target"):
            set_(self, name, _vec(name, getattr(self, name), 2))
        dl, dh = np.array(self.domain_low), np.array(self.domain_high)
        if np.any(dl >= dh):
            raise ValueError(
                f"Scenario.domain_low {self.domain_low} must be < domain_high {self.domain_high}"
            )
        al, ah = np.array(self.action_low), np.array(self.action_high)
        if np.any(al > ah):
            raise ValueError(
                f"Scenario.action_low {self.action_low} must be <= action_high {self.action_high}"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"Scenario.dt must be a positive number; got {self.dt!r}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"Scenario.horizon must be an integer >= 1; got {self.horizon!r}")
        set_(self, "horizon", int(self.horizon))
        regions = tuple(
            r if isinstance(r, ModeRegion) else ModeRegion(int(r[0]), tuple(r[1]))
            for r in self.regions
        )
        set_(self, "regions", regions)
        means = tuple(_vec(f"noise_mean[{k}]", m, 2) for k, m in enumerate(self.noise_mean))
        variances = tuple(_vec(f"noise_var[{k}]", v, 2) for k, v in enumerate(self.noise_var))
        set_(self, "noise_mean", means)
        set_(self, "noise_var", variances)
        if len(means) != len(variances):
            raise ValueError(
                f"Scenario.noise_mean has {len(means)} modes but noise_var has {len(variances)}"
            )
        for k, v in enumerate(variances):
            if min(v) <= 0:
                raise ValueError(f"Scenario.noise_var[{k}] must be positive; got {v}")
        num_modes = len(means)
        if num_modes < 2:
            raise ValueError(f"Scenario needs noise models for at least 2 modes; got {num_modes}")
        for r in regions:
            if r.mode >= num_modes:
                raise ValueError(
                    f"Scenario region has mode {r.mode} but noise is given for modes 0..{num_modes - 1}"
                )
        for name in ("Q", "R", "H"):
            set_(self, name, _mat(name, getattr(self, name), 2))
        if np.linalg.eigvalsh(self.R_matrix).min() <= 0:
            raise ValueError(f"Scenario.R must be positive definite; got {self.R}")
        if not (np.isfinite(self.initial_width) and self.initial_width > 0):
            raise ValueError(f"Scenario.initial_width must be positive; got {self.initial_width!r}")
        if not 0 <= self.desired_mode < num_modes:
            raise ValueError(
                f"Scenario.desired_mode must be in 0..{num_modes - 1}; got {self.desired_mode}"
            )
        start = np.array(self.start)
        if not self.in_domain(start):
            raise ValueError(
                f"Scenario.start {self.start} lies outside the domain "
                f"[{self.domain_low}, {self.domain_high}]"
            )
        if self.mode_at(start) != self.desired_mode:
            raise ValueError(
                f"Scenario.start {self.start} lies in mode {self.mode_at(start)}, "
                f"not the operable/desired mode {self.desired_mode}"
            )

    # ---------------------------------------------------------------- arrays
    @property
    def num_modes(self) -> int:
        """Number of dynamic modes K."""
        return len(self.noise_mean)

    @property
    def state_dim(self) -> int:
        return 2

    @property
    def action_dim(self) -> int:
        return 2

    @property
    def Q_matrix(self) -> np.ndarray:
        return np.array(self.Q)

    @property
    def R_matrix(self) -> np.ndarray:
        return np.array(self.R)

    @property
    def H_matrix(self) -> np.ndarray:
        return np.array(self.H)

    # ----------------------------------------------------------------- modes
    def modes_at(self, states: np.ndarray) -> np.ndarray:
        """(N,) true mode at each of (N, 2) states (later regions win overlaps)."""
        pts = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if pts.shape[-1] != 2:
            raise ValueError(f"states must have shape (N, 2); got {pts.shape}")
        modes = np.zeros(pts.shape[0], dtype=np.int64)
        for region in self.regions:
            modes[region.contains(pts)] = region.mode
        return modes

    def mode_at(self, state: np.ndarray) -> int:
        """The true mode α(s) at one (2,) state."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.shape != (2,):
            raise ValueError(f"state must have shape (2,); got {np.shape(state)}")
        return int(self.modes_at(s[None, :])[0])

    def in_domain(self, state: np.ndarray) -> bool:
        """True when the (2,) state lies inside the closed domain box."""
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

    def to_dict(self) -> dict:
        """A JSON-serialisable description."""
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
            "regions": [
                {"mode": r.mode, "vertices": [list(v) for v in r.vertices]} for r in self.regions
            ],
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
        """Inverse of :meth:`to_dict`."""
        d = dict(data)
        d["regions"] = tuple(
            ModeRegion(r["mode"], tuple(map(tuple, r["vertices"]))) for r in d["regions"]
        )
        return cls(**d)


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
