"""The sampling families of worlds: random tables of a named family (:data:`FAMILIES`: plain
and large rectangles, polygons, their mixtures and held-out shapes), ball placements, pushes and
shades, and whole worlds (:func:`sample_world`).

Everything random is drawn from an explicit ``np.random.Generator``; nothing here touches global
random state.
"""

from __future__ import annotations

import numpy as np

from cueball.world import DEFAULT_RADIUS, MAX_BALLS, Table, World

__all__ = ["FAMILIES", "FORCE_RANGE", "HELD_OUT", "MIXTURES", "POLYGON_SHAPES", "SIDE_RANGES",
           "sample_forces", "sample_positions", "sample_table", "sample_world", "uniform_box"]

FORCE_RANGE = (30_000.0, 80_000.0)
"""Force magnitude range in newtons (paper)."""
SIDE_RANGES = {"rect": (300.0, 550.0), "rect-large": (800.0, 1200.0), "polygon": (300.0, 550.0)}
MIXTURES = {
    # The paper trained on rectangular and non-rectangular tables (section 3.1): half of each.
    "mixed": {"rect": 0.5, "polygon": 0.5},
    # The held-out-shape experiment trains here: rectangles and convex polygons only ...
    "mixed-convex": {"rect": 0.5, "convex": 0.5},
}
"""Families drawn as a mixture: ``{part: probability}``, a part being a family of
:data:`SIDE_RANGES` or a polygon shape."""
HELD_OUT = {"polygon-concave": ("L", "T", "U", "notch", "vnotch")}
"""... and is tested on the shapes it never saw: polygon families restricted to these shapes."""
FAMILIES = (*SIDE_RANGES, *MIXTURES, *HELD_OUT)
POLYGON_SHAPES = ("convex", "L", "T", "U", "notch", "vnotch")


def _sides(family: str, rng: np.random.Generator) -> tuple[float, float]:
    lo, hi = SIDE_RANGES[family]
    return float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi))


def _convex(w: float, h: float, rng: np.random.Generator) -> np.ndarray:
    n = int(rng.integers(5, 9))
    step = 2 * np.pi / n
    angles = rng.uniform(0, 2 * np.pi) + step * (np.arange(n) + rng.uniform(-0.3, 0.3, n))
    pts = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (pts - lo) / (hi - lo) * np.array([w, h])


def _l_shape(w, h, rng):
    cw, ch = rng.uniform(0.35, 0.6) * w, rng.uniform(0.35, 0.6) * h
    return np.array([[0, 0], [w, 0], [w, h - ch], [w - cw, h - ch], [w - cw, h], [0, h]])


def _t_shape(w, h, rng):
    bar = rng.uniform(0.35, 0.55) * h
    stem = rng.uniform(0.3, 0.5) * w
    x0 = rng.uniform(60.0, w - stem - 60.0)
    return np.array([[0, 0], [w, 0], [w, bar], [x0 + stem, bar], [x0 + stem, h], [x0, h],
                     [x0, bar], [0, bar]])


def _u_shape(w, h, rng):
    gap = rng.uniform(0.25, 0.4) * w
    depth = rng.uniform(0.35, 0.6) * h
    x0 = rng.uniform(80.0, w - gap - 80.0)
    return np.array([[0, 0], [x0, 0], [x0, depth], [x0 + gap, depth], [x0 + gap, 0], [w, 0],
                     [w, h], [0, h]])


def _notch(w, h, rng):
    nw, nd = rng.uniform(70.0, 150.0), rng.uniform(60.0, 120.0)
    x0 = rng.uniform(60.0, w - nw - 60.0)
    return np.array([[0, 0], [x0, 0], [x0, nd], [x0 + nw, nd], [x0 + nw, 0], [w, 0], [w, h],
                     [0, h]])


def _vnotch(w, h, rng):
    nw, nd = rng.uniform(120.0, min(220.0, w - 140.0)), rng.uniform(50.0, 0.35 * h)
    x0 = rng.uniform(60.0, w - nw - 60.0)
    xm = x0 + nw * rng.uniform(0.3, 0.7)
    return np.array([[0, 0], [x0, 0], [xm, nd], [x0 + nw, 0], [w, 0], [w, h], [0, h]])


_SHAPES = {"convex": _convex, "L": _l_shape, "T": _t_shape, "U": _u_shape, "notch": _notch,
           "vnotch": _vnotch}


