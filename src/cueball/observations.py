"""What an agent sees of a planning trial: the observations of :mod:`cueball.env`, drawn by
the one renderer (``"pixels"``) or read off the world (``"state"``, ``"vector"``).

The single and the vector environment both observe through :func:`observe_trials`, so the two
cannot disagree; ``render()`` draws through :func:`draw_state`.

``"vector"`` is one flat float32 vector per trial, normalised for an MLP policy and running
normalisers (stable-baselines3's ``MlpPolicy``, ``VecNormalize``) with no wrapper. Lengths are
in units of ``s``, half the larger side of the table's bounding box, about its centre ``c``;
velocities in units of :data:`FAST` (twice the fastest push's speed); angles in the action's own
unit, ``angle / pi`` (x right, y down). For ``N`` balls its :func:`vector_size` ``= 51 + 9 N``
entries are, in order:

- ``(target - c) / s`` (2) and the table's size ``s / SIDE_REF`` (1);
- per ball: ``(position - c) / s`` (2), ``velocity / FAST`` (2), ``(target - position) / s``
  (2), the bearing of the target from the ball, ``atan2(dy, dx) / pi`` (1) -- a reach push
  straight at the target is this number -- its distance ``/ (2 sqrt(2) s)`` (1), and
  ``radius / s`` (1);
- the table's vertices ``(v - c) / s`` (``MAX_VERTICES x 2``, counter-clockwise, zero-padded)
  and their mask (``MAX_VERTICES``, 1.0 for a vertex).

Every entry lies in [-2, 2] (:data:`VECTOR_BOUND`) for every sampled family.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from cueball.batch import WorldBatch
from cueball.families import FORCE_RANGE, SIDE_RANGES
from cueball.tasks import TASKS, Trial
from cueball.world import DEFAULT_RADIUS, World, mass_for_radius

if TYPE_CHECKING:
    import torch

__all__ = ["bounding_boxes", "draw_state", "FAST", "MAX_VERTICES", "OBS_KINDS", "observe",
           "observe_trials", "SIDE_REF", "table_arrays", "table_layers", "target_points",
           "VECTOR_BOUND", "vector_observation", "vector_size", "views"]

OBS_KINDS = ("pixels", "state", "vector")
MAX_VERTICES = 16
"""Table vertices a ``"state"`` or ``"vector"`` observation holds (every sampled family has
fewer)."""
FAST = 2.0 * FORCE_RANGE[1] / float(mass_for_radius(DEFAULT_RADIUS))
"""px per frame: twice the fastest push's speed (a collision of equal balls gives at most
sqrt(2) times it)."""
SIDE_REF = max(hi for _, hi in SIDE_RANGES.values())
"""px: the largest side a sampled family draws (the vector's table-size unit)."""
VECTOR_BOUND = 2.0
"""Every entry of a ``"vector"`` observation lies in [-VECTOR_BOUND, VECTOR_BOUND]."""


def vector_size(balls: int) -> int:
    """Entries of a ``"vector"`` observation of ``balls`` balls."""
    return 3 + 9 * balls + 3 * MAX_VERTICES


def table_arrays(trials: Sequence[Trial]) -> tuple[np.ndarray, np.ndarray]:
    """The trials' table vertices ``(B, MAX_VERTICES, 2)`` float32 (zero-padded) and their mask
    ``(B, MAX_VERTICES)`` bool."""
    table = np.zeros((len(trials), MAX_VERTICES, 2), np.float32)
    mask = np.zeros((len(trials), MAX_VERTICES), bool)
    for i, t in enumerate(trials):
        v = t.world.table.vertices
        if len(v) > MAX_VERTICES:
            raise ValueError(f"a table of {len(v)} vertices; the observation holds "
                             f"{MAX_VERTICES}")
        table[i, : len(v)], mask[i, : len(v)] = v, True
    return table, mask


def vector_observation(trials: Sequence[Trial], positions: np.ndarray, velocities: np.ndarray,
                       targets: np.ndarray) -> np.ndarray:
    """The ``"vector"`` observation (module docstring) of B trials with balls at ``positions``
    / ``velocities`` ``(B, N, 2)`` and task targets ``(B, 2)``: ``(B, 51 + 9 N)`` float32."""
    table, mask = table_arrays(trials)
    table, m = table.astype(np.float64), mask[..., None]
    lo, hi = bounding_boxes(table, mask)  # (B, 2) each
    c = (lo + hi) / 2  # (B, 2)
    s = (hi - lo).max(1)[:, None] / 2  # (B, 1)
    n = positions.shape[1]
    radii = np.stack([t.world.radii[:n] for t in trials])  # (B, N)
    rel = (targets[:, None] - positions) / s[:, None]  # (B, N, 2)
    per_ball = np.concatenate([
        (positions - c[:, None]) / s[:, None], velocities / FAST, rel,
        (np.arctan2(rel[..., 1], rel[..., 0]) / np.pi)[..., None],
        (np.hypot(rel[..., 0], rel[..., 1]) / (2 * np.sqrt(2)))[..., None],
        (radii / s)[..., None]], -1)  # (B, N, 9)
    vertices = np.where(m, (table - c[:, None]) / s[:, None], 0.0)  # (B, V, 2)
    out = np.concatenate([(targets - c) / s, s / SIDE_REF, per_ball.reshape(len(trials), -1),
                          vertices.reshape(len(trials), -1), mask.astype(np.float64)], 1)
    return out.astype(np.float32)


def draw_state(world: World, positions: np.ndarray, px: int, trail: np.ndarray | None = None
               ) -> np.ndarray:
    """``world`` with its balls at ``positions`` ``(N, 2)``, its table's bounding square fitted
    to a ``(px, px, 3)`` uint8 image, with ``trail`` ``(T, N, 2)`` if given (what ``render()``
    shows)."""
    import torch

    from cueball.render import render_frames, to_uint8
    from cueball.scene import Scene

    origin, side = views(WorldBatch.of([world]))
    scene = Scene.from_worlds([world], positions=np.asarray(positions)[None])
    kw = {}
    if trail is not None:
        kw = {"trails": torch.as_tensor(np.transpose(trail, (1, 0, 2))[None]),
              "trail_alpha": torch.full((1, trail.shape[1], trail.shape[0]), 0.6,
                                        dtype=torch.float64)}
    img = render_frames(scene, side[0] / px, origin=origin[0], size=(side[0], side[0]), **kw)
    return to_uint8(img[:, :, :px, :px])[0]


def bounding_boxes(vertices: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The low and high corners ``(B, 2)`` of B tables' padded ``vertices`` ``(B, V, 2)``
    (``mask`` ``(B, V)``: the real ones)."""
    m = mask[..., None]
    return np.where(m, vertices, np.inf).min(1), np.where(m, vertices, -np.inf).max(1)


def views(batch: WorldBatch) -> tuple[np.ndarray, np.ndarray]:
    """Per world of a :class:`cueball.batch.WorldBatch`: the top-left corner ``(B, 2)`` and side
    ``(B,)`` (world px) of the square its table is fitted into."""
    lo, hi = bounding_boxes(batch.vertices, batch.vertex_mask)
    side = (hi - lo).max(1) * 1.04 + 8.0  # (B,)
    return (lo + hi) / 2 - side[:, None] / 2, side


def _scaled_scene(worlds, positions: np.ndarray | None, px: int):
    """The renderer's scene of B worlds (or their WorldBatch) scaled into ``px``-pixel images
    (tables of any size share one batch), balls at ``positions`` ``(B, N, 2)`` (None: no
    balls, the table layer), and each world's view ``(origin (B, 2), side (B,))``."""
    import dataclasses

    from cueball.scene import Scene

    batch = worlds if isinstance(worlds, WorldBatch) else WorldBatch.of(worlds)
    origin, side = views(batch)
    k = (px / side)[:, None, None]  # world px -> image px, per world
    balls = batch.ball_mask if positions is not None else np.zeros_like(batch.ball_mask)
    pos = np.zeros_like(batch.positions)
    if positions is not None:
        pos[:, : positions.shape[1]] = positions
    scaled = dataclasses.replace(
        batch, vertices=np.where(batch.vertex_mask[..., None],
                                 (batch.vertices - origin[:, None]) * k, 0.0),
        positions=np.where(balls[..., None], (pos - origin[:, None]) * k, 0.0),
        radii=np.where(balls, batch.radii * k[..., 0], 1.0), ball_mask=balls)
    return Scene.from_batch(scaled), origin, side


def table_layers(worlds: Sequence[World] | WorldBatch, px: int) -> torch.Tensor:
    """The tables of B worlds (or their WorldBatch) as :func:`observe` draws them, without
    balls: ``(B, 3, px, px)`` float, for ``observe(..., layer=)`` to draw balls over (a table is
    drawn once per episode, not once per observation)."""
    from cueball.render import render_frames

    scene, _, _ = _scaled_scene(worlds, None, px)
    return render_frames(scene, 1.0, origin=np.zeros(2), size=(px, px))


def observe(worlds: Sequence[World] | WorldBatch, positions: np.ndarray, targets: np.ndarray,
            px: int, layer: torch.Tensor | None = None, overwrite_layer: bool = False) -> dict:
    """Observations of B worlds (or their WorldBatch) with balls at ``positions`` ``(B, N,
    2)``: ``frame`` ``(B, px, px, 3)`` uint8 -- each table fitted into the image, drawn in one
    renderer call (over ``layer``, the worlds' :func:`table_layers`, when given: the same
    image; drawn into ``layer`` itself with ``overwrite_layer``) -- and ``target`` ``(B, 2)``
    in [0, 1]^2. The single and the vector environment both observe through this."""
    from cueball.render import render_frames, to_uint8

    scene, origin, side = _scaled_scene(worlds, positions, px)
    img = render_frames(scene, 1.0, origin=np.zeros(2), size=(px, px), background=layer,
                        overwrite_background=overwrite_layer)
    frames = to_uint8(img, overwrite=True)  # img is new, or the layer given up: ours to reuse
    target = np.clip((targets - origin) / side[:, None], 0.0, 1.0).astype(np.float32)
    return {"frame": frames, "target": target}


def target_points(task: str, trials: Sequence[Trial], positions: np.ndarray) -> np.ndarray:
    """Per trial ``(B, 2)``: the point the task marks (:meth:`cueball.tasks.Task.target_point`)
    with the balls at ``positions``."""
    spec = TASKS[task]
    return np.stack([spec.target_point(t, positions[i]) for i, t in enumerate(trials)])


def observe_trials(task: str, trials: Sequence[Trial], positions: np.ndarray,
                   velocities: np.ndarray, obs: str, px: int, before: bool = True,
                   layer: torch.Tensor | None = None, batch: WorldBatch | None = None,
                   overwrite_layer: bool = False) -> dict | np.ndarray:
    """Batched observations of ``task``'s trials with balls at ``positions`` / ``velocities``
    ``(B, N, 2)`` (see the module docstring): a dict of arrays, for ``"vector"`` one array.
    ``frames_before`` (a task that observes frames before the push: intercept) are those frames
    when ``before``, else (an episode's last observation) the current frame repeated.
    ``layer``: the trials' :func:`table_layers` (pixels only), to draw the balls over;
    ``batch``: their worlds' :class:`cueball.batch.WorldBatch`, if made already;
    ``overwrite_layer``: draw into ``layer`` (when it is not needed again)."""
    targets = target_points(task, trials, positions)
    if obs == "state":
        table, mask = table_arrays(trials)
        n = positions.shape[1]
        return {"positions": positions.astype(np.float32),
                "velocities": velocities.astype(np.float32),
                "radii": np.stack([t.world.radii[:n] for t in trials]).astype(np.float32),
                "table": table, "table_mask": mask.astype(np.int8),
                "target": targets.astype(np.float32)}
    if obs == "vector":
        return vector_observation(trials, positions, velocities, targets)
    worlds = [t.world for t in trials]
    out = observe(batch if batch is not None else worlds, positions, targets, px, layer,
                  overwrite_layer and layer is not None)
    k = len(trials[0].past) - 1
    if k > 0:  # frames observed before the push (intercept)
        if before:
            past = np.concatenate([t.past[:k] for t in trials])  # (B * k, N, 2)
            frames = observe([w for w in worlds for _ in range(k)], past,
                             np.repeat(targets, k, axis=0), px,
                             None if layer is None else layer.repeat_interleave(k, 0))["frame"]
            out["frames_before"] = frames.reshape(len(trials), k, *frames.shape[1:])
        else:
            out["frames_before"] = np.repeat(out["frame"][:, None], k, 1)
    return out
