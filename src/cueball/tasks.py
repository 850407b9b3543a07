"""The planning tasks (paper, section 6): trials, their scoring and the cost geometry, shared
by the planner (:mod:`cueball.plan`) and the Gymnasium environment (:mod:`cueball.env`).

Tasks (the trials depend only on ``(seed, trial)``, so every method meets identical worlds):

- ``reach``: a ``rect`` world with one ball at rest and a target point; choose the push (direction,
  magnitude in [30 000, 80 000] N) that brings the ball closest to the target within the horizon.
  Scored on the true simulation: a hit at p px if the closest point of the trajectory lies within
  p of the target, p = 10, 25, 50.
- ``hit``: two balls, the second already moving (the predictor observes ``context`` frames of its
  motion before the push); push the first so that it collides with the second within the horizon.
  Scored by whether the true simulation has that collision, and by the closest approach (gap
  between the balls' rims; hit at p px if it falls within p).
- ``bank``: reach (the same worlds and targets), but the ball must meet a cushion first: only the
  part of the true trajectory after the ball's first wall contact counts -- the frames from the
  first one after the contact to the horizon, and the straight segments between them. A shot
  that meets no wall scores nothing (``min_distance`` null).

A task's settings come in a :class:`cueball.plan.PlanConfig` (``task``, ``family``, ``horizon``,
``context``, ``force_range``; the planner's own fields are not read here).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cueball.batch import WorldBatch
from cueball.physics import PhysicsConfig, pack, simulate, simulate_packed
from cueball.world import (
    DEFAULT_RADIUS,
    FORCE_RANGE,
    SIDE_RANGES,
    Table,
    World,
    sample_positions,
    sample_world,
    uniform_box,
)

if TYPE_CHECKING:  # the planner's config carries the task's fields; no import at run time
    from cueball.plan import PlanConfig

TASKS = ("reach", "hit", "bank")
THRESHOLDS = (10, 25, 50)
HORIZONS = {"reach": 65, "hit": 40, "bank": 65}
"""Frames simulated after the push, per task (the reach horizon is calibrated so that Random's
accuracy lands near the paper's; see docs/planning.md)."""


@dataclass
class Trial:
    """One task instance: the world at the push (velocities before it), what is to be reached."""

    world: World
    ball: int
    target: np.ndarray | None  # reach: (2,) point
    target_ball: int | None  # hit
    past: np.ndarray  # (context, N, 2): positions of the frames up to the push (the last)
    start: World  # the world at the first observed frame (what predictors are reset with)


def make_trial(cfg: PlanConfig, seed: int, index: int) -> Trial:
    """Trial ``index`` of ``seed`` (the same for every method)."""
    rng = np.random.default_rng([seed, index, 1 if cfg.task == "hit" else 0])  # bank: reach's
    return sample_trial(cfg, rng)


def sample_trial(cfg: PlanConfig, rng: np.random.Generator, balls: int | None = None) -> Trial:
    """A task instance drawn from ``rng``: a ``cfg.family`` world of ``balls`` balls (default 1
    for reach, 2 for hit) at rest; ball 0 is pushed. reach: a target point (clear of the other
    balls); hit: ball 1 moves. bank: as reach."""
    least = 2 if cfg.task == "hit" else 1
    n = least if balls is None else int(balls)
    if n < least:
        raise ValueError(f"the {cfg.task} task needs at least {least} balls, got {n}")
    w = sample_world(cfg.family, n, rng)
    w = w.replace(forces=np.zeros((n, 2)), velocities=np.zeros((n, 2)))
    far = max(THRESHOLDS)  # no free hits: the target (or the other rim) starts beyond 50 px
    if cfg.task != "hit":
        for _ in range(1000):
            target = sample_positions(w.table, np.array([w.radii[0]]), rng)[0]
            gaps = np.linalg.norm(w.positions[1:] - target, axis=1) - w.radii[1:] - w.radii[0]
            if np.linalg.norm(target - w.positions[0]) > far and np.all(gaps > 0):
                break
        return Trial(w, 0, target, None, w.positions[None], w)
    for _ in range(1000):
        if np.linalg.norm(w.positions[0] - w.positions[1]) - w.radii[:2].sum() > far:
            break
        w = w.replace(positions=sample_positions(w.table, w.radii, rng))
    angle = rng.uniform(0, 2 * np.pi)
    speed = rng.uniform(*cfg.force_range) / w.masses[1]
    vel = np.zeros((n, 2))
    vel[1] = speed * np.array([np.cos(angle), np.sin(angle)])
    k = cfg.context
    # The observed past: simulate backwards from the push state (the physics is reversible).
    back = simulate(w.replace(velocities=-vel), k - 1)
    past = back.positions[0, ::-1].copy()  # (k, N, 2), frame k-1 = the push state
    start_v = -back.velocities[0, -1]
    world = w.replace(velocities=vel)
    start = w.replace(positions=past[0], velocities=start_v)
    return Trial(world, 0, None, 1, past, start)


def sample_trials(cfg: PlanConfig, rngs: Sequence[np.random.Generator],
                  balls: int | None = None) -> list[Trial]:
    """``[sample_trial(cfg, rng, balls) for rng in rngs]``, the same draws and trials (tested),
    faster where it can be: reach and bank trials of one ball on an axis-aligned rectangle family
    (the vector environment's default) are drawn here without :func:`sample_world`'s general
    machinery -- every candidate of such a table lies clear of its walls, so the first draw
    places the ball and only the target may need redrawing. Everything else goes through
    :func:`sample_trial`."""
    n = 1 if balls is None else int(balls)
    if cfg.task == "hit" or n != 1 or cfg.family not in ("rect", "rect-large"):
        return [sample_trial(cfg, rng, balls) for rng in rngs]
    side_lo, side_hi = SIDE_RANGES[cfg.family]
    r = float(DEFAULT_RADIUS)
    radii = np.full(1, r)
    far = max(THRESHOLDS)
    trials = []
    low = np.array([r, r])  # read by every draw below, never written
    for rng in rngs:
        # sample_world: the table's sides, the ball (Table.rectangle's bounds are (0, 0) and
        # (w, h): the box of centres is [r, w - r] x [r, h - r]), the push (drawn, then
        # replaced by none: the trial's world is at rest), the shades.
        w, h = float(rng.uniform(side_lo, side_hi)), float(rng.uniform(side_lo, side_hi))
        span = np.array([w - r, h - r]) - low
        pos = uniform_box(rng, low, span)[:1]
        rng.uniform(0, 2 * np.pi, 1)
        rng.uniform(*FORCE_RANGE, 1)
        colors = rng.uniform(0.0, 0.75, size=(1, 3))
        wall = rng.uniform(0.0, 0.6, size=3)
        zeros = np.zeros((1, 2))
        world = World._placed(Table.rectangle(w, h), pos, radii, zeros, colors, wall)
        for _ in range(1000):  # the target: sample_positions' first candidate, > 50 px away
            target = uniform_box(rng, low, span)[0].copy()
            if np.linalg.norm(target - pos[0]) > far:
                break
        trials.append(Trial(world, 0, target, None, world.positions[None], world))
    return trials


def force_of(x: np.ndarray, cfg: PlanConfig) -> np.ndarray:
    """CMA-ES coordinates ``(..., 2)`` = (angle / pi, magnitude in [0, 1]) -> forces (N)."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi = cfg.force_range
    mag = lo + (hi - lo) * np.clip(x[..., 1], 0.0, 1.0)
    ang = np.pi * x[..., 0]
    return np.stack([np.cos(ang), np.sin(ang)], -1) * mag[..., None]


def closest_approach(rel: np.ndarray, time_weight: float = 0.0, t0: int = 0) -> np.ndarray:
    """Smallest distance to the origin of the polylines ``rel`` ``(P, T+1, 2)`` (positions
    relative to the target, frame by frame), over the straight segments between frames.

    With ``time_weight`` ``w`` > 0 (px per frame), the smallest ``distance + w * t`` over the
    frames and each segment's closest point, ``t`` its (fractional) frame: an early approach
    beats an equally close later one; ``rel[:, 0]`` is frame ``t0``. Frames that are not finite
    (a diverged imagination) are passed over; a polyline with none finite gets NaN."""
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


def _walls(trials: Sequence[Trial], counts: Sequence[int]) -> dict:
    """Each trial's walls (edges and touchable corners, :func:`cueball.physics.pack`'s arrays),
    repeated over its ``counts[i]`` rows: ``(R, V, ...)`` arrays."""
    packed = pack([t.world for t in trials])
    idx = np.repeat(np.arange(len(trials)), counts)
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


def _after_bounce(path: np.ndarray, walls: dict, radius: np.ndarray,
                  push: np.ndarray | None = None) -> np.ndarray:
    """``(R,)``: the first frame after the first imagined bounce (T + 1 where there is none)."""
    b = bounces(path, walls, radius, push)
    return np.where(b.any(1), b.argmax(1) + 1, path.shape[1])


def _goal(cfg: PlanConfig, trials: Sequence[Trial], counts: Sequence[int],
          forces: np.ndarray | None = None) -> dict:
    """Per row (candidate) of the trials' stacked candidates: what its cost is measured from.
    ``forces`` ``(R, 2)``, the rows' pushes: bank sees a bounce in the first frame with them."""
    idx = np.repeat(np.arange(len(trials)), counts)
    ball = np.array([t.ball for t in trials])[idx]
    goal = {"ball": ball, "radius": np.array([t.world.radii[t.ball] for t in trials])[idx]}
    if cfg.task == "hit":
        goal["other"] = np.array([t.target_ball for t in trials])[idx]
        goal["gap"] = np.array([t.world.radii[t.ball] + t.world.radii[t.target_ball]
                                for t in trials])[idx]
    else:
        goal["target"] = np.stack([t.target for t in trials])[idx]
    if cfg.task == "bank":
        goal["walls"] = _walls(trials, counts)
        if forces is not None:
            mass = np.array([t.world.masses[t.ball] for t in trials])[idx]
            goal["push"] = np.asarray(forces, dtype=np.float64) / mass[:, None]
    return goal


