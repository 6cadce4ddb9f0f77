"""Polygon geometry: membership tests and validation (vectorised numpy)."""

from __future__ import annotations

import numpy as np


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area of a simple polygon (shoelace formula); vertices (V, 2)."""
    v = np.asarray(vertices, dtype=np.float64)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def points_in_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd ray-casting membership test.

    Args:
        points: (N, 2) query points.
        vertices: (V, 2) polygon vertices in order (closed implicitly).

    Returns:
        (N,) boolean array, True where the point lies inside the polygon.
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    v = np.asarray(vertices, dtype=np.float64)
    x, y = p[:, 0:1], p[:, 1:2]  # (N, 1)
    x0, y0 = v[:, 0][None, :], v[:, 1][None, :]  # (1, V)
    x1, y1 = np.roll(v[:, 0], -1)[None, :], np.roll(v[:, 1], -1)[None, :]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_int = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    hits = crosses & (x < x_int)
    return np.count_nonzero(hits, axis=1) % 2 == 1


def _segments_intersect(p1, p2, p3, p4) -> bool:
    def orient(a, b, c) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def is_simple_polygon(vertices: np.ndarray) -> bool:
    """True when no two non-adjacent edges cross (O(V²), fine for small polygons)."""
    v = np.asarray(vertices, dtype=np.float64)
    n = len(v)
    edges = [(v[i], v[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_intersect(*edges[i], *edges[j]):
                return False
    return True