def sample_table(family: str, rng: np.random.Generator, shape: str | None = None) -> Table:
    """Draw a table of a named family (one of :data:`FAMILIES`).

    ``polygon`` picks uniformly among convex 5-8-gons and L, T, U, notched and V-notched
    rectangles, each randomly rotated by a multiple of 90 degrees and mirrored; ``shape`` forces
    one of :data:`POLYGON_SHAPES`. ``mixed`` is a rect or a polygon table (half each);
    ``mixed-convex`` a rect or a convex polygon (half each); ``polygon-concave`` a polygon of
    the shapes ``mixed-convex`` never has (L, T, U, notched, V-notched, uniformly).
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown world family {family!r}; choose from {', '.join(FAMILIES)}")
    if family in MIXTURES or family in HELD_OUT:
        if shape is not None:
            raise ValueError(f"shape applies only to the polygon family, not {family!r}")
        if family in HELD_OUT:
            shapes = HELD_OUT[family]
            return sample_table("polygon", rng, shapes[int(rng.integers(len(shapes)))])
        parts, probs = zip(*MIXTURES[family].items(), strict=True)
        part = parts[min(int(np.searchsorted(np.cumsum(probs), rng.random(), side="right")),
                         len(parts) - 1)]
        if part in SIDE_RANGES:
            return sample_table(part, rng)
        return sample_table("polygon", rng, part)
    if family != "polygon":
        if shape is not None:
            raise ValueError(f"shape applies only to the polygon family, not {family!r}")
        return Table.rectangle(*_sides(family, rng))
    if shape is None:
        shape = POLYGON_SHAPES[int(rng.integers(len(POLYGON_SHAPES)))]
    if shape not in _SHAPES:
        raise ValueError(f"unknown polygon shape {shape!r}; choose from {POLYGON_SHAPES}")
    for _ in range(100):
        w, h = _sides(family, rng)
        verts = _SHAPES[shape](w, h, rng).astype(np.float64)
        k = int(rng.integers(4))
        mirror = bool(rng.integers(2))
        if mirror:
            verts[:, 0] = -verts[:, 0]
        for _ in range(k):
            verts = np.stack([-verts[:, 1], verts[:, 0]], axis=1)
        verts = verts - verts.min(axis=0)
        try:
            return Table(verts)
        except ValueError:
            continue
    raise RuntimeError(f"could not sample a valid {shape!r} polygon in 100 tries")


def uniform_box(rng: np.random.Generator, low: np.ndarray, span: np.ndarray,
                n: int = 64) -> np.ndarray:
    """``(n, 2)`` points uniform in the box ``[low, low + span)``: what ``rng.uniform(low, low
    + span, (n, 2))`` draws, written out (``low + span * u``, u from ``rng.random``) so that
    it costs a quarter and every sampler that draws candidates gets the same bits."""
    return low + span * rng.random((n, 2))


def sample_positions(table: Table, radii: np.ndarray, rng: np.random.Generator,
                     max_tries: int = 10_000) -> np.ndarray:
    """Uniform non-overlapping ball centres inside ``table`` (rejection sampling)."""
    radii = np.asarray(radii, dtype=np.float64)
    lo, hi = table.bounds
    v = table.vertices
    # An axis-aligned rectangle holds every candidate drawn from [lo + r, hi - r]^2 clear of
    # its walls, so the polygon tests (the cost of sampling) are skipped for it.
    box = len(v) == 4 and bool(np.all((v == lo) | (v == hi)))
    placed: list[np.ndarray] = []
    for i, r in enumerate(radii):
        if np.any(hi - lo < 2 * r):
            raise ValueError(f"could not place ball {i} of radius {r:g}: the table is "
                             f"{(hi - lo).min():g} px across")
        low, span = lo + r, (hi - r) - (lo + r)
        for _ in range(max_tries // 64 + 1):
            cand = uniform_box(rng, low, span)
            ok = (np.ones(len(cand), bool) if box else
                  table.contains(cand) & (table.distance_to_walls(cand) >= r))
            for q, rq in zip(placed, radii[: len(placed)], strict=True):
                ok &= np.linalg.norm(cand - q, axis=1) >= r + rq
            if ok.any():
                placed.append(cand[int(np.argmax(ok))])
                break
        else:
            raise ValueError(f"could not place ball {i} of radius {r:g}: table too crowded")
    return np.array(placed)


def sample_forces(n: int, rng: np.random.Generator,
                  force_range: tuple[float, float] = FORCE_RANGE) -> np.ndarray:
    """``(n, 2)`` forces with uniform direction and magnitude uniform in ``force_range``."""
    angle = rng.uniform(0, 2 * np.pi, n)
    mag = rng.uniform(*force_range, n)
    return np.stack([mag * np.cos(angle), mag * np.sin(angle)], axis=1)


def sample_world(family: str, n_balls: int, rng: np.random.Generator,
                 radius: float = DEFAULT_RADIUS, shape: str | None = None,
                 force_range: tuple[float, float] = FORCE_RANGE) -> World:
    """A world of the named family with ``n_balls`` pushed balls and randomised shades.

    Every draw comes from ``rng``, so a seed gives one world:

    >>> import numpy as np
    >>> from cueball.families import sample_world
    >>> world = sample_world("rect", 2, np.random.default_rng(0))
    >>> world.n_balls, world.positions.shape, world.forces.shape  # forces: newtons, per ball
    (2, (2, 2), (2, 2))
    >>> world.positions.round(1).tolist()  # ball centres, world px
    [[41.8, 30.2], [264.9, 200.9]]
    >>> bool(world.table.contains(world.positions).all())
    True
    >>> again = sample_world("rect", 2, np.random.default_rng(0))
    >>> bool(np.array_equal(again.positions, world.positions))
    True
    """
    if not isinstance(n_balls, int | np.integer) or not 1 <= n_balls <= MAX_BALLS:
        raise ValueError(f"n_balls must be an integer in [1, {MAX_BALLS}], got {n_balls!r}")
    if not radius > 0:
        raise ValueError(f"ball radius must be > 0, got {radius}")
    table = sample_table(family, rng, shape)
    radii = np.full(n_balls, float(radius))
    positions = sample_positions(table, radii, rng)
    forces = sample_forces(n_balls, rng, force_range)
    ball_colors = rng.uniform(0.0, 0.75, size=(n_balls, 3))
    wall_color = rng.uniform(0.0, 0.6, size=3)
    return World._placed(table, positions, radii, forces, ball_colors, wall_color)