def _relative(cfg: PlanConfig, goal: dict, traj: np.ndarray) -> np.ndarray:
    """``(R, T+1, 2)``: reach, bank -- the pushed ball from the target; hit -- from the other
    ball."""
    rows = np.arange(len(traj))
    me = traj[rows, :, goal["ball"]]  # (R, T+1, 2)
    if cfg.task == "hit":
        return me - traj[rows, :, goal["other"]]
    return me - goal["target"][:, None]


def _cost(cfg: PlanConfig, trial: Trial, traj: np.ndarray, time_weight: float = 0.0,
          t0: int = 0, forces: np.ndarray | None = None) -> np.ndarray:
    """Per candidate ``(P,)``: reach -- closest distance to the target; hit -- closest gap
    between the balls' rims (negative while they overlap, which only imagination allows: deeper
    is a more central hit); bank -- reach's, over the frames after the first bounce
    (:func:`bounces`, which sees one within the first frame given the pushes ``forces``
    ``(P, 2)``; NaN without one). ``traj`` (P, T+1, N, 2) from the push on; between frames the
    balls move along straight segments. ``time_weight``: see :func:`closest_approach` (the
    planner's cost uses ``cfg.time_weight``; scoring uses 0, the paper's measure; ``traj[:, 0]``
    is frame ``t0`` after the push)."""
    return _costs(cfg, _goal(cfg, [trial], [len(traj)], forces), traj, time_weight, t0)


