"""Rows grouped into worlds: which world each (world, ball) row of a batch belongs to and what
IOC's interaction module sees of the ball (:class:`Group`), for training and inference alike."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["Group"]


@dataclass(frozen=True)
class Group:
    """Which world each of M (world, ball) rows belongs to, and what the interaction module
    sees of the ball: rows ``index`` ``(M,)`` are slots ``world * n_balls + ball`` of a
    ``(n_worlds, n_balls)`` grid, ``real`` ``(M,)`` says which rows are balls (padded rows
    neither send nor receive messages); per row and step the ball's glimpse centre ``centers``
    ``(M, W, 2)`` px, its displacement since the step before ``displacements`` ``(M, W, 2)``
    px/frame (zero at a window's first frame) and its radius ``radii`` ``(M,)`` px; the
    worlds' tables ``tables`` ``(n_worlds, V, 2)`` px with ``table_mask`` ``(n_worlds, V)``
    (needed only by a model that follows courses through a cushion); ``before`` ``(M, W, 2)``
    the motion it left the step before each with, that step's displacement plus its push's
    ``F / m`` (zero where none was seen; None: not known, and no ball counts as steady,
    ``RelationConfig.steady``)."""

    index: torch.Tensor
    n_worlds: int
    n_balls: int
    centers: torch.Tensor
    displacements: torch.Tensor
    radii: torch.Tensor
    real: torch.Tensor
    tables: torch.Tensor | None = None
    table_mask: torch.Tensor | None = None
    before: torch.Tensor | None = None

    @staticmethod
    def world_tables(worlds: torch.Tensor, n_worlds: int, vertices: torch.Tensor,
                     mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per world the table of its rows: ``worlds`` ``(M,)``, the rows' tables ``vertices``
        ``(M, V, 2)`` and ``mask`` ``(M, V)`` (every row of a world has the same) ->
        ``(n_worlds, V, 2)``, ``(n_worlds, V)``."""
        tables = vertices.new_zeros((n_worlds, *vertices.shape[1:]))
        table_mask = mask.new_zeros((n_worlds, mask.shape[1]))
        tables[worlds], table_mask[worlds] = vertices, mask
        return tables, table_mask

    def grid(self, x: torch.Tensor) -> torch.Tensor:
        """Rows ``(M, ...)`` -> ``(n_worlds, n_balls, ...)``, zeros in empty slots."""
        out = x.new_zeros((self.n_worlds * self.n_balls, *x.shape[1:]))
        out[self.index] = x
        return out.view(self.n_worlds, self.n_balls, *x.shape[1:])

    def rows(self, g: torch.Tensor) -> torch.Tensor:
        """``(n_worlds, n_balls, ...)`` -> rows ``(M, ...)``."""
        return g.flatten(0, 1)[self.index]

    def links(self) -> torch.Tensor:
        """``(n_worlds, n_balls, n_balls)`` bool: the pairs of two different real balls of a
        world."""
        real = self.grid(self.real)  # (B, N)
        eye = torch.eye(self.n_balls, dtype=torch.bool, device=real.device)
        return real[:, :, None] & real[:, None, :] & ~eye
