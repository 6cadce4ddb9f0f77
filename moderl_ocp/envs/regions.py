"""Mode regions in N-D: a polygon on two named coordinates, a box, a ball, or a user predicate.

Every region maps (N, Ds) states to (N,) membership and names the mode that governs states
inside it (mode 0 holds everywhere outside every region). Polygons, boxes and balls are
plain data with a JSON form (:func:`region_to_dict` / :func:`region_from_dict`); a
predicate region holds a Python callable and has none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from moderl_ocp.checks import as_value_error, finite_vector, state_indices
from moderl_ocp.envs.geometry import is_simple_polygon, points_in_polygon, polygon_area

#: the ``type`` words of the serialisable regions
REGION_TYPES = ("polygon", "box", "ball")


def _check_mode(kind: str, mode: object) -> int:
    if isinstance(mode, bool) or not isinstance(mode, int | np.integer) or mode < 1:
        raise ValueError(
            f"{kind}.mode must be an integer >= 1 (0 is the background mode); got {mode!r}"
        )
    return int(mode)


def _axes(kind: str, axes: object, count: int | None) -> tuple[int, ...] | None:
    out = state_indices(f"{kind}.axes", axes)
    if out is None:
        return None
    if count is not None and len(out) != count:
        raise ValueError(f"{kind}.axes must name {count} state coordinates; got {axes!r}")
    return out


def _points(kind: str, states: np.ndarray, axes: tuple[int, ...] | None) -> np.ndarray:
    pts = np.atleast_2d(np.asarray(states, dtype=np.float64))
    if axes is None:
        return pts
    if pts.shape[-1] <= max(axes):
        raise ValueError(
            f"{kind}.axes {axes} needs states with more than {max(axes)} coordinates; "
            f"got shape {pts.shape}"
        )
    return pts[:, list(axes)]


@dataclass(frozen=True)
class ModeRegion:
    """A polygon on two state coordinates (``axes``, default x = s[0], y = s[1]).

    Attributes:
        mode: index of the mode that governs states inside the polygon (≥ 1; mode
            0 is the operable mode everywhere outside every region).
        vertices: polygon vertices ((u, v), ...) in order; at least 3, non-degenerate
            and not self-intersecting.
        axes: the two state indices (u, v) the polygon lives on; other coordinates are free
            (a prism in N-D).
    """

    mode: int
    vertices: tuple[tuple[float, float], ...]
    axes: tuple[int, int] = (0, 1)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", _check_mode("ModeRegion", self.mode))
        try:
            verts = tuple((float(x), float(y)) for x, y in self.vertices)
        except (TypeError, ValueError):
            raise ValueError(
                f"ModeRegion.vertices must be a list of (u, v) pairs; got {self.vertices!r}"
            ) from None
        object.__setattr__(self, "vertices", verts)
        object.__setattr__(self, "axes", _axes("ModeRegion", self.axes, 2))
        if len(verts) < 3:
            raise ValueError(f"ModeRegion.vertices needs at least 3 vertices; got {len(verts)}")
        arr = np.asarray(verts)
        if not np.isfinite(arr).all():
            raise ValueError(f"ModeRegion.vertices must be finite; got {verts}")
        if abs(polygon_area(arr)) < 1e-12:
            raise ValueError(f"ModeRegion.vertices is degenerate (zero area): {verts}")
        if not is_simple_polygon(arr):
            raise ValueError(f"ModeRegion.vertices is self-intersecting: {verts}")

    @property
    def min_state_dim(self) -> int:
        """The smallest state dimension the region applies to."""
        return max(self.axes) + 1

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) boolean membership of (N, Ds) states."""
        return points_in_polygon(
            _points("ModeRegion", points, self.axes), np.asarray(self.vertices)
        )


def _finite_vector(kind: str, name: str, value: object) -> tuple[float, ...]:
    arr = as_value_error(finite_vector, f"{kind}.{name}", value, nonempty=True)
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class BoxRegion:
    """An axis-aligned box low ≤ s[axes] ≤ high.

    Attributes:
        mode: the mode inside the box (≥ 1).
        low: (n,) lower corner.
        high: (n,) upper corner, > low.
        axes: the n state indices the box constrains (None: all, n = Ds).
    """

    mode: int
    low: tuple[float, ...]
    high: tuple[float, ...]
    axes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", _check_mode("BoxRegion", self.mode))
        low = _finite_vector("BoxRegion", "low", self.low)
        high = _finite_vector("BoxRegion", "high", self.high)
        if len(low) != len(high):
            raise ValueError(f"BoxRegion.low {low} and high {high} must have the same length")
        if np.any(np.array(low) >= np.array(high)):
            raise ValueError(f"BoxRegion.low {low} must be < high {high} in every coordinate")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "axes", _axes("BoxRegion", self.axes, len(low)))

    @property
    def min_state_dim(self) -> int:
        return len(self.low) if self.axes is None else max(self.axes) + 1

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) membership of (N, Ds) states (closed box)."""
        p = _points("BoxRegion", points, self.axes)
        if p.shape[1] != len(self.low):
            raise ValueError(f"BoxRegion has {len(self.low)} coordinates; states {p.shape}")
        return np.all((p >= np.array(self.low)) & (p <= np.array(self.high)), axis=1)


@dataclass(frozen=True)
class BallRegion:
    """A ball ‖s[axes] − centre‖ ≤ radius.

    Attributes:
        mode: the mode inside the ball (≥ 1).
        centre: (n,) centre.
        radius: radius, > 0.
        axes: the n state indices of the ball (None: all, n = Ds).
    """

    mode: int
    centre: tuple[float, ...]
    radius: float
    axes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", _check_mode("BallRegion", self.mode))
        centre = _finite_vector("BallRegion", "centre", self.centre)
        object.__setattr__(self, "centre", centre)
        r = self.radius
        if isinstance(r, bool) or not isinstance(r, int | float) or not (np.isfinite(r) and r > 0):
            raise ValueError(f"BallRegion.radius must be a finite number > 0; got {r!r}")
        object.__setattr__(self, "radius", float(r))
        object.__setattr__(self, "axes", _axes("BallRegion", self.axes, len(centre)))

    @property
    def min_state_dim(self) -> int:
        return len(self.centre) if self.axes is None else max(self.axes) + 1

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) membership of (N, Ds) states (closed ball)."""
        p = _points("BallRegion", points, self.axes)
        if p.shape[1] != len(self.centre):
            raise ValueError(f"BallRegion has {len(self.centre)} coordinates; states {p.shape}")
        return np.linalg.norm(p - np.array(self.centre), axis=1) <= self.radius


