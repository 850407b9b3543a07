"""Worlds: tables (simple polygons), balls, appearance and validation (the sampling families
that draw them are :mod:`cueball.families`).

Worlds round-trip exactly through plain dicts (and so JSON: Python writes floats with ``repr``,
which is exact).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cueball.geometry import (
    distance_to_boundary,
    points_in_polygon,
    segment_distances,
    segments_intersect,
    signed_area,
)

__all__ = ["DEFAULT_RADIUS", "MAX_BALLS", "MAX_MAGNITUDE", "MAX_VERTICES", "WALL_BAND", "Table",
           "World", "mass_for_radius"]

DEFAULT_RADIUS = 25.0
"""Ball radius in px (paper)."""
WALL_BAND = 30.0
"""Walls are drawn as bands this thick outside the table interior."""
_TOL = 1e-9


def mass_for_radius(radius: float | np.ndarray) -> np.ndarray:
    """The contract's mass: ``8000 * (r / 25)**2`` kg (uniform density)."""
    return 8000.0 * (np.asarray(radius, dtype=np.float64) / DEFAULT_RADIUS) ** 2


MAX_MAGNITUDE = 1e9
MAX_BALLS = 64
"""Balls a world may hold: the simulator's work grows with events x balls (10 000 balls did
not finish in 120 s); billiards has 16."""
MAX_VERTICES = 256
"""Vertices a table may have (the sampled families have at most 12)."""
"""The largest magnitude any world number may have (px, px/frame, N, kg): far beyond any real
table, and small enough that the simulator's squares and products stay exact enough."""


