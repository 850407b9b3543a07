"""Small exact-enough 2-D geometry helpers on numpy arrays (points are ``(..., 2)``)."""

from __future__ import annotations

import numpy as np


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


def segments_intersect(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """True if closed segments ``a-b`` and ``c-d`` share at least one point."""

    def orient(p, q, r):
        v = float(cross2(q - p, r - p))
        scale = max(1.0, float(np.abs(q - p).max()), float(np.abs(r - p).max())) ** 2
        return 0 if abs(v) <= 1e-12 * scale else (1 if v > 0 else -1)

    def on_segment(p, q, r):  # r collinear with p-q: inside its bounding box?
        return bool(np.all(np.minimum(p, q) - 1e-12 <= r) and np.all(r <= np.maximum(p, q) + 1e-12))

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 != o2 and o3 != o4:
        return True
    return (
        (o1 == 0 and on_segment(a, b, c))
        or (o2 == 0 and on_segment(a, b, d))
        or (o3 == 0 and on_segment(c, d, a))
        or (o4 == 0 and on_segment(c, d, b))
    )


def segment_segment_distance(a, b, c, d) -> float:
    """Minimum distance between closed segments ``a-b`` and ``c-d``."""
    if segments_intersect(a, b, c, d):
        return 0.0
    return float(
        min(
            point_segment_distance(a, c, d),
            point_segment_distance(b, c, d),
            point_segment_distance(c, a, b),
            point_segment_distance(d, a, b),
        )
    )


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
