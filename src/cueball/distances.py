"""The distance geometry behind every task's cost and score: closest approach along polylines
(frame by frame, and over the straight segments between frames) and imagined wall bounces.

An imagined rollout has no events, so the planner tells a bounce from the trajectory's shape
(:func:`bounces`); the simulator's scoring uses its events instead. Both then measure distances
with :func:`closest_approach`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cueball.physics import pack
from cueball.world import World

__all__ = ["after_bounce", "bounces", "closest_approach", "walls_of"]


def closest_approach(rel: np.ndarray, time_weight: float = 0.0, t0: int = 0) -> np.ndarray:
    """Smallest distance to the origin of the polylines ``rel`` ``(P, T+1, 2)`` (positions
    relative to the target, frame by frame), over the straight segments between frames.

    With ``time_weight`` ``w`` > 0 (px per frame), the smallest ``distance + w * t`` over the
    frames and each segment's closest point, ``t`` its (fractional) frame: an early approach
    beats an equally close later one; ``rel[:, 0]`` is frame ``t0``. Frames that are not finite
    (a diverged imagination, or frames that do not count) are passed over; a polyline with none
    finite gets NaN."""
    a, b = rel[:, :-1], rel[:, 1:]  # (P, T, 2)
    d = b - a
    dd = np.maximum((d * d).sum(-1), 1e-300)
    s = np.clip(-(a * d).sum(-1) / dd, 0.0, 1.0)
    near = a + s[..., None] * d
    at_frames = np.linalg.norm(rel, axis=-1)  # (P, T+1)
    if time_weight:
        at_frames = at_frames + time_weight * np.arange(t0, t0 + rel.shape[1])
    best = np.fmin.reduce(at_frames, axis=1)  # fmin: NaN only where every value is NaN
    if rel.shape[1] == 1:
        return best
    seg = np.linalg.norm(near, axis=-1)  # (P, T)
    if time_weight:
        seg = seg + time_weight * (np.arange(t0, t0 + rel.shape[1] - 1) + s)
    return np.fmin(np.fmin.reduce(seg, axis=1), best)


def walls_of(worlds: Sequence[World], counts: Sequence[int]) -> dict:
    """Each world's walls (edges and touchable corners, :func:`cueball.physics.pack`'s arrays),
    repeated over its ``counts[i]`` rows: ``(R, V, ...)`` arrays."""
    packed = pack(list(worlds))
    idx = np.repeat(np.arange(len(worlds)), counts)
    return {k: getattr(packed, k)[idx] for k in ("edge_start", "edge_dir", "edge_len",
                                                  "edge_normal", "edge_mask", "corners",
                                                  "corner_mask")}


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def bounces(path: np.ndarray, walls: dict, radius: np.ndarray,
            push: np.ndarray | None = None) -> np.ndarray:
    """``(R, T + 1)`` bool: the ball of ``path`` ``(R, T + 1, 2)`` turns off a wall at frame t --
    for some edge or touchable corner within reach of it (radius + the two displacements), the
    displacement into the wall ``u_t`` is followed by one not into it ``u_{t+1}``. How the
    planner tells an imagined bounce (an imagined rollout has no events). ``push`` ``(R, 2)``
    px/frame, the velocity the push gives, stands in for ``u_0`` so that a bounce within the
    first frame is seen too; without it frame 0 is never one. Frame T never is (it lacks
    ``u_{T+1}``), nor is a NaN frame."""
    d = path[:, 1:] - path[:, :-1]  # (R, T, 2): u_1 .. u_T
    lo = 1
    if push is not None:
        d, lo = np.concatenate([push[:, None], d], 1), 0  # u_0 .. u_T
    d_in, d_out = d[:, :-1, None], d[:, 1:, None]  # (R, T-lo, 1, 2): u_t, u_{t+1}
    p = path[:, lo:-1, None]  # (R, T-lo, 1, 2): frames lo .. T-1
    reach = (radius[:, None] + np.hypot(d_in[..., 0, 0], d_in[..., 0, 1])
             + np.hypot(d_out[..., 0, 0], d_out[..., 0, 1]))[..., None]  # (R, T-lo, 1)
    start, along = walls["edge_start"][:, None], walls["edge_dir"][:, None]  # (R, 1, V, 2)
    rel = p - start  # (R, T-lo, V, 2)
    s = np.clip(_dot(rel, along), 0.0, walls["edge_len"][:, None])
    off = rel - s[..., None] * along
    n = walls["edge_normal"][:, None]
    turn = ((_dot(d_in, n) < 0) & (_dot(d_out, n) >= 0)
            & (np.hypot(off[..., 0], off[..., 1]) <= reach) & walls["edge_mask"][:, None])
    out = np.zeros(path.shape[:2], bool)
    out[:, lo:-1] = turn.any(-1)
    if walls["corner_mask"].any():
        # A corner's normal turns with the ball: taken at frame t and at t + 1 (a glancing
        # bounce can look "into" at one and "not into" at the other across the same frames).
        for q in (p, path[:, lo + 1:, None]):
            rel = q - walls["corners"][:, None]  # (R, T-lo, C, 2)
            dist = np.hypot(rel[..., 0], rel[..., 1])
            n = rel / np.maximum(dist, 1e-12)[..., None]
            turn = ((_dot(d_in, n) < 0) & (_dot(d_out, n) >= 0) & (dist <= reach)
                    & walls["corner_mask"][:, None])
            out[:, lo:-1] |= turn.any(-1)
    return out


def after_bounce(path: np.ndarray, walls: dict, radius: np.ndarray,
                 push: np.ndarray | None = None) -> np.ndarray:
    """``(R,)``: the first frame after the first imagined bounce (T + 1 where there is none)."""
    b = bounces(path, walls, radius, push)
    return np.where(b.any(1), b.argmax(1) + 1, path.shape[1])
