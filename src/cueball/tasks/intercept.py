"""Intercept: hit a moving ball with the pushed one."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cueball.families import sample_positions, sample_world
from cueball.physics import Rollout, simulate
from cueball.tasks.base import THRESHOLDS, Task, TaskConfig, Trial, at_rest, contact_frames, rims

__all__ = ["Intercept"]


class Intercept(Task):
    """Push the first ball so that it collides with the second, already moving."""

    name, horizon, time_weight = "intercept", 40, 1.0
    balls, stream = 2, 1
    needs = ("target_ball",)
    outcome_fields = ("collided",)
    summary_words = {"collided": "collided"}

    def sample(self, cfg: TaskConfig, rng: np.random.Generator, balls: int) -> Trial:
        w = at_rest(sample_world(cfg.family, balls, rng))
        far = max(THRESHOLDS)  # no free hits: the other rim starts beyond 50 px
        for _ in range(1000):
            if np.linalg.norm(w.positions[0] - w.positions[1]) - w.radii[:2].sum() > far:
                break
            w = w.replace(positions=sample_positions(w.table, w.radii, rng))
        angle = rng.uniform(0, 2 * np.pi)
        speed = rng.uniform(*cfg.force_range) / w.masses[1]
        vel = np.zeros((balls, 2))
        vel[1] = speed * np.array([np.cos(angle), np.sin(angle)])
        k = cfg.context
        # The observed past: simulate backwards from the push state (the physics is reversible).
        back = simulate(w.replace(velocities=-vel), k - 1)
        past = back.positions[0, ::-1].copy()  # (k, N, 2), frame k-1 = the push state
        start = w.replace(positions=past[0], velocities=-back.velocities[0, -1])
        return Trial(w.replace(velocities=vel), 0, None, 1, past, start)

    def aim(self, trial: Trial, speed: float) -> np.ndarray | None:
        """Where the moving ball will be when the pushed one, at ``speed`` on a straight line,
        can meet it (friction and walls aside); at the ball itself if it never can."""
        w = trial.world
        d = w.positions[trial.target_ball] - w.positions[trial.ball]
        v = w.velocities[trial.target_ball]
        a, b, c = v @ v - speed**2, 2 * d @ v, d @ d  # |d + v t| = speed t
        roots = np.roots([a, b, c]) if abs(a) > 1e-12 else np.array([-c / b if b else -1.0])
        times = [x.real for x in np.atleast_1d(roots) if abs(x.imag) < 1e-9 and x.real > 0]
        return d + v * min(times) if times else d

    def goal(self, trials: Sequence[Trial], counts: Sequence[int],
             forces: np.ndarray | None = None) -> dict:
        goal = super().goal(trials, counts)
        goal["offset"] = goal["gap"]
        return goal

    def relative(self, goal: dict, traj: np.ndarray) -> np.ndarray:
        """The pushed ball from the other ball: the distance is the gap between the rims
        (negative while they overlap, which only imagination allows: deeper is a more central
        hit)."""
        rows = np.arange(len(traj))
        return traj[rows, :, goal["ball"]] - traj[rows, :, goal["other"]]

    def floor(self, trials: Sequence[Trial]) -> np.ndarray:
        """The balls overlapping wholly."""
        return -rims(trials)

    def score(self, trials: Sequence[Trial], roll: Rollout) -> tuple[list, dict]:
        dist, _ = super().score(trials, roll)
        ball = np.array([t.ball for t in trials])
        other = np.array([t.target_ball for t in trials])
        collided = contact_frames(roll, ball, other) <= roll.positions.shape[1] - 1
        # The rims touched (frames may straddle the contact): distance 0.
        dist = [0.0 if c else d for d, c in zip(dist, collided, strict=True)]
        return dist, {"collided": collided.tolist()}

    def summary(self, records: Sequence[dict]) -> dict:
        return {"collided": float(np.mean([r["collided"] for r in records]))}

    def describe(self, outcome: dict) -> str:
        return (f"closest {outcome['min_distance']:.1f} px, "
                f"{'collided' if outcome['collided'] else 'no collision'}")

    def target_point(self, trial: Trial, positions: np.ndarray) -> np.ndarray:
        return positions[trial.target_ball]

    def marks(self, trial: Trial) -> dict:
        return {"target": None, "balls": {trial.target_ball: "moving ball (true)"}}

    def context(self, cfg: TaskConfig) -> int:
        return cfg.context
