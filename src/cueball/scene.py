"""What the renderer draws: :class:`Scene`, a batch of worlds as padded tensors on one device and
of one float dtype, made from worlds or a :class:`cueball.batch.WorldBatch` (its constructors,
the scenes derived from it and its geometry). :mod:`cueball.render` draws it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from cueball.batch import Rows, WorldBatch
from cueball.world import World

__all__ = ["SCENE_FIELDS", "Scene", "TensorLike", "edge_ends", "to_tensor"]

TensorLike = torch.Tensor | npt.ArrayLike
"""What :func:`to_tensor` converts: a tensor, a numpy array, or what ``numpy.array`` takes (a
nested sequence of numbers, a number)."""
_FAR = 1e18
"""Masked edges are moved this far away (world px), so they are never the nearest."""


@dataclass(frozen=True, eq=False)
class Scene(Rows):
    """A batch of B worlds as padded tensors, all on one device and of one float dtype.

    Valid vertices and balls come first in each row; masked slots never affect an image.
    Vertices follow :class:`cueball.world.Table` (interior left of each edge, y down).
    ``n_worlds`` and ``n_balls`` (padded: the largest in the batch) come from
    :class:`cueball.batch.Rows`.
    """

    vertices: torch.Tensor  # (B, V, 2) world px
    vertex_mask: torch.Tensor  # (B, V) bool, a prefix of each row
    positions: torch.Tensor  # (B, N, 2) ball centres, world px
    radii: torch.Tensor  # (B, N)
    ball_mask: torch.Tensor  # (B, N) bool
    ball_colors: torch.Tensor  # (B, N, 3) RGB in [0, 1]
    wall_color: torch.Tensor  # (B, 3) RGB in [0, 1]

    @classmethod
    def from_worlds(cls, worlds: Sequence[World], positions: TensorLike | None = None, *,
                    device: str | torch.device | None = None,
                    dtype: torch.dtype = torch.float32) -> Scene:
        """Pack worlds (which may differ in vertex and ball counts) into one padded batch
        (:class:`cueball.batch.WorldBatch`, then :meth:`from_batch`).

        ``positions`` optionally replaces the balls' positions, e.g. by a simulated frame: an
        array or tensor ``(B, N', 2)`` with ``N' >= max n_balls`` (world ``b`` uses its first
        ``n_balls`` rows), or a sequence of ``(n_balls, 2)`` arrays.
        """
        worlds = list(worlds)
        if not worlds:
            raise ValueError("Scene.from_worlds needs at least one world")
        return cls.from_batch(WorldBatch.of(worlds), positions, device=device, dtype=dtype)

    @classmethod
    def from_batch(cls, batch: WorldBatch, positions: TensorLike | None = None, *,
                   device: str | torch.device | None = None,
                   dtype: torch.dtype | None = None) -> Scene:
        """The scene of a :class:`cueball.batch.WorldBatch` (float32 unless ``dtype``)."""
        dtype = torch.float32 if dtype is None else dtype
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise ValueError(f"dtype must be a torch floating dtype, got {dtype!r}")
        if torch.finfo(dtype).max < 1e37:
            raise ValueError(f"dtype {dtype} has too small a range for world coordinates")

        def put(x):
            return to_tensor(x, device, dtype if x.dtype != bool else torch.bool)

        scene = cls(put(batch.vertices), put(batch.vertex_mask), put(batch.positions),
                    put(batch.radii), put(batch.ball_mask), put(batch.ball_colors),
                    put(batch.wall_color))
        if positions is not None:
            counts = batch.ball_mask.sum(axis=1)
            scene = scene.with_positions(_pad_positions(positions, counts, scene))
        return scene

    # -- properties -------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.vertices.device

    @property
    def dtype(self) -> torch.dtype:
        return self.vertices.dtype

    # -- derived scenes ---------------------------------------------------------------------
    def to(self, device: str | torch.device | None = None,
           dtype: torch.dtype | None = None) -> Scene:
        """The same scene on another device and/or float dtype."""

        def move(x):
            return x.to(device=device, dtype=dtype if x.is_floating_point() else None)

        return Scene(*(move(getattr(self, f)) for f in SCENE_FIELDS))

    def with_positions(self, positions: TensorLike) -> Scene:
        """The same worlds with balls at ``positions`` ``(B, N, 2)`` (e.g. one simulated frame)."""
        p = to_tensor(positions, self.device, self.dtype)
        if p.shape != self.positions.shape:
            raise ValueError(f"positions must have shape {tuple(self.positions.shape)}, "
                             f"got {tuple(p.shape)}")
        return Scene(self.vertices, self.vertex_mask, p, self.radii, self.ball_mask,
                     self.ball_colors, self.wall_color)

    def take(self, index: TensorLike) -> Scene:
        """Select (or repeat) batch items: ``index`` ``(M,)`` of ints -> a scene of M items."""
        return super().take(to_tensor(index, self.device, torch.long))

    def frames(self, positions: TensorLike) -> Scene:
        """Every frame of B trajectories at once: ``positions`` ``(B, T, N, 2)`` -> a scene of
        ``B * T`` items, item ``b * T + t`` being world ``b`` at frame ``t``."""
        p = to_tensor(positions, self.device, self.dtype)
        n_b, n_n = self.n_worlds, self.n_balls
        if p.ndim != 4 or p.shape[0] != n_b or p.shape[2:] != (n_n, 2):
            raise ValueError(f"positions must have shape ({n_b}, T, {n_n}, 2), "
                             f"got {tuple(p.shape)}")
        t = p.shape[1]
        idx = torch.arange(n_b, device=self.device).repeat_interleave(t)
        return self.take(idx).with_positions(p.reshape(n_b * t, n_n, 2))

    def per_item(self, x: TensorLike, name: str) -> torch.Tensor:
        """A point ``(2,)`` or per-item points ``(B, 2)`` (``name`` in the error) as a
        ``(B, 2)`` tensor on the scene's device, of its dtype."""
        t = to_tensor(x, self.device, self.dtype)
        if t.shape == (2,):
            t = t.expand(self.n_worlds, 2)
        if t.shape != (self.n_worlds, 2):
            raise ValueError(f"{name} must have shape (2,) or ({self.n_worlds}, 2)")
        return t

    # -- geometry ---------------------------------------------------------------------------
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Union bounding box ``(min_xy, max_xy)`` of all tables' interiors (float64 numpy)."""
        v = self.vertices.detach().to("cpu", torch.float64).numpy()
        m = self.vertex_mask.cpu().numpy()
        pts = v[m]
        return pts.min(axis=0), pts.max(axis=0)

    def edges(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Edge starts and ends ``(B, V, 2)``: edge i joins vertex i to the next valid vertex;
        masked edges are degenerate and far away (never nearest, never crossed)."""
        ends = edge_ends(self.vertices, self.vertex_mask)
        far = torch.full_like(self.vertices, _FAR)
        valid = self.vertex_mask[..., None]
        return torch.where(valid, self.vertices, far), torch.where(valid, ends, far)

    def sorted_edges(self) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`edges` reordered per item with axis-aligned ones first (so that whole edge
        slots of a chunk of images can take the renderer's separable fast path); order does not
        change an image."""
        a, b = self.edges()
        d = b - a
        oblique = (d[..., 0] != 0) & (d[..., 1] != 0)  # (B, V)
        order = torch.argsort(oblique.to(torch.int8), dim=1, stable=True)[..., None]
        order = order.expand(-1, -1, 2)
        return torch.gather(a, 1, order), torch.gather(b, 1, order)


def edge_ends(vertices: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(B, V, 2)``: for tables ``vertices`` ``(B, V, 2)`` with ``mask`` ``(B, V)`` (valid
    vertices first), the end of edge i -- the next valid vertex, the first after the last."""
    n_v = vertices.shape[1]
    count = mask.sum(1, keepdim=True)  # (B, 1)
    idx = torch.arange(n_v, device=vertices.device).expand(vertices.shape[0], n_v)
    nxt = torch.where(idx + 1 < count, idx + 1, 0)  # (B, V)
    return torch.gather(vertices, 1, nxt[..., None].expand(-1, -1, 2))


SCENE_FIELDS = ("vertices", "vertex_mask", "positions", "radii", "ball_mask", "ball_colors",
                "wall_color")
"""A :class:`Scene`'s tensors, in order."""


def _pad_positions(positions, counts, scene: Scene) -> torch.Tensor:
    """Positions given per world or as one array, as a ``(B, N, 2)`` tensor (padding kept)."""
    n_b, n_n = scene.n_worlds, scene.n_balls
    if isinstance(positions, torch.Tensor) or (
        isinstance(positions, np.ndarray) and positions.dtype != object
    ):
        p = to_tensor(positions, scene.device, scene.dtype)
        if p.ndim != 3 or p.shape[0] != n_b or p.shape[1] < n_n or p.shape[2] != 2:
            raise ValueError(f"positions must have shape ({n_b}, >={n_n}, 2), "
                             f"got {tuple(p.shape)}")
        return torch.where(scene.ball_mask[..., None], p[:, :n_n], scene.positions)
    if len(positions) != n_b:
        raise ValueError(f"got positions for {len(positions)} worlds, expected {n_b}")
    out = scene.positions.detach().to("cpu", torch.float64).numpy().copy()
    for i, (k, p) in enumerate(zip(counts, positions, strict=True)):
        p = np.asarray(p, dtype=np.float64)
        if p.shape != (int(k), 2):
            raise ValueError(f"positions[{i}] must have shape ({int(k)}, 2), got {p.shape}")
        out[i, : int(k)] = p
    return to_tensor(out, scene.device, scene.dtype)


def to_tensor(x: TensorLike, device: str | torch.device | None,
              dtype: torch.dtype) -> torch.Tensor:
    """``x`` (tensor, array or nested sequence) as a tensor on ``device`` of ``dtype``."""
    if not isinstance(x, torch.Tensor):
        x = torch.from_numpy(np.array(x))  # a copy: world arrays are read-only
    return x.to(device=device, dtype=dtype)