def _costs(cfg: PlanConfig, goal: dict, traj: np.ndarray, time_weight: float = 0.0,
           t0: int = 0) -> np.ndarray:
    """:func:`_cost` of stacked candidates of several trials (``goal`` from :func:`_goal`)."""
    rel = _relative(cfg, goal, traj)
    if cfg.task == "bank":
        first = _after_bounce(traj[np.arange(len(traj)), :, goal["ball"]], goal["walls"],
                              goal["radius"], goal.get("push"))
        rel = np.where((np.arange(rel.shape[1])[None] >= first[:, None])[..., None], rel, np.nan)
    c = closest_approach(rel, time_weight, t0)
    return c - goal["gap"] if cfg.task == "hit" else c


def random_push(cfg: PlanConfig, seed: int, index: int) -> np.ndarray:
    """The Random baseline: direction uniform, magnitude uniform in the force range."""
    rng = np.random.default_rng([seed, index, 3])
    ang = rng.uniform(0, 2 * np.pi)
    return rng.uniform(*cfg.force_range) * np.array([np.cos(ang), np.sin(ang)])


def push(world: World, ball: int, force: np.ndarray) -> World:
    """``world`` with ``force`` (N) on ``ball`` and no other force."""
    forces = np.zeros((world.n_balls, 2))
    forces[ball] = force
    return world.replace(forces=forces)


def pushed(trial: Trial, force: np.ndarray) -> World:
    """The trial's world with ``force`` (N) on its pushed ball."""
    return push(trial.world, trial.ball, force)