@dataclass(frozen=True)
class PredicateRegion:
    """A region given by a user function: ``predicate(states (N, Ds)) -> (N,) bool``.

    Not serialisable: a run or scenario file that needs it must be rebuilt in Python.

    Attributes:
        mode: the mode where the predicate holds (≥ 1).
        predicate: vectorised membership test.
        name: a label for figures and error messages.
    """

    mode: int
    predicate: Callable[[np.ndarray], np.ndarray]
    name: str = "predicate"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", _check_mode("PredicateRegion", self.mode))
        if not callable(self.predicate):
            raise TypeError(
                f"PredicateRegion.predicate must be callable (states -> bool array); "
                f"got {type(self.predicate).__name__}"
            )

    @property
    def min_state_dim(self) -> int:
        return 1

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) membership of (N, Ds) states, as the predicate says."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        out = np.asarray(self.predicate(pts), dtype=bool).reshape(-1)
        if out.shape != (pts.shape[0],):
            raise ValueError(
                f"PredicateRegion {self.name!r}: predicate must return ({pts.shape[0]},) "
                f"booleans for ({pts.shape[0]}, Ds) states; got shape {out.shape}"
            )
        return out


Region = ModeRegion | BoxRegion | BallRegion | PredicateRegion


def region_to_dict(region: Region) -> dict:
    """The JSON form of a polygon, box or ball region (a predicate has none: TypeError)."""
    if isinstance(region, ModeRegion):
        return {
            "type": "polygon",
            "mode": region.mode,
            "vertices": [list(v) for v in region.vertices],
            "axes": list(region.axes),
        }
    if not isinstance(region, BoxRegion | BallRegion):
        raise TypeError(
            f"a {type(region).__name__} cannot be written to JSON; use a polygon, box or ball"
        )
    axes = None if region.axes is None else list(region.axes)
    if isinstance(region, BoxRegion):
        return {
            "type": "box",
            "mode": region.mode,
            "low": list(region.low),
            "high": list(region.high),
            "axes": axes,
        }
    return {
        "type": "ball",
        "mode": region.mode,
        "centre": list(region.centre),
        "radius": region.radius,
        "axes": axes,
    }


_KEYS = {
    "polygon": ({"mode", "vertices"}, {"axes"}),
    "box": ({"mode", "low", "high"}, {"axes"}),
    "ball": ({"mode", "centre", "radius"}, {"axes"}),
}


def region_from_dict(data: object, where: str = "region") -> Region:
    """Inverse of :func:`region_to_dict`. A dict without ``type`` is a polygon (the format
    written before N-D regions existed). Errors name ``where`` (e.g. ``world.regions[0]``)."""
    if isinstance(data, ModeRegion | BoxRegion | BallRegion | PredicateRegion):
        return data
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a table/object with a 'type'; got {data!r}")
    kind = data.get("type", "polygon")
    if kind not in _KEYS:
        raise ValueError(f"{where}.type must be one of {list(REGION_TYPES)}; got {kind!r}")
    required, optional = _KEYS[kind]
    missing = sorted(required - set(data))
    unknown = sorted(set(data) - required - optional - {"type"})
    if missing:
        raise ValueError(
            f"{where} ({kind}) is missing {missing}; a {kind} needs {sorted(required)}"
        )
    if unknown:
        raise ValueError(
            f"{where} ({kind}) has unknown keys {unknown}; accepted: "
            f"{sorted(required | optional | {'type'})}"
        )
    try:
        if kind == "polygon":
            axes = data.get("axes") or (0, 1)
            return ModeRegion(data["mode"], tuple(map(tuple, data["vertices"])), tuple(axes))
        if kind == "box":
            return BoxRegion(data["mode"], data["low"], data["high"], data.get("axes"))
        return BallRegion(data["mode"], data["centre"], data["radius"], data.get("axes"))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None
