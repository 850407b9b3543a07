"""Small exact-enough 2-D geometry helpers on numpy arrays (points are ``(..., 2)``)."""

from __future__ import annotations

import numpy as np

__all__ = ["cross2", "distance_to_boundary", "dot2", "point_segment_distance", "points_in_polygon",
           "segment_distances", "segments_intersect", "signed_area"]


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the 2-D cross product, broadcast over leading axes."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D dot product written out (no BLAS), so results never depend on batch shape."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def signed_area(vertices: np.ndarray) -> float:
    """Shoelace area; positive when the interior lies left of each edge ``v[i] -> v[i+1]``."""
    nxt = np.roll(vertices, -1, axis=0)
    return 0.5 * float(np.sum(cross2(vertices, nxt)))


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a-b`` (all broadcast)."""
    d = b - a
    length2 = dot2(d, d)
    t = np.clip(dot2(p - a, d) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    closest = a + t[..., None] * d
    diff = p - closest
    return np.sqrt(dot2(diff, diff))


def _orientation(p, q, r) -> np.ndarray:
    """Sign of the turn p -> q -> r (-1, 0, 1), with a relative tolerance for collinearity."""
    v = cross2(q - p, r - p)
    scale = np.maximum(1.0, np.maximum(np.abs(q - p).max(-1), np.abs(r - p).max(-1))) ** 2
    return np.where(np.abs(v) <= 1e-12 * scale, 0, np.sign(v)).astype(np.int8)


def _within_box(p, q, r) -> np.ndarray:
    """r lies in the bounding box of p-q (for r collinear with p-q: r lies on the segment)."""
    lo, hi = np.minimum(p, q) - 1e-12, np.maximum(p, q) + 1e-12
    return np.all((lo <= r) & (r <= hi), axis=-1)


def segments_intersect(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
                       ) -> np.ndarray:
    """Whether closed segments ``a-b`` and ``c-d`` share a point (all ``(..., 2)``, broadcast)."""
    o1, o2 = _orientation(a, b, c), _orientation(a, b, d)
    o3, o4 = _orientation(c, d, a), _orientation(c, d, b)
    return (
        ((o1 != o2) & (o3 != o4))
        | ((o1 == 0) & _within_box(a, b, c))
        | ((o2 == 0) & _within_box(a, b, d))
        | ((o3 == 0) & _within_box(c, d, a))
        | ((o4 == 0) & _within_box(c, d, b))
    )


def segment_distances(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
                      ) -> np.ndarray:
    """Minimum distance between closed segments ``a-b`` and ``c-d`` (broadcast)."""
    gap = np.minimum(
        np.minimum(point_segment_distance(a, c, d), point_segment_distance(b, c, d)),
        np.minimum(point_segment_distance(c, a, b), point_segment_distance(d, a, b)),
    )
    return np.where(segments_intersect(a, b, c, d), 0.0, gap)


def points_in_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd rule inside test for points ``(..., 2)`` against one polygon ``(V, 2)``."""
    p = np.asarray(points, dtype=np.float64)
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    px = p[..., None, 0]
    py = p[..., None, 1]
    crosses = (a[:, 1] > py) != (b[:, 1] > py)
    denom = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
    x_at = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / denom
    hits = crosses & (px < x_at)
    return (np.count_nonzero(hits, axis=-1) % 2) == 1


def distance_to_boundary(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Unsigned distance from points ``(..., 2)`` to the polygon's edges."""
    p = np.asarray(points, dtype=np.float64)[..., None, :]
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    return point_segment_distance(p, a, b).min(axis=-1)