def execute(cfg: PlanConfig, trial: Trial, force: np.ndarray,
            physics: PhysicsConfig | None = None) -> dict:
    """Run the push in the simulator and score it (the trial record's outcome fields)."""
    return execute_all(cfg, [trial], [force], physics)[0]


def execute_all(cfg: PlanConfig, trials: Sequence[Trial], forces: Sequence[np.ndarray],
                physics: PhysicsConfig | None = None, batch=None) -> list[dict]:
    """:func:`execute` of many trials, simulated in one batch (worlds never interact) and
    scored together (the score of a trial does not depend on the others in its batch).
    ``batch``: the trials' worlds' :class:`cueball.batch.WorldBatch`, if made already."""
    trials = list(trials)
    n = len(trials)
    if batch is None:
        batch = WorldBatch.of([t.world for t in trials])
    packed = pack(batch)
    ball = np.array([t.ball for t in trials])
    push_f = np.zeros(batch.velocities.shape)  # (B, N, 2): each trial's push on its ball
    push_f[np.arange(n), ball] = np.asarray(forces, dtype=np.float64).reshape(n, 2)
    # The pushed worlds' v_0 (the push replaces any force of the trial's world), computed as
    # WorldBatch.initial_velocities computes it for them.
    packed = packed.with_velocities(batch.velocities + push_f / batch.masses[..., None])
    roll = simulate_packed(packed, cfg.horizon, physics)
    ev = roll.events  # (E, 4): world, frame, ball_i, ball_j (-1: a wall)
    traj = roll.positions  # (B, T+1, N, 2), padded balls zero
    extra: dict[str, list] = {"collided": [None] * n}
    if cfg.task == "bank":
        # The first contact of the pushed ball with a wall lies in (first - 1, first]; only
        # the trajectory from frame `first` on counts (NaN frames are passed over).
        wall = ev[(ev[:, 3] == -1) & (ev[:, 2] == ball[ev[:, 0]])]
        first = np.full(n, np.iinfo(np.int64).max)
        np.minimum.at(first, wall[:, 0], wall[:, 1])
        touched = first <= cfg.horizon
        rel = traj[np.arange(n), :, ball] - np.stack([t.target for t in trials])[:, None]
        rel = np.where((np.arange(rel.shape[1])[None] >= first[:, None])[..., None], rel, np.nan)
        d = closest_approach(rel)
        extra["wall_contact_frame"] = [int(f) if ok else None for f, ok in zip(first, touched,
                                                                                 strict=True)]
        dist = [float(x) if ok else None for x, ok in zip(d, touched, strict=True)]
    else:
        d = np.maximum(_costs(cfg, _goal(cfg, trials, [1] * n), traj), 0.0)
        if cfg.task == "hit":
            other = np.array([t.target_ball for t in trials])
            w = ev[:, 0]
            touch = (((ev[:, 2] == ball[w]) & (ev[:, 3] == other[w]))
                     | ((ev[:, 2] == other[w]) & (ev[:, 3] == ball[w])))
            collided = np.zeros(n, bool)
            collided[w[touch]] = True
            d = np.where(collided, 0.0, d)  # the rims touched (frames may straddle the contact)
            extra["collided"] = collided.tolist()
        dist = [float(x) for x in d]
    k = roll.ball_mask.sum(1)
    out = []
    for i in range(n):
        di = dist[i]
        row = {"min_distance": di,
               **{f"hit_{p}": di is not None and bool(di <= p) for p in THRESHOLDS},
               **{key: v[i] for key, v in extra.items()},
               "true_trajectory": traj[i, :, : k[i]], "true_velocities": roll.velocities[
                   i, -1, : k[i]]}
        out.append(row)
    return out


def trial_record(trial: Trial, force: np.ndarray, outcome: dict) -> dict:
    """The JSON of one trial (docs/planning.md): enough to re-check it with another simulator."""
    w = trial.world
    return {"table": w.table.vertices.tolist(), "radii": w.radii.tolist(),
            "masses": w.masses.tolist(), "positions": w.positions.tolist(),
            "velocities": w.velocities.tolist(), "ball": trial.ball,
            "target": None if trial.target is None else trial.target.tolist(),
            "target_ball": trial.target_ball, "force": np.asarray(force).tolist(),
            **{k: v for k, v in outcome.items() if not k.startswith("true_")}}


