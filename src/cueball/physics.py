"""The exact, batched, event-driven billiards simulator (the physics contract: docs/physics.md).

Balls move in straight lines between collisions. Instead of stepping frames, each world jumps
from one collision to the next at its exact time of impact (ball-edge, ball-vertex, ball-ball),
so nothing tunnels at any speed and any number of collisions can happen within a frame. All worlds
of a batch advance together in one vectorised loop whose length is the largest number of
collisions in any world; a world leaves the active set once it has no collision left before the
end. Positions at integer frames are filled in afterwards from the recorded straight segments.

Friction is linear drag with one coefficient for all balls: velocities decay by ``(1 - friction)``
per frame. Under a common drag, trajectories are straight lines in the warped time
``s(t) = (1 - exp(-k t)) / k`` (``k = -log(1 - friction)``), so the very same exact event search
runs in ``s`` and friction stays exact too.

Dot products are written out component by component (never BLAS), so a world's result does not
depend on what else is in its batch: a batched run equals one-world-at-a-time runs bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from cueball.batch import Rows, WorldBatch
from cueball.world import World

__all__ = ["APPROACH_EPS", "MAX_FRAMES", "NEAR_COLLISION_WINDOW", "TOUCH_TOL", "PackedWorlds",
           "PhysicsConfig", "Rollout", "SimulationError", "check_force_range", "kinetic_energy",
           "momentum", "near_collision_mask", "pack", "simulate", "simulate_packed"]

TOUCH_TOL = 1e-6
"""px. A contact this close and approaching counts as happening now (absorbs rounding)."""
NEAR_COLLISION_WINDOW = 4
"""Frames either side of a collision that count as "near" it (the paper's [t-4, t+4])."""
MAX_FRAMES = 100_000
"""Frames one simulation may run (55 minutes at 30 fps; sequences here are 60-300)."""
APPROACH_EPS = 1e-12
"""Relative normal speed below which a contact is grazing and exchanges nothing."""


def check_force_range(force_range: Sequence[float]) -> None:
    """``ValueError`` unless ``force_range`` is two finite force magnitudes (N) ``low, high``
    with ``0 <= low <= high`` and ``high > 0``: the one rule for every command that pushes
    balls (generation, planning, the environment)."""
    try:
        lo, hi = (float(v) for v in force_range)
    except (TypeError, ValueError):
        raise ValueError(f"force range must be two numbers (low, high), got "
                         f"{force_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi and hi > 0):
        raise ValueError(f"force range must satisfy 0 <= low <= high, high > 0 (finite), got "
                         f"{tuple(force_range)}")


class SimulationError(RuntimeError):
    """Raised when a simulation cannot finish (e.g. an inelastic collapse of endless collisions)."""


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics options. The defaults are the paper's: elastic, frictionless."""

    restitution: float = 1.0
    """Ball-ball coefficient of restitution in (0, 1]."""
    wall_restitution: float = 1.0
    """Ball-wall coefficient of restitution in (0, 1]."""
    friction: float = 0.0
    """Fraction of velocity lost per frame by linear drag, in [0, 1)."""
    max_events: int = 100_000
    """Upper bound on collisions in one world over one call, a guard against inelastic collapse."""

    def __post_init__(self) -> None:
        for name in ("restitution", "wall_restitution"):
            value = getattr(self, name)
            if not (0.0 < value <= 1.0):
                raise ValueError(f"{name} must lie in (0, 1], got {value}")
        if not (0.0 <= self.friction < 1.0):
            raise ValueError(f"friction must lie in [0, 1), got {self.friction}")
        if self.max_events < 1:
            raise ValueError(f"max_events must be >= 1, got {self.max_events}")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def drag(self) -> float:
        """The drag rate ``k`` (per frame); 0 without friction."""
        return -float(np.log1p(-self.friction))

    def warped_time(self, t: float | np.ndarray) -> np.ndarray:
        """``s(t)``: time in which trajectories are straight (``s = t`` without friction)."""
        t = np.asarray(t, dtype=np.float64)
        k = self.drag
        return t.copy() if k == 0.0 else -np.expm1(-k * t) / k

    def velocity_scale(self, t: float | np.ndarray) -> np.ndarray:
        """``ds/dt = exp(-k t)``: real velocity = warped velocity times this."""
        t = np.asarray(t, dtype=np.float64)
        return np.exp(-self.drag * t)


@dataclass(frozen=True)
class PackedWorlds(Rows):
    """B worlds padded to common ball and vertex counts, as arrays the simulator reads.

    Build it with :func:`pack`; it can be reused with different initial velocities (the planner
    simulates many candidate pushes of the same worlds).
    """

    positions: np.ndarray  # (B, N, 2) initial centres
    initial_velocities: np.ndarray  # (B, N, 2) v_0: velocities after the pushes
    radii: np.ndarray  # (B, N)
    masses: np.ndarray  # (B, N)
    ball_mask: np.ndarray  # (B, N) bool
    edge_start: np.ndarray  # (B, V, 2)
    edge_dir: np.ndarray  # (B, V, 2) unit
    edge_len: np.ndarray  # (B, V)
    edge_normal: np.ndarray  # (B, V, 2) unit, inward
    edge_mask: np.ndarray  # (B, V) bool
    corners: np.ndarray  # (B, C, 2) vertices a ball can touch (not strictly convex)
    corner_mask: np.ndarray  # (B, C) bool

    def with_initial_velocities(self, initial_velocities: np.ndarray) -> PackedWorlds:
        """The same worlds started with other ``v_0`` (``(B, N, 2)``, px/frame, after the push)."""
        v = np.asarray(initial_velocities, dtype=np.float64)
        if v.shape != self.initial_velocities.shape:
            raise ValueError(f"initial velocities must have shape "
                             f"{self.initial_velocities.shape}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("initial velocities contain non-finite numbers")
        return dataclasses.replace(self, initial_velocities=np.where(self.ball_mask[..., None], v,
                                                                     0.0))


def pack(worlds: Sequence[World] | WorldBatch) -> PackedWorlds:
    """Pad ``worlds`` (any ball and vertex counts; or their :class:`cueball.batch.WorldBatch`)
    into one :class:`PackedWorlds`: the balls of their WorldBatch, and the tables as edges and
    touchable corners (computed for all tables at once, with the arithmetic of
    :class:`cueball.world.Table`'s ``edges``, ``inward_normals`` and ``touchable_corners``: the
    same bits, a test says so)."""
    batch = worlds if isinstance(worlds, WorldBatch) else WorldBatch.of(list(worlds))
    b, nv = batch.n_worlds, batch.vertices.shape[1]
    mask = batch.vertex_mask  # (B, V)
    count = mask.sum(1)[:, None]  # (B, 1) vertices per table
    j = np.arange(nv)[None]
    rows = np.arange(b)[:, None]
    start = batch.vertices  # (B, V, 2), zero in padding
    end = start[rows, np.where(mask, (j + 1) % count, j)]  # each table's own next vertex
    prev = start[rows, np.where(mask, (j - 1) % count, j)]
    d = end - start
    length = np.linalg.norm(d, axis=-1)  # (B, V)
    safe = np.where(mask, length, 1.0)[..., None]
    normal = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    before, after = start - prev, d  # a vertex's incoming and outgoing edges
    cross = before[..., 0] * after[..., 1] - before[..., 1] * after[..., 0]
    scale = np.linalg.norm(before, axis=-1) * np.linalg.norm(after, axis=-1)
    touch = mask & (cross <= 1e-9 * scale)  # (B, V)
    nc = int(touch.sum(1).max())
    order = np.argsort(~touch, axis=1, kind="stable")[:, :nc]  # touchable vertices first
    corner_mask = np.take_along_axis(touch, order, 1)
    corners = np.where(corner_mask[..., None], start[rows, order], 0.0)
    out = {
        "positions": batch.positions,
        "initial_velocities": batch.initial_velocities,
        "radii": batch.radii,
        "masses": batch.masses,
        "ball_mask": batch.ball_mask,
        "edge_start": np.where(mask[..., None], start, 0.0),
        "edge_dir": np.where(mask[..., None], d / safe, 0.0),
        "edge_len": np.where(mask, length, 0.0),
        "edge_normal": np.where(mask[..., None], normal / np.linalg.norm(
            np.where(mask[..., None], normal, 1.0), axis=-1, keepdims=True), 0.0),
        "edge_mask": mask.copy(),
        "corners": corners,
        "corner_mask": corner_mask,
    }
    return PackedWorlds(**out)


@dataclass(frozen=True)
class Rollout:
    """Simulated states at integer frames ``t = 0..T`` of B worlds (padded balls are zero)."""

    positions: np.ndarray  # (B, T+1, N, 2) px
    velocities: np.ndarray  # (B, T+1, N, 2) px/frame, instantaneous, after collisions up to t
    ball_mask: np.ndarray  # (B, N) bool
    events: np.ndarray  # (E, 4) int64 rows (world, frame, ball_i, ball_j); ball_j = -1: a wall
    config: PhysicsConfig

    @property
    def n_frames(self) -> int:
        return self.positions.shape[1] - 1

    @property
    def displacements(self) -> np.ndarray:
        """``u_t = p_t - p_{t-1}`` for ``t = 1..T``: (B, T, N, 2)."""
        return np.diff(self.positions, axis=1)

    def world(self, i: int) -> Rollout:
        """The rollout of world ``i`` alone (unpadded), as a batch of one."""
        k = int(self.ball_mask[i].sum())
        ev = self.events[self.events[:, 0] == i].copy()
        ev[:, 0] = 0
        return Rollout(self.positions[i : i + 1, :, :k], self.velocities[i : i + 1, :, :k],
                       self.ball_mask[i : i + 1, :k], ev, self.config)

    def near_collision(self, window: int = NEAR_COLLISION_WINDOW) -> np.ndarray:
        """``(B, T+1, N)`` bool: the ball has an event within ``[t - window, t + window]``."""
        return near_collision_mask(self.events, self.positions.shape[:3], window)


def near_collision_mask(events: np.ndarray, shape: tuple[int, int, int],
                        window: int = NEAR_COLLISION_WINDOW) -> np.ndarray:
    """``shape`` = ``(B, T, N)`` bool: ball n of world b has an event (rows ``(world, frame,
    ball_i, ball_j)``, ``ball_j = -1`` a wall) within ``[t - window, t + window]``."""
    b, t1, n = shape
    hit = np.zeros((b, t1 + 2 * window + 1, n), dtype=np.int64)
    ev = np.asarray(events, dtype=np.int64).reshape(-1, 4)
    for col in (2, 3):
        sel = ev[:, col] >= 0
        np.add.at(hit, (ev[sel, 0], ev[sel, 1], ev[sel, col]), 1)
    # An event at frame e marks frames e-window..e+window: a sliding window sum.
    c = np.cumsum(hit, axis=1)
    c = np.concatenate([np.zeros((b, 1, n), np.int64), c], axis=1)
    idx = np.arange(t1)
    lo = np.clip(idx - window, 0, None)
    hi = np.clip(idx + window + 1, None, t1 + 2 * window + 1)
    return (c[:, hi] - c[:, lo]) > 0


def simulate_packed(packed: PackedWorlds, frames: int,
                    config: PhysicsConfig | None = None) -> Rollout:
    """Simulate ``packed`` worlds for ``frames`` frames; see the module docstring."""
    config = config or PhysicsConfig()
    if int(frames) != frames or not 0 <= frames <= MAX_FRAMES:
        raise ValueError(f"frames must be an integer in [0, {MAX_FRAMES}], got {frames!r}")
    frames = int(frames)
    B, N = packed.n_worlds, packed.n_balls
    s_grid = config.warped_time(np.arange(frames + 1))  # (T+1,)
    s_end = float(s_grid[-1])
    pi, pj = np.triu_indices(N, k=1)
    e_wall, e_ball = config.wall_restitution, config.restitution

    # Active state (compacted as worlds finish).
    ids = np.arange(B)
    p = packed.positions.copy()
    w = packed.initial_velocities * packed.ball_mask[..., None]
    s_now = np.zeros(B)
    geo = _Geometry.of(packed)

    seg_world, seg_s, seg_p, seg_w = [ids], [s_now], [p], [w.copy()]
    ev_world, ev_s, ev_i, ev_j = [], [], [], []

    n_iter = 0
    while len(ids):
        times = _event_times(p, w, geo, pi, pj)  # (A, N*V + N*C + P)
        k = np.argmin(times, axis=1)
        dt = times[np.arange(len(ids)), k]
        hit = s_now + dt <= s_end
        if not hit.all():  # finished worlds leave the active set
            keep = np.flatnonzero(hit)
            ids, p, w, s_now, k, dt = ids[keep], p[keep], w[keep], s_now[keep], k[keep], dt[keep]
            geo = geo.take(keep)
            if not len(ids):
                break
        # Every active world has one collision per pass, so passes count collisions.
        n_iter += 1
        if n_iter > config.max_events:
            elastic = config.restitution == 1 and config.wall_restitution == 1
            hint = ("raise PhysicsConfig.max_events" if elastic else
                    "inelastic collapse? raise PhysicsConfig.max_events or use a restitution "
                    "nearer 1")
            raise SimulationError(f"world(s) {ids.tolist()[:10]} exceeded {config.max_events} "
                                  f"collisions; {hint}")
        # Advance to the collision and apply it.
        p = p + w * dt[:, None, None]
        s_now = s_now + dt
        ball_i, ball_j = _resolve(k, p, w, geo, pi, pj, e_wall, e_ball)
        ev_world.append(ids)
        ev_s.append(s_now)
        ev_i.append(ball_i)
        ev_j.append(ball_j)
        seg_world.append(ids)
        seg_s.append(s_now)
        seg_p.append(p)
        seg_w.append(w.copy())

    return _assemble(packed, config, s_grid, seg_world, seg_s, seg_p, seg_w,
                     ev_world, ev_s, ev_i, ev_j)


@dataclass
class _Geometry:
    """Per-world static arrays of the active set, as contiguous components for fast ufuncs."""

    radii: np.ndarray  # (A, N)
    masses: np.ndarray  # (A, N)
    ball_mask: np.ndarray  # (A, N)
    nx: np.ndarray  # (A, 1, V) inward edge normal
    ny: np.ndarray
    na: np.ndarray  # (A, 1, V) normal . edge start
    dx: np.ndarray  # (A, 1, V) unit edge direction
    dy: np.ndarray
    da: np.ndarray  # (A, 1, V) direction . edge start
    edge_len: np.ndarray  # (A, 1, V)
    edge_mask: np.ndarray  # (A, 1, V)
    cx: np.ndarray  # (A, 1, C) touchable corners
    cy: np.ndarray
    corner_mask: np.ndarray  # (A, 1, C)

    @classmethod
    def of(cls, packed: PackedWorlds) -> _Geometry:
        n, d, a = packed.edge_normal, packed.edge_dir, packed.edge_start
        col = np.ascontiguousarray
        return cls(
            radii=packed.radii, masses=packed.masses, ball_mask=packed.ball_mask,
            nx=col(n[:, None, :, 0]), ny=col(n[:, None, :, 1]),
            na=(a[..., 0] * n[..., 0] + a[..., 1] * n[..., 1])[:, None, :],
            dx=col(d[:, None, :, 0]), dy=col(d[:, None, :, 1]),
            da=(a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1])[:, None, :],
            edge_len=packed.edge_len[:, None, :], edge_mask=packed.edge_mask[:, None, :],
            cx=col(packed.corners[:, None, :, 0]), cy=col(packed.corners[:, None, :, 1]),
            corner_mask=packed.corner_mask[:, None, :],
        )

    def take(self, keep: np.ndarray) -> _Geometry:
        return _Geometry(**{f: getattr(self, f)[keep] for f in self.__dataclass_fields__})


def _event_times(p, w, geo: _Geometry, pi, pj) -> np.ndarray:
    """Time to every candidate collision (inf: none), ``(A, N*V + N*C + P)``.

    Columns: ball-edge ``(ball, edge)``, then ball-corner ``(ball, corner)``, then pairs ``i < j``.
    """
    n_active = len(p)
    r = geo.radii[:, :, None]  # (A, N, 1)
    live = geo.ball_mask[:, :, None]
    px, py = p[:, :, 0:1], p[:, :, 1:2]  # (A, N, 1)
    wx, wy = w[:, :, 0:1], w[:, :, 1:2]
    out = []
    # Ball-edge: distance of the centre to the edge's line along the inward normal.
    dn = px * geo.nx + py * geo.ny - geo.na  # (A, N, V)
    vn = wx * geo.nx + wy * geo.ny
    slow = APPROACH_EPS * (np.abs(wx) + np.abs(wy))
    approaching = (vn < -slow) & (dn >= r - TOUCH_TOL) & live & geo.edge_mask
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(approaching, np.maximum((r - dn) / vn, 0.0), 0.0)
    # The contact point must lie on the segment.
    along = px * geo.dx + py * geo.dy - geo.da + t * (wx * geo.dx + wy * geo.dy)
    ok = approaching & (along >= 0) & (along <= geo.edge_len)
    out.append(np.where(ok, t, np.inf).reshape(n_active, -1))

    # Ball-corner: |p + w t - q| = r.
    if geo.cx.shape[2]:
        t = _contact_time(px - geo.cx, py - geo.cy, wx, wy, r, live & geo.corner_mask)
        out.append(t.reshape(n_active, -1))

    # Ball-ball, over pairs i < j.
    if len(pi):
        dpx = p[:, pj, 0] - p[:, pi, 0]  # (A, P)
        dpy = p[:, pj, 1] - p[:, pi, 1]
        dwx = w[:, pj, 0] - w[:, pi, 0]
        dwy = w[:, pj, 1] - w[:, pi, 1]
        rr = geo.radii[:, pi] + geo.radii[:, pj]
        out.append(_contact_time(dpx, dpy, dwx, dwy, rr,
                                 geo.ball_mask[:, pi] & geo.ball_mask[:, pj]))
    return np.concatenate(out, axis=1) if len(out) > 1 else out[0]


def _contact_time(dx, dy, vx, vy, radius, valid):
    """Earliest ``t >= 0`` with ``|d + v t| = radius`` while approaching; inf if never."""
    b = dx * vx + dy * vy  # half the linear coefficient
    a = vx * vx + vy * vy
    c = dx * dx + dy * dy - radius * radius
    disc = b * b - a * c
    approaching = (b < -APPROACH_EPS * radius * (np.abs(vx) + np.abs(vy))) & valid
    touching = c <= 2 * radius * TOUCH_TOL
    with np.errstate(invalid="ignore", divide="ignore"):
        t = c / (-b + np.sqrt(np.maximum(disc, 0.0)))  # stable root of a t^2 + 2 b t + c = 0
    t = np.where(touching, 0.0, t)
    ok = approaching & (touching | (disc >= 0))
    return np.where(ok, np.maximum(t, 0.0), np.inf)


def _reflect(w, a_idx, b_idx, nx, ny, e):
    """Reflect velocity ``w[a_idx, b_idx]`` off the unit normal ``(nx, ny)`` with restitution."""
    vx, vy = w[a_idx, b_idx, 0], w[a_idx, b_idx, 1]
    vn = vx * nx + vy * ny
    w[a_idx, b_idx, 0] = vx - (1 + e) * vn * nx
    w[a_idx, b_idx, 1] = vy - (1 + e) * vn * ny


def _resolve(k, p, w, geo: _Geometry, pi, pj, e_wall, e_ball):
    """Apply collision ``k`` (a flat candidate index) of each active world to ``w`` in place.

    Returns the ball ids ``(i, j)`` of each collision, ``j = -1`` for a wall or corner.
    """
    n_balls, n_edges, n_corners = p.shape[1], geo.nx.shape[2], geo.cx.shape[2]
    n_wall, n_corner = n_balls * n_edges, n_balls * n_corners
    ball_i = np.empty(len(k), dtype=np.int64)
    ball_j = np.full(len(k), -1, dtype=np.int64)

    sel = np.flatnonzero(k < n_wall)
    if len(sel):
        ball, edge = np.divmod(k[sel], n_edges)
        _reflect(w, sel, ball, geo.nx[sel, 0, edge], geo.ny[sel, 0, edge], e_wall)
        ball_i[sel] = ball

    sel = np.flatnonzero((k >= n_wall) & (k < n_wall + n_corner))
    if len(sel):
        ball, corner = np.divmod(k[sel] - n_wall, n_corners)
        ddx = p[sel, ball, 0] - geo.cx[sel, 0, corner]
        ddy = p[sel, ball, 1] - geo.cy[sel, 0, corner]
        norm = np.sqrt(ddx * ddx + ddy * ddy)
        _reflect(w, sel, ball, ddx / norm, ddy / norm, e_wall)
        ball_i[sel] = ball

    sel = np.flatnonzero(k >= n_wall + n_corner)
    if len(sel):
        pair = k[sel] - n_wall - n_corner
        i, j = pi[pair], pj[pair]
        d = p[sel, j] - p[sel, i]
        norm = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
        nx, ny = d[:, 0] / norm, d[:, 1] / norm
        rel = (w[sel, j, 0] - w[sel, i, 0]) * nx + (w[sel, j, 1] - w[sel, i, 1]) * ny
        mi, mj = geo.masses[sel, i], geo.masses[sel, j]
        jmp = (1 + e_ball) * rel / (mi + mj)  # impulse / (mi * mj)
        w[sel, i, 0] += jmp * mj * nx
        w[sel, i, 1] += jmp * mj * ny
        w[sel, j, 0] -= jmp * mi * nx
        w[sel, j, 1] -= jmp * mi * ny
        ball_i[sel], ball_j[sel] = i, j
    return ball_i, ball_j


def _assemble(packed, config, s_grid, seg_world, seg_s, seg_p, seg_w,
              ev_world, ev_s, ev_i, ev_j) -> Rollout:
    """Evaluate the recorded straight segments at the integer frames; tidy the event list."""
    B = packed.n_worlds
    T1 = len(s_grid)
    sw = np.concatenate(seg_world)
    ss = np.concatenate(seg_s)
    sp = np.concatenate(seg_p)
    sv = np.concatenate(seg_w)
    # First frame at or after each segment's start: the segment owns it (a collision exactly at
    # frame t belongs to frame t, and v_t is taken after it).
    first = np.searchsorted(s_grid, ss, side="left")
    owner = np.full((B, T1 + 1), -1, dtype=np.int64)
    np.maximum.at(owner, (sw, np.minimum(first, T1)), np.arange(len(sw)))
    owner = np.maximum.accumulate(owner[:, :T1], axis=1)  # (B, T+1): segment index per frame
    dt = s_grid[None, :] - ss[owner]  # (B, T+1)
    sv = sv[owner]  # (B, T+1, N, 2)
    positions = sp[owner]
    positions += sv * dt[..., None, None]
    velocities = sv if config.friction == 0 else sv * config.velocity_scale(np.arange(T1))[
        None, :, None, None]
    if not packed.ball_mask.all():
        mask = packed.ball_mask[:, None, :, None]
        positions = np.where(mask, positions, 0.0)
        velocities = np.where(mask, velocities, 0.0)

    if ev_world:
        ew = np.concatenate(ev_world)
        ef = np.searchsorted(s_grid, np.concatenate(ev_s), side="left")
        # One row per (world, frame, i, j): encode as one int64 key, sort, de-duplicate, decode.
        n, t2 = packed.n_balls + 1, T1 + 1
        key = ((ew * t2 + ef) * n + np.concatenate(ev_i)) * n + np.concatenate(ev_j) + 1
        key = np.unique(key)
        key, j = np.divmod(key, n)
        key, i = np.divmod(key, n)
        ew, ef = np.divmod(key, t2)
        events = np.stack([ew, ef, i, j - 1], axis=1).astype(np.int64)
    else:
        events = np.zeros((0, 4), dtype=np.int64)
    return Rollout(positions, velocities, packed.ball_mask.copy(), events, config)


def simulate(worlds: World | Sequence[World], frames: int,
             config: PhysicsConfig | None = None) -> Rollout:
    """Simulate one world or a batch for ``frames`` frames (states at ``t = 0..frames``).

    >>> import numpy as np
    >>> from cueball.families import sample_world
    >>> from cueball.physics import simulate
    >>> world = sample_world("rect", 2, np.random.default_rng(0))
    >>> roll = simulate(world, 30)
    >>> roll.positions.shape  # (worlds, frames + 1, balls, xy), world px
    (1, 31, 2, 2)
    >>> bool(np.allclose(roll.positions[0, 0], world.positions))  # frame 0 is the world
    True
    >>> roll.events.tolist()  # (world, frame, ball, other ball; -1: a wall)
    [[0, 1, 0, -1], [0, 8, 0, -1]]
    >>> roll.positions[0, -1].round(1).tolist()
    [[76.0, 273.2], [307.0, 33.2]]
    """
    if isinstance(worlds, World):
        worlds = [worlds]
    return simulate_packed(pack(worlds), frames, config)


def kinetic_energy(rollout: Rollout, masses: np.ndarray) -> np.ndarray:
    """``(B, T+1)`` total kinetic energy ``sum 0.5 m |v|^2`` (``masses`` is ``(B, N)``)."""
    v = rollout.velocities
    return 0.5 * np.sum(masses[:, None, :] * (v[..., 0] ** 2 + v[..., 1] ** 2), axis=-1)


def momentum(rollout: Rollout, masses: np.ndarray) -> np.ndarray:
    """``(B, T+1, 2)`` total momentum."""
    return np.sum(masses[:, None, :, None] * rollout.velocities, axis=2)