def _has_non_number(value) -> bool:
    """A bool or a string anywhere in nested lists (JSON's ``true`` and ``"100"`` are not
    numbers, though numpy would cast them)."""
    if isinstance(value, list | tuple):
        return any(_has_non_number(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind not in "iuf"
    return isinstance(value, bool | np.bool_ | str | bytes)


def _as_float_array(value, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    try:
        if _has_non_number(value):
            raise TypeError("not a number")
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, RecursionError) as exc:
        text = repr(value)
        text = text if len(text) <= 60 else text[:57] + "..."
        raise ValueError(f"{name} must be numeric, of magnitude <= {MAX_MAGNITUDE:g}, got "
                         f"{text}") from exc
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        want = "(n, " + ", ".join(map(str, shape_tail)) + ")" if shape_tail else "(n,)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite numbers")
    if arr.size and np.abs(arr).max() > MAX_MAGNITUDE:
        raise ValueError(f"{name} contains a number of magnitude {np.abs(arr).max():.3g}, "
                         f"above the {MAX_MAGNITUDE:g} cueball accepts")
    return arr


def _non_adjacent(n: int) -> np.ndarray:
    """``(n, n)`` mask of edge pairs ``i < j`` of an n-gon that share no vertex."""
    i, j = np.ogrid[:n, :n]
    return (j > i + 1) & ~((i == 0) & (j == n - 1))


@dataclass(frozen=True, eq=False)
class Table:
    """A simple polygon whose edges are the walls.

    Vertices are stored with positive signed area, so the interior lies to the left of every
    directed edge ``v[i] -> v[i+1]`` (with y pointing down this is visually clockwise).
    ``clearance`` is the smallest edge length and corridor width allowed: a ball of diameter up to
    ``clearance`` can reach every part of the table.
    """

    vertices: np.ndarray
    clearance: float = 2 * DEFAULT_RADIUS

    def __post_init__(self) -> None:
        v = _as_float_array(self.vertices, (2,), "table vertices")
        if not 3 <= len(v) <= MAX_VERTICES:
            raise ValueError(f"a table needs 3 to {MAX_VERTICES} vertices, got {len(v)}")
        if not np.isfinite(self.clearance) or self.clearance < 0:
            raise ValueError(f"table clearance must be a finite number >= 0, got {self.clearance}")
        n = len(v)
        pairs = np.triu(np.ones((n, n), bool), k=1)  # i < j
        same = np.all(np.abs(v[:, None] - v[None]) <= _TOL * max(1.0, float(np.abs(v).max())),
                      axis=-1)
        for i, j in np.argwhere(same & pairs)[:1]:
            raise ValueError(f"table has repeated vertices: {i} and {j} are both {v[i].tolist()}")
        a, b = v, np.roll(v, -1, axis=0)
        cross = segments_intersect(a[:, None], b[:, None], a[None], b[None])  # (V, V)
        for i, j in np.argwhere(cross & _non_adjacent(n))[:1]:
            raise ValueError(f"table is self-intersecting: edges {i} and {j} cross")
        # Adjacent edges must not fold back onto each other (a zero-angle spike).
        d = b - a
        dn = np.roll(d, -1, axis=0)
        cos = (d * dn).sum(1) / (np.linalg.norm(d, axis=1) * np.linalg.norm(dn, axis=1))
        for i in np.flatnonzero(cos < -1 + 1e-12)[:1]:
            raise ValueError(f"table is self-intersecting: edges {i} and {(i + 1) % n} overlap")
        area = signed_area(v)
        if abs(area) <= _TOL:
            raise ValueError("table has zero area")
        if area < 0:
            v = v[::-1].copy()
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "clearance", float(self.clearance))
        self.check_clearance(self.clearance)

    # -- geometry ---------------------------------------------------------------------------
    @classmethod
    def rectangle(cls, width: float, height: float, **kwargs) -> Table:
        """The axis-aligned rectangle ``[0, width] x [0, height]``. A rectangle whose sides are
        finite and at least the clearance is a valid table by construction, so the general
        polygon checks are skipped for it (the result equals the checked one; a test says so)."""
        v = np.array([[0, 0], [width, 0], [width, height], [0, height]], float)
        clearance = kwargs.get("clearance", 2 * DEFAULT_RADIUS)
        if set(kwargs) <= {"clearance"} and np.isfinite(v).all() and np.isfinite(clearance) \
                and 0 <= clearance <= min(width, height) - _TOL and min(width, height) > 0:
            table = object.__new__(cls)  # counter-clockwise as listed: its area w * h > 0
            v.setflags(write=False)
            object.__setattr__(table, "vertices", v)
            object.__setattr__(table, "clearance", float(clearance))
            return table
        return cls(v, **kwargs)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge start and end points, each ``(V, 2)``."""
        return self.vertices, np.roll(self.vertices, -1, axis=0)

    @property
    def inward_normals(self) -> np.ndarray:
        """Unit normals pointing into the table, ``(V, 2)``."""
        a, b = self.edges
        d = b - a
        n = np.stack([-d[:, 1], d[:, 0]], axis=1)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def reflex(self) -> np.ndarray:
        """``(V,)`` bool: vertices whose interior angle exceeds 180 degrees (inward corners)."""
        cross, _ = self._turns()
        return cross < 0

    @property
    def touchable_corners(self) -> np.ndarray:
        """``(C, 2)``: the vertices a ball can touch -- reflex ones and (to rounding) straight
        ones; a convex corner cannot be touched, its two edges meet the ball first."""
        cross, scale = self._turns()
        return self.vertices[cross <= 1e-9 * scale]

    def _turns(self) -> tuple[np.ndarray, np.ndarray]:
        """Per vertex: the cross product of the incoming and outgoing edges, and the product of
        their lengths (its scale)."""
        v = self.vertices
        prev = v - np.roll(v, 1, axis=0)
        nxt = np.roll(v, -1, axis=0) - v
        cross = prev[:, 0] * nxt[:, 1] - prev[:, 1] * nxt[:, 0]
        return cross, np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1)

    @property
    def is_convex(self) -> bool:
        return not bool(self.reflex.any())

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding box ``(min_xy, max_xy)`` of the interior."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def area(self) -> float:
        return signed_area(self.vertices)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Inside test for points ``(..., 2)``."""
        return points_in_polygon(points, self.vertices)

    def distance_to_walls(self, points: np.ndarray) -> np.ndarray:
        """Distance from points ``(..., 2)`` to the nearest wall."""
        return distance_to_boundary(points, self.vertices)

    def check_clearance(self, clearance: float) -> None:
        """Raise ``ValueError`` if an edge or a corridor is shorter/narrower than ``clearance``."""
        a, b = self.edges
        lengths = np.linalg.norm(b - a, axis=1)
        n = self.n_vertices
        for i in np.flatnonzero(lengths < clearance - _TOL)[:1]:
            raise ValueError(
                f"table edge {i} is {lengths[i]:.3f} px long, too short for a ball "
                f"(needs >= {clearance:g} px)"
            )
        gap = segment_distances(a[:, None], b[:, None], a[None], b[None])  # (V, V)
        for i, j in np.argwhere((gap < clearance - _TOL) & _non_adjacent(n))[:1]:
            raise ValueError(
                f"table corridor between edges {i} and {j} is {gap[i, j]:.3f} px wide, too "
                f"narrow for a ball (needs >= {clearance:g} px)"
            )

    # -- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"vertices": self.vertices.tolist(), "clearance": self.clearance}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Table:
        if not isinstance(d, dict) or "vertices" not in d:
            raise ValueError("a table dict needs a 'vertices' list")
        clearance = d.get("clearance", 2 * DEFAULT_RADIUS)
        try:
            clearance = float(clearance)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"table clearance must be a number, got {str(clearance)[:40]}"
                             ) from None
        return cls(_as_float_array(d["vertices"], (2,), "table vertices"), clearance)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Table):
            return NotImplemented
        return self.clearance == other.clearance and np.array_equal(self.vertices, other.vertices)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class World:
    """One billiards world: a table, N balls and their appearance, initial velocities and forces.

    ``velocities`` are in px/frame before the push; ``forces`` (newtons) are applied at frame 0
    and add ``F / m`` to the velocity (see :meth:`initial_velocities`). Colours are RGB in [0, 1];
    the background is white.
    """

    table: Table
    positions: np.ndarray
    radii: np.ndarray | None = None
    masses: np.ndarray | None = None
    velocities: np.ndarray | None = None
    forces: np.ndarray | None = None
    ball_colors: np.ndarray | None = None
    wall_color: np.ndarray = field(default_factory=lambda: np.array([0.3, 0.3, 0.3]))

    def __post_init__(self) -> None:
        if not isinstance(self.table, Table):
            raise ValueError(f"world table must be a Table, got {type(self.table).__name__}")
        pos = _as_float_array(self.positions, (2,), "ball positions")
        n = len(pos)
        if not 1 <= n <= MAX_BALLS:
            raise ValueError(f"a world needs 1 to {MAX_BALLS} balls, got {n}")

        def per_ball(value, default, tail, name):
            if value is not None and not tail and np.ndim(value) == 0:  # one value for all
                value = np.full(n, value, dtype=np.float64)
            arr = _as_float_array(default if value is None else value, tail, name)
            if len(arr) != n:
                raise ValueError(f"{name} has {len(arr)} entries for {n} balls")
            return arr

        radii = per_ball(self.radii, np.full(n, DEFAULT_RADIUS), (), "ball radii")
        if np.any(radii <= 0):
            raise ValueError(f"ball radii must be > 0, got {radii.tolist()}")
        masses = per_ball(self.masses, mass_for_radius(radii), (), "ball masses")
        if np.any(masses <= 0):
            raise ValueError(f"ball masses must be > 0, got {masses.tolist()}")
        vel = per_ball(self.velocities, np.zeros((n, 2)), (2,), "ball velocities")
        forces = per_ball(self.forces, np.zeros((n, 2)), (2,), "ball forces")
        colors = per_ball(self.ball_colors, np.full((n, 3), 0.2), (3,), "ball colors")
        wall = np.asarray(self.wall_color, dtype=np.float64).reshape(-1)
        if wall.shape != (3,) or not np.all(np.isfinite(wall)):
            raise ValueError(f"wall color must be 3 finite numbers, got {self.wall_color!r}")
        if np.any(colors < 0) or np.any(colors > 1) or np.any(wall < 0) or np.any(wall > 1):
            raise ValueError("colors must lie in [0, 1]")
        for name, arr in [("positions", pos), ("radii", radii), ("masses", masses),
                          ("velocities", vel), ("forces", forces), ("ball_colors", colors),
                          ("wall_color", wall)]:
            arr = np.array(arr, dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        self._check_placement()

    def _check_placement(self) -> None:
        table = self.table
        diameter = 2 * float(self.radii.max())
        if diameter > table.clearance + _TOL:
            table.check_clearance(diameter)
        inside = table.contains(self.positions)
        wall_gap = table.distance_to_walls(self.positions) - self.radii
        scale = max(1.0, float(np.abs(table.vertices).max()))
        for i in range(self.n_balls):
            if not inside[i]:
                raise ValueError(f"ball {i} at {self.positions[i].tolist()} lies outside the table")
            if wall_gap[i] < -_TOL * scale:
                raise ValueError(
                    f"ball {i} overlaps a wall by {-wall_gap[i]:.6g} px "
                    f"(centre {self.positions[i].tolist()}, radius {self.radii[i]:g})"
                )
        for i in range(self.n_balls):
            for j in range(i + 1, self.n_balls):
                gap = np.linalg.norm(self.positions[i] - self.positions[j])
                gap -= self.radii[i] + self.radii[j]
                if gap < -_TOL * scale:
                    raise ValueError(f"balls {i} and {j} overlap by {-gap:.6g} px")

    @classmethod
    def _placed(cls, table: Table, positions: np.ndarray, radii: np.ndarray,
                forces: np.ndarray, ball_colors: np.ndarray, wall_color: np.ndarray) -> World:
        """A world at rest from :func:`cueball.families.sample_world`'s draws, built without
        re-validation: :func:`cueball.families.sample_positions` placed the balls clear of the
        walls and of each other and the other arrays are finite float64 of the right shapes by
        construction. Falls back to the checked constructor when the balls are wider than the
        table's clearance (then the table's corridors need checking). Equal to ``World(...)`` of
        the same arrays (tested). The arrays are taken, not copied (and made read-only): pass
        arrays no one else holds."""
        if 2 * float(radii.max()) > table.clearance + _TOL:
            return cls(table, positions, radii=radii, forces=forces, ball_colors=ball_colors,
                       wall_color=wall_color)
        new = object.__new__(cls)
        values = {"table": table, "positions": positions, "radii": radii,
                  "masses": mass_for_radius(radii), "velocities": np.zeros_like(positions),
                  "forces": forces, "ball_colors": ball_colors, "wall_color": wall_color}
        for name, value in values.items():
            if name != "table":  # the sampler's own fresh float64 arrays: no copy needed
                value = np.asarray(value, dtype=np.float64)
                value.setflags(write=False)
            object.__setattr__(new, name, value)
        return new

    @property
    def n_balls(self) -> int:
        return len(self.positions)

    def initial_velocities(self) -> np.ndarray:
        """``v_0`` before any collision: the velocities plus the pushes ``F / m`` (px/frame)."""
        return self.velocities + self.forces / self.masses[:, None]

    def replace(self, **changes) -> World:
        """A copy with some fields changed, validated again (a change of the forces or
        velocities only -- a push -- checks just the new arrays: nothing else can break)."""
        if changes and set(changes) <= {"velocities", "forces"}:  # the common case: a push
            new = object.__new__(World)
            for f in dataclasses.fields(self):
                object.__setattr__(new, f.name, getattr(self, f.name))
            for name, value in changes.items():  # None: the default, zero
                arr = _as_float_array(np.zeros((self.n_balls, 2)) if value is None else value,
                                      (2,), f"ball {name}")
                if len(arr) != self.n_balls:
                    raise ValueError(f"ball {name} has {len(arr)} entries for {self.n_balls} "
                                     "balls")
                arr.setflags(write=False)
                object.__setattr__(new, name, arr)
            return new
        return dataclasses.replace(self, **changes)

    # -- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "table": self.table.to_dict(),
            "positions": self.positions.tolist(),
            "radii": self.radii.tolist(),
            "masses": self.masses.tolist(),
            "velocities": self.velocities.tolist(),
            "forces": self.forces.tolist(),
            "ball_colors": self.ball_colors.tolist(),
            "wall_color": self.wall_color.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> World:
        if not isinstance(d, dict):
            raise ValueError(f"a world must be a JSON object, got {type(d).__name__}")
        missing = {"table", "positions"} - set(d)
        if missing:
            raise ValueError(f"world is missing {sorted(missing)}")
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"world has unknown fields {sorted(unknown)}")
        kwargs = {k: v for k, v in d.items() if k != "table"}
        return cls(table=Table.from_dict(d["table"]), **kwargs)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> World:
        from cueball.fileio import parse_json

        return cls.from_dict(parse_json(text, "the world"))

    @classmethod
    def load(cls, path: str | Path) -> World:
        path = Path(path)
        from cueball.fileio import read_json

        return cls.from_dict(read_json(path, "world file"))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, World):
            return NotImplemented
        return self.table == other.table and all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("positions", "radii", "masses", "velocities", "forces", "ball_colors",
                      "wall_color")
        )

    __hash__ = None  # type: ignore[assignment]

