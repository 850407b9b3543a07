"""Pot the object ball: billiards' own shot, which needs an imagination of balls that meet."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from cueball.distances import closest_approach
from cueball.families import sample_world
from cueball.physics import Rollout, simulate
from cueball.tasks.base import Task, TaskConfig, Trial, at_rest, contact_frames, far_target, push
from cueball.world import World

__all__ = ["Pot"]


class Pot(Task):
    """Push the cue ball (0) into the object ball (1, at rest) so that the object ball reaches
    a target point; a third ball, at rest, is an obstacle."""

    name, horizon, time_weight = "pot", 80, 1.0
    budget = {"start": "aim", "generations": 5, "chunk": 4}  # the ghost ball
    balls, stream = 2, 4
    needs = ("target", "target_ball")
    model_balls = 3  # the most contacts trained on; seed 1: IOC-3b 22/54/72 %, IOC-2b 24/42/52
    outcome_fields = ("contact_frame",)
    summary_words = {"contact": "met the object ball"}
    cut_deg: ClassVar[tuple[float, float]] = (10.0, 60.0)
    """The cut angles a sampled trial's straight pot may have: a cut, never a straight line
    from the cue ball through the object ball to the target (where aiming at the object ball,
    which needs no imagination of the contact, would pot), nor a thin one."""
    moved_px: ClassVar[float] = 0.5
    """An imagined object ball farther than this from its start has been hit."""

    def sample(self, cfg: TaskConfig, rng: np.random.Generator, balls: int) -> Trial:
        """Worlds of ``cfg.family`` at rest and a target for ball 1, redrawn (up to 1000 times)
        until a straight pot exists: the ghost-ball position (where the cue ball's centre must
        be at contact to send ball 1 straight at the target) is reached from ball 0's centre at
        a cut angle within :attr:`cut_deg`, and the simulator confirms the shot -- ball
        0 pushed at the force range's top straight at the ghost ball brings ball 1 within 1 px
        of the target within the horizon, its first contact being ball 0's (no other ball in
        the way)."""
        for _ in range(1000):
            w = at_rest(sample_world(cfg.family, balls, rng))
            target = far_target(w, 1, rng)
            aim = self.straight_push(w, target, cfg.force_range[1])
            if aim is None:
                continue
            trial = Trial(w, 0, target, 1, w.positions[None], w)
            dist, _ = self.score([trial], simulate(push(w, 0, aim), cfg.horizon))
            if dist[0] <= 1.0:
                return trial
        raise ValueError(f"no pot trial with a straight pot in 1000 draws of {cfg.family} "
                         f"worlds of {balls} balls (horizon {cfg.horizon})")

    def straight_push(self, w: World, target: np.ndarray, magnitude: float
                      ) -> np.ndarray | None:
        """The push ``(2,)`` N of ball 0 aimed at the ghost ball of a straight pot of ball 1
        into ``target``, or None where the cut angle lies outside :attr:`cut_deg`."""
        line = target - w.positions[1]
        line = line / np.linalg.norm(line)
        ghost = w.positions[1] - line * (w.radii[0] + w.radii[1])
        aim = ghost - w.positions[0]
        dist = np.linalg.norm(aim)
        if dist < 1e-9:
            return None
        cut = np.degrees(np.arccos(np.clip(aim @ line / dist, -1.0, 1.0)))
        if not self.cut_deg[0] <= cut <= self.cut_deg[1]:
            return None
        return aim / dist * magnitude

    def aim(self, trial: Trial, speed: float) -> np.ndarray | None:
        """At the ghost ball: where the cue ball's centre must be at contact to send the object
        ball straight at the target (whatever the cut)."""
        w, one = trial.world, trial.target_ball
        line = trial.target - w.positions[one]
        ghost = w.positions[one] - line / np.linalg.norm(line) * (w.radii[trial.ball]
                                                                  + w.radii[one])
        return ghost - w.positions[trial.ball]

    def goal(self, trials: Sequence[Trial], counts: Sequence[int],
             forces: np.ndarray | None = None) -> dict:
        goal = super().goal(trials, counts)
        idx = np.repeat(np.arange(len(trials)), counts)
        goal["rest"] = np.stack([t.world.positions[t.target_ball] for t in trials])[idx]
        goal["diagonal"] = np.array([np.linalg.norm(np.subtract(*t.world.table.bounds[::-1]))
                                     for t in trials])[idx]
        return goal

    def relative(self, goal: dict, traj: np.ndarray) -> np.ndarray:
        """The object ball from the target."""
        return traj[np.arange(len(traj)), :, goal["other"]] - goal["target"][:, None]

    def _contact(self, goal: dict, traj: np.ndarray) -> np.ndarray:
        """``(R, T+1)`` bool: frames at which the imagined object ball has been hit -- it has
        left its start by :attr:`moved_px`, or the rims overlap."""
        rows = np.arange(len(traj))
        obj = traj[rows, :, goal["other"]]
        moved = np.linalg.norm(obj - goal["rest"][:, None], axis=-1) > self.moved_px
        gap = np.linalg.norm(traj[rows, :, goal["ball"]] - obj, axis=-1) - goal["gap"][:, None]
        return moved | (gap <= 0)

    def imagined_first(self, goal: dict, traj: np.ndarray, t0: int = 0) -> np.ndarray | int:
        hit = self._contact(goal, traj)
        return t0 + np.where(hit.any(1), hit.argmax(1), traj.shape[1])

    def advance_first(self, goal: dict, so_far: np.ndarray, s: int,
                      first: np.ndarray) -> np.ndarray:
        return np.where(self._contact(goal, so_far[:, -1:])[:, 0] & (first > s), s, first)

    def cost(self, goal: dict, traj: np.ndarray, time_weight: float = 0.0,
             t0: int = 0) -> np.ndarray:
        """:meth:`distance` after the imagined contact; with none, the diagonal plus the
        closest gap between the cue ball's and the object ball's rims, so that a search is
        drawn towards the object ball."""
        first = self.imagined_first(goal, traj, t0)
        d = self.distance(goal, traj, first, time_weight, t0)
        rows = np.arange(len(traj))
        rel = traj[rows, :, goal["ball"]] - traj[rows, :, goal["other"]]
        miss = goal["diagonal"] + np.maximum(closest_approach(rel) - goal["gap"], 0.0)
        return np.where(first < t0 + traj.shape[1], d, miss)

    def true_first(self, trials: Sequence[Trial], roll: Rollout) -> np.ndarray:
        ball = np.array([t.ball for t in trials])
        return contact_frames(roll, ball, np.array([t.target_ball for t in trials]))

    def score(self, trials: Sequence[Trial], roll: Rollout) -> tuple[list, dict]:
        first = self.true_first(trials, roll)
        met = first <= roll.positions.shape[1] - 1
        goal = self.goal(trials, [1] * len(trials))
        d = np.where(met, self.distance(goal, roll.positions, first), goal["diagonal"])
        return [float(x) for x in d], {"contact_frame": [int(f) if ok else None
                                                         for f, ok in zip(first, met,
                                                                          strict=True)]}

    def summary(self, records: Sequence[dict]) -> dict:
        return {"contact": float(np.mean([r["contact_frame"] is not None for r in records]))}

    def describe(self, outcome: dict) -> str:
        if outcome["contact_frame"] is None:
            return "missed the object ball"
        return f"object ball closest {outcome['min_distance']:.1f} px"

    def marks(self, trial: Trial) -> dict:
        return {"target": trial.target, "balls": {trial.target_ball: "object ball (true)"}}
