"""One batch of worlds, padded to common ball and vertex counts: what the simulator packs, the
renderer draws (:meth:`cueball.scene.Scene.from_batch`) and the predictors step, built from a
list of worlds in one place."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import numpy as np

from cueball.world import World

__all__ = ["Rows", "WorldBatch", "world_list"]

_RowsT = TypeVar("_RowsT", bound="Rows")


def world_list(worlds: Sequence[World], who: str = "") -> list[World]:
    """``worlds`` as a list, checked: at least one, each a :class:`World` (``who`` names the
    caller in the error)."""
    worlds = list(worlds)
    if not worlds:
        raise ValueError(f"{who + ' ' if who else ''}need{'s' if who else ''} at least one "
                         "world")
    for i, w in enumerate(worlds):
        if not isinstance(w, World):
            raise ValueError(f"item {i} is a {type(w).__name__}, not a World")
    return worlds


class Rows:
    """What every per-world batch shares (a dataclass whose fields, numpy arrays or torch
    tensors, all lead with the B worlds and that has ``positions`` ``(B, N, 2)``): its sizes and
    a selection of worlds."""

    @property
    def n_worlds(self) -> int:
        return self.positions.shape[0]

    @property
    def n_balls(self) -> int:
        return self.positions.shape[1]

    def take(self: _RowsT, rows: Any) -> _RowsT:
        """Worlds ``rows`` (indices or a boolean mask over the B worlds, indexing every field)
        only."""
        return type(self)(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


@dataclass(frozen=True)
class WorldBatch(Rows):
    """B worlds as numpy arrays padded to the largest ball count N and vertex count V. Valid
    balls and vertices come first in each row; padding: positions, velocities and forces 0,
    radii and masses 1, colours white, masks False."""

    vertices: np.ndarray  # (B, V, 2) px
    vertex_mask: np.ndarray  # (B, V) bool
    positions: np.ndarray  # (B, N, 2) px
    velocities: np.ndarray  # (B, N, 2) px/frame, before the pushes
    forces: np.ndarray  # (B, N, 2) N
    radii: np.ndarray  # (B, N) px
    masses: np.ndarray  # (B, N) kg
    ball_mask: np.ndarray  # (B, N) bool
    ball_colors: np.ndarray  # (B, N, 3) RGB in [0, 1]
    wall_color: np.ndarray  # (B, 3) RGB in [0, 1]

    @classmethod
    def of(cls, worlds: Sequence[World]) -> WorldBatch:
        """Pad ``worlds`` (any ball and vertex counts); a ``ValueError`` for an empty list or an
        item that is not a World."""
        worlds = world_list(worlds)
        b = len(worlds)
        n = max(w.n_balls for w in worlds)
        nv = max(w.table.n_vertices for w in worlds)
        if all(w.n_balls == n and w.table.n_vertices == nv for w in worlds):
            # No padding (the common case: one family and ball count): stack each field.
            def stack(name):
                return np.stack([getattr(w, name) for w in worlds])

            return cls(vertices=np.stack([w.table.vertices for w in worlds]),
                       vertex_mask=np.ones((b, nv), bool), positions=stack("positions"),
                       velocities=stack("velocities"), forces=stack("forces"),
                       radii=stack("radii"), masses=stack("masses"),
                       ball_mask=np.ones((b, n), bool), ball_colors=stack("ball_colors"),
                       wall_color=stack("wall_color"))
        out = cls(vertices=np.zeros((b, nv, 2)), vertex_mask=np.zeros((b, nv), bool),
                  positions=np.zeros((b, n, 2)), velocities=np.zeros((b, n, 2)),
                  forces=np.zeros((b, n, 2)), radii=np.ones((b, n)), masses=np.ones((b, n)),
                  ball_mask=np.zeros((b, n), bool), ball_colors=np.ones((b, n, 3)),
                  wall_color=np.zeros((b, 3)))
        for i, w in enumerate(worlds):
            k, v = w.n_balls, w.table.n_vertices
            out.vertices[i, :v], out.vertex_mask[i, :v] = w.table.vertices, True
            out.positions[i, :k], out.velocities[i, :k] = w.positions, w.velocities
            out.forces[i, :k], out.radii[i, :k], out.masses[i, :k] = w.forces, w.radii, w.masses
            out.ball_mask[i, :k], out.ball_colors[i, :k] = True, w.ball_colors
            out.wall_color[i] = w.wall_color
        return out

    @property
    def initial_velocities(self) -> np.ndarray:
        """``(B, N, 2)``: the velocities plus the pushes ``F / m`` (0 in padding)."""
        return self.velocities + self.forces / self.masses[..., None]

    @property
    def centers(self) -> np.ndarray:
        """``(B, 2)``: each table's bounding-box centre (where an FC frame is centred)."""
        big = np.where(self.vertex_mask[..., None], self.vertices, np.inf)
        small = np.where(self.vertex_mask[..., None], self.vertices, -np.inf)
        return (big.min(axis=1) + small.max(axis=1)) / 2
