"""A seeded generator of mode-constrained navigation tasks, for judging settings on tasks
nobody tuned them for.

Each task is a :class:`~moderl_ocp.envs.scenario_file.ScenarioSpec` in the paper's square
world: a random simple polygon of turbulence with sharp corners and thin tips (a star-shaped
blob, or a jagged wall from a domain edge, so that the way round is one-sided), a start
and a target placed so that the direct path crosses it, and a way round 0.5–3 units off
the direct path. The system is the 2-D quadcopter or the 4-state point mass, and some
worlds hold a second, smaller region of a third mode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moderl_ocp.envs.geometry import is_simple_polygon, points_in_polygon
from moderl_ocp.envs.point_mass import POINT_MASS_STATES, point_mass_task, point_mass_world
from moderl_ocp.envs.regions import ModeRegion
from moderl_ocp.envs.scenario import obstacle_scenario
from moderl_ocp.envs.scenario_file import ScenarioSpec
from moderl_ocp.envs.task import Task
from moderl_ocp.envs.world import World

#: the square world's domain half-width (the shipped quadcopter and point-mass domains)
HALF = 3.0
#: the way round lies this far off the direct path, at least and at most
MIN_DETOUR, MAX_DETOUR = 0.5, 3.0
#: a side counts as a way round when this much free space is left beyond the region
MIN_CORRIDOR = 0.5
#: a third mode's noise (mean, variance) for the quadcopter and the point mass
_THIRD_MODE = {
    "quadcopter": ((0.05, 0.45), (0.1, 0.1)),
    "point_mass": ((0.0, 0.0, 0.25, -0.25), (1e-4, 1e-4, 0.03, 0.03)),
}


@dataclass(frozen=True)
class GeneratedTask:
    """One generated task and what the generator measured about it.

    Attributes:
        seed: the generator seed that made it (the same seed makes the same task).
        spec: the task and world, ready for ``moderl-ocp run --scenario FILE``.
        kind: ``blob`` (a free-standing polygon) or ``wall`` (touching a domain edge).
        detour: how far the way round lies off the direct path (state units), on its
            passable side.
        sides: how many sides of the region leave a way round (1 for most walls).
    """

    seed: int
    spec: ScenarioSpec
    kind: str
    detour: float
    sides: int


def _star(rng: np.random.Generator, centre: np.ndarray) -> np.ndarray:
    """A star-shaped polygon round ``centre`` with 5–9 vertices and 1–2 thin spikes."""
    n = int(rng.integers(5, 10))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = rng.uniform(0.45, 1.2, n)
    for k in rng.choice(n, size=int(rng.integers(1, 3)), replace=False):
        radii[k] *= rng.uniform(1.6, 2.4)  # a spike: its neighbours make it a thin tip
    return centre + np.c_[radii * np.cos(angles), radii * np.sin(angles)]


def _wall(rng: np.random.Generator) -> np.ndarray:
    """A jagged wedge from the left or right domain edge, ending in a sharp tip."""
    side = rng.choice([-1.0, 1.0])
    y0, reach = rng.uniform(-0.4, 0.4), rng.uniform(2.6, 4.6)  # tip at the edge + reach
    tip = np.array([side * (HALF - reach), y0 + rng.uniform(-0.3, 0.3)])
    half = rng.uniform(0.35, 0.9)
    k = int(rng.integers(1, 4))  # jags per edge of the wedge
    t = np.sort(rng.uniform(0.15, 0.85, k))
    base_lo, base_hi = np.array([side * HALF, y0 - half]), np.array([side * HALF, y0 + half])
    lo = [base_lo + s * (tip - base_lo) + [0, rng.uniform(-0.25, 0.15)] for s in t]
    hi = [tip + s * (base_hi - tip) + [0, rng.uniform(-0.15, 0.25)] for s in t]
    return np.array([base_lo, *lo, tip, *hi, base_hi])


def _crosses(vertices: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    pts = a + np.linspace(0, 1, 400)[:, None] * (b - a)
    return bool(np.any(points_in_polygon(pts, vertices)))


def _detour(vertices: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """(the way round's offset from the direct path a→b, the number of passable sides):
    per side of the path, the region's largest lateral extent; a side is passable when
    the domain leaves ``MIN_CORRIDOR`` beyond it. inf when neither side is."""
    d = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-d[1], d[0]])
    lateral = (vertices - a) @ normal
    best, sides = np.inf, 0
    for sign in (1.0, -1.0):
        k = int(np.argmax(sign * lateral))
        extent = float(sign * lateral[k])
        edge = vertices[k] + sign * normal * (MIN_CORRIDOR + 0.05)
        if np.all(np.abs(edge) < HALF - 0.05):
            sides += 1
            best = min(best, extent)
    return best, sides


#: the start region S0 and the target keep this far from every region
CLEARANCE = 0.1


def _clear(vertices: np.ndarray, centre: np.ndarray, width: float) -> bool:
    """The box centre ± (width + CLEARANCE), inside the domain, misses the polygon: no
    polygon vertex in it and none of a dense grid of its points in the polygon."""
    w = width + CLEARANCE
    if np.any(np.all(np.abs(vertices - centre) <= w, axis=1)):
        return False
    g = np.linspace(-w, w, 41)
    pts = centre + np.array(np.meshgrid(g, g)).reshape(2, -1).T
    pts = pts[np.all(np.abs(pts) <= HALF, axis=1)]
    return not np.any(points_in_polygon(pts, vertices))


def _placement(rng: np.random.Generator, vertices: np.ndarray):
    """A start and target whose direct path crosses the polygon, or None."""
    inside = vertices.mean(axis=0) + rng.uniform(-0.3, 0.3, 2)
    if not points_in_polygon(inside[None], vertices)[0]:
        inside = vertices.mean(axis=0)
        if not points_in_polygon(inside[None], vertices)[0]:
            return None
    ys, yt = rng.uniform(-2.6, -2.1), rng.uniform(2.1, 2.6)
    xs = float(np.clip(inside[0] + rng.uniform(-1.0, 1.0), -2.5, 2.5))
    xt = xs + (inside[0] - xs) * (yt - ys) / (inside[1] - ys)
    if abs(xt) > 2.5:
        return None
    return np.array([xs, ys]), np.array([xt, yt])


def _polygon(rng: np.random.Generator, kind: str) -> np.ndarray | None:
    if kind == "wall":
        v = _wall(rng)
    else:
        v = _star(rng, np.array([rng.uniform(-1.2, 1.2), rng.uniform(-0.3, 0.3)]))
    v = np.clip(v, -HALF, HALF)
    if kind == "blob" and np.any(np.abs(v) >= HALF):
        return None  # a blob that the domain cut would be a wall
    return v if is_simple_polygon(v) else None


def generate_task(seed: int, system: str | None = None, modes: int | None = None,
                  max_tries: int = 2000) -> GeneratedTask:  # fmt: skip
    """The task of generator ``seed``: deterministic for a seed. ``system``
    (``quadcopter`` or ``point_mass``) and ``modes`` (2 or 3) are drawn from the seed when
    None (a quarter of the tasks each are point-mass and 3-mode ones)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
    rng = np.random.default_rng([int(seed), 20261219])
    system = system or ("point_mass" if rng.uniform() < 0.25 else "quadcopter")
    modes = modes or (3 if rng.uniform() < 0.25 else 2)
    if system not in _THIRD_MODE:
        raise ValueError(f"system must be 'quadcopter' or 'point_mass'; got {system!r}")
    if modes not in (2, 3):
        raise ValueError(f"modes must be 2 or 3; got {modes!r}")
    kind = "wall" if rng.uniform() < 0.4 else "blob"
    for _ in range(max_tries):
        v = _polygon(rng, kind)
        placed = None if v is None else _placement(rng, v)
        if placed is None:
            continue
        start, target = placed
        if not _crosses(v, start, target) or not _clear(v, start, 1.0):
            continue
        if not _clear(v, target, 0.3):
            continue
        detour, sides = _detour(v, start, target)
        if not MIN_DETOUR <= detour <= MAX_DETOUR:
            continue
        extra = _third_region(rng, v, start, target) if modes == 3 else None
        if modes == 3 and extra is None:
            continue
        spec = _spec(seed, system, v, extra, start, target)
        return GeneratedTask(int(seed), spec, kind, float(detour), sides)
    raise RuntimeError(f"no task found for seed {seed} in {max_tries} tries")


def _third_region(rng, v, start, target) -> np.ndarray | None:
    """A small star of mode 2, clear of the start's S0, the target and the first region."""
    for _ in range(50):
        c = rng.uniform(-2.2, 2.2, 2)
        w = _star(rng, np.zeros(2)) * rng.uniform(0.3, 0.5) + c
        w = np.clip(w, -HALF, HALF)
        if not is_simple_polygon(w) or not _clear(w, start, 1.0) or not _clear(w, target, 0.3):
            continue
        if np.any(points_in_polygon(w, v)) or np.any(points_in_polygon(v, w)):
            continue
        return w
    return None


def _spec(seed, system, v, extra, start, target) -> ScenarioSpec:
    name = f"gen{seed}"
    polys = [ModeRegion(1, tuple(map(tuple, v)))]
    if extra is not None:
        polys.append(ModeRegion(2, tuple(map(tuple, extra))))
    if system == "quadcopter":
        base = obstacle_scenario()
        task = Task(
            name=name, horizon=base.horizon, start=tuple(start), target=tuple(target),
            action_low=base.action_low, action_high=base.action_high,
            domain_low=base.domain_low, domain_high=base.domain_high,
            initial_width=base.initial_width,
        )  # fmt: skip
        mean, var = list(base.noise_mean), list(base.noise_var)
        dt = base.dt
    else:
        base_task, base_world = point_mass_task(), point_mass_world()
        task = Task(
            name=name, horizon=base_task.horizon, start=(*start, 0.0, 0.0),
            target=(*target, 0.0, 0.0), action_low=base_task.action_low,
            action_high=base_task.action_high, domain_low=base_task.domain_low,
            domain_high=base_task.domain_high, Q=base_task.Q, R=base_task.R, H=base_task.H,
            initial_width=base_task.initial_width, state_names=POINT_MASS_STATES,
        )  # fmt: skip
        mean, var = list(base_world.noise_mean), list(base_world.noise_var)
        dt = base_world.dt
    if extra is not None:
        mean.append(_THIRD_MODE[system][0])
        var.append(_THIRD_MODE[system][1])
    world = World(dt=dt, regions=tuple(polys), noise_mean=tuple(mean), noise_var=tuple(var))
    return ScenarioSpec(system, task, world)


def describe_task(spec: ScenarioSpec) -> tuple[str, float, int]:
    """(kind, detour, passable sides) of a generated task, read off its scenario: ``wall``
    when its first region touches the domain edge, else ``blob``."""
    v = np.asarray(spec.world.regions[0].vertices, dtype=np.float64)
    start, target = np.asarray(spec.task.start[:2]), np.asarray(spec.task.target[:2])
    kind = "wall" if np.isclose(np.max(np.abs(v)), HALF) else "blob"
    detour, sides = _detour(v, start, target)
    return kind, float(detour), sides


def generate_suite(seeds: range | list[int]) -> list[GeneratedTask]:
    """The tasks of the generator seeds ``seeds``, in order."""
    return [generate_task(int(s)) for s in seeds]
