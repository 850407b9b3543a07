"""The paper's task, reach a target point, and its bank-shot variant."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cueball.distances import after_bounce, bounces, walls_of
from cueball.families import FORCE_RANGE, SIDE_RANGES, sample_world, uniform_box
from cueball.physics import Rollout
from cueball.tasks.base import THRESHOLDS, Task, TaskConfig, Trial, at_rest, far_target
from cueball.world import DEFAULT_RADIUS, Table, World

__all__ = ["Bank", "Reach"]


class Reach(Task):
    """Bring the pushed ball as close as possible to a target point (the paper's task)."""

    name, horizon, time_weight = "reach", 65, 2.0
    budget = {"start": "aim", "generations": 5, "chunk": 4}

    def sample(self, cfg: TaskConfig, rng: np.random.Generator, balls: int) -> Trial:
        w = at_rest(sample_world(cfg.family, balls, rng))
        return Trial(w, 0, far_target(w, 0, rng), None, w.positions[None], w)

    def aim(self, trial: Trial, speed: float) -> np.ndarray | None:
        """Straight at the target."""
        return trial.target - trial.world.positions[trial.ball]

    def sample_many(self, cfg: TaskConfig, rngs: Sequence[np.random.Generator],
                    balls: int) -> list[Trial]:
        """One ball on an axis-aligned rectangle family (the vector environment's default) is
        drawn without :func:`sample_world`'s general machinery -- every candidate of such a
        table lies clear of its walls, so the first draw places the ball and only the target may
        need redrawing; the same draws and trials as :meth:`sample` (tested)."""
        if balls != 1 or cfg.family not in ("rect", "rect-large"):
            return super().sample_many(cfg, rngs, balls)
        side_lo, side_hi = SIDE_RANGES[cfg.family]
        r = float(DEFAULT_RADIUS)
        radii, far = np.full(1, r), max(THRESHOLDS)
        low = np.array([r, r])  # read by every draw below, never written
        trials = []
        for rng in rngs:
            # sample_world: the table's sides, the ball (the box of centres is [r, w - r] x
            # [r, h - r]), the push (drawn, then replaced by none: the trial's world is at
            # rest), the shades.
            w, h = float(rng.uniform(side_lo, side_hi)), float(rng.uniform(side_lo, side_hi))
            span = np.array([w - r, h - r]) - low
            pos = uniform_box(rng, low, span)[:1]
            rng.uniform(0, 2 * np.pi, 1)
            rng.uniform(*FORCE_RANGE, 1)
            colors = rng.uniform(0.0, 0.75, size=(1, 3))
            wall = rng.uniform(0.0, 0.6, size=3)
            world = World._placed(Table.rectangle(w, h), pos, radii, np.zeros((1, 2)),
                                  colors, wall)
            for _ in range(1000):  # the target: sample_positions' first candidate, > 50 px
                target = uniform_box(rng, low, span)[0].copy()
                if np.linalg.norm(target - pos[0]) > far:
                    break
            trials.append(Trial(world, 0, target, None, world.positions[None], world))
        return trials


class Bank(Reach):
    """Reach's worlds and targets, counting only what follows the first wall contact."""

    name, horizon, time_weight = "bank", 65, 2.0
    # Aimed at the mirror image, 16 x 5, frame by frame: with the small planning network
    # (oc-small-rect-1b) as good as the old budget; oc-rect-1b loses banks there and plans
    # them best at the old one, --start broad --generations 10 (docs/planning.md).
    budget = {"start": "aim", "generations": 5}
    outcome_fields = ("wall_contact_frame",)
    summary_words = {"wall_contact": "met a wall"}

    def aim(self, trial: Trial, speed: float) -> np.ndarray | None:
        """At the target's mirror image in the wall whose bank is the shortest: the wall's line
        moved in by the ball's radius (where its centre turns), the image's straight line from
        the ball crossing that wall within its ends (None if no wall gives one)."""
        from cueball.physics import pack

        g = pack([trial.world])
        p, r, t = trial.world.positions[trial.ball], trial.world.radii[trial.ball], trial.target
        best, aim = np.inf, None
        for a, d, length, n in zip(g.edge_start[0], g.edge_dir[0], g.edge_len[0],
                                   g.edge_normal[0], strict=True):
            if length == 0:
                continue
            image = t - 2 * ((t - a) @ n - r) * n  # mirrored in the line (x - a).n = r
            step = image - p
            across = step @ n
            if across >= 0:  # the image must lie beyond the wall, seen from the ball
                continue
            hit = p + step * (r - (p - a) @ n) / across  # where the centre meets the line
            if r <= (hit - a) @ d <= length - r and np.linalg.norm(step) < best:
                best, aim = float(np.linalg.norm(step)), step
        return aim

    def goal(self, trials: Sequence[Trial], counts: Sequence[int],
             forces: np.ndarray | None = None) -> dict:
        goal = super().goal(trials, counts)
        goal["walls"] = walls_of([t.world for t in trials], counts)
        if forces is not None:  # the push stands in for u_0: a bounce in the first frame
            idx = np.repeat(np.arange(len(trials)), counts)
            mass = np.array([t.world.masses[t.ball] for t in trials])[idx]
            goal["push"] = np.asarray(forces, dtype=np.float64) / mass[:, None]
        return goal

    def imagined_first(self, goal: dict, traj: np.ndarray, t0: int = 0) -> np.ndarray | int:
        """The frame after the first imagined bounce (:func:`after_bounce`)."""
        me = traj[np.arange(len(traj)), :, goal["ball"]]
        return t0 + after_bounce(me, goal["walls"], goal["radius"], goal.get("push"))

    def advance_first(self, goal: dict, so_far: np.ndarray, s: int,
                      first: np.ndarray) -> np.ndarray:
        """A bounce at frame s - 1 is known at frame s (it needs ``u_s``) and counts from s."""
        rows = np.arange(len(so_far))
        if s >= 2:
            me = so_far[:, -3:][rows, :, goal["ball"]]
            turned = bounces(me, goal["walls"], goal["radius"])[:, 1]
        else:  # frame 0: the push stands in for u_0
            me = so_far[:, -2:][rows, :, goal["ball"]]
            turned = bounces(me, goal["walls"], goal["radius"], goal["push"])[:, 0]
        return np.where(turned & (first > s), s, first)

    def true_first(self, trials: Sequence[Trial], roll: Rollout) -> np.ndarray:
        """The first frame from the pushed ball's first wall contact (in (f - 1, f])."""
        ev = roll.events
        ball = np.array([t.ball for t in trials])
        wall = ev[(ev[:, 3] == -1) & (ev[:, 2] == ball[ev[:, 0]])]
        first = np.full(len(trials), np.iinfo(np.int64).max)
        np.minimum.at(first, wall[:, 0], wall[:, 1])
        return first

    def score(self, trials: Sequence[Trial], roll: Rollout) -> tuple[list, dict]:
        first = self.true_first(trials, roll)
        touched = first <= roll.positions.shape[1] - 1
        d = self.distance(self.goal(trials, [1] * len(trials)), roll.positions, first)
        dist = [float(x) if ok else None for x, ok in zip(d, touched, strict=True)]
        return dist, {"wall_contact_frame": [int(f) if ok else None
                                             for f, ok in zip(first, touched, strict=True)]}

    def summary(self, records: Sequence[dict]) -> dict:
        return {"wall_contact": float(np.mean([r["wall_contact_frame"] is not None
                                               for r in records]))}

    def describe(self, outcome: dict) -> str:
        if outcome["min_distance"] is None:
            return "no wall contact first"
        return f"after the cushion, closest {outcome['min_distance']:.1f} px"
