"""The planning tasks (paper, section 6, and the pot shot): one class per task, in a registry.

A task owns all that is particular to it -- its trials (:meth:`Task.sample`, keyed
``[seed, trial, Task.stream]``), default horizon and time weight, the distance geometry of its
cost (:meth:`Task.distance`, the one function that the planner's whole-trajectory cost, its
frame-by-frame early-stop bound and the executed score all call), its early-stop floor, the
fields it adds to a trial's JSON and to a summary, and what a figure marks. The planner
(:mod:`cueball.plan`), the environment (:mod:`cueball.env`), ``cueball serve``, the figures and
``cueball reproduce`` iterate over :data:`TASKS` and never branch on a task's name: a new task
is one new class here plus its tests (docs/design.md, "How to add a task").

- ``reach``: one ball at rest and a target point; the score is the ball's closest approach to
  the target within the horizon (a hit at p px if it lies within p, p = 10, 25, 50).
- ``intercept``: two balls, the second already moving (``context`` frames of it are observed before
  the push); the score is the closest gap between the rims (0 once they collide).
- ``bank``: reach's worlds and targets, but only what follows the ball's first wall contact
  counts (no contact: no score).
- ``pot``: ball 0 (the cue ball) is pushed into ball 1 (the object ball, at rest); the score is
  the object ball's closest approach to the target after its first contact with the cue ball
  (no contact: a miss at the table's diagonal). Trials are drawn so that a straight pot exists
  (:meth:`Pot.sample`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cueball.batch import WorldBatch
from cueball.physics import PhysicsConfig, pack, simulate_packed
from cueball.tasks.base import (
    TASKS,
    THRESHOLDS,
    Task,
    TaskConfig,
    Trial,
    push,
    pushed,
    take_goal,
)
from cueball.tasks.intercept import Intercept
from cueball.tasks.pot import Pot
from cueball.tasks.reach import Bank, Reach

__all__ = ["TASKS", "THRESHOLDS", "Bank", "Intercept", "Pot", "Reach", "Task", "TaskConfig",
           "Trial", "aim_direction",
           "execute", "execute_all", "force_of", "imagined_cost", "make_trial", "push",
           "pushed", "random_push", "sample_trial", "sample_trials", "take_goal",
           "trial_record"]

TASKS.update({t.name: t for t in (Reach(), Intercept(), Bank(), Pot())})


# -- trials, pushes and execution ------------------------------------------------------------
def make_trial(cfg: TaskConfig, seed: int, index: int) -> Trial:
    """Trial ``index`` of ``seed`` (the same for every method; bank's are reach's).

    >>> from cueball.tasks import TaskConfig, make_trial
    >>> cfg = TaskConfig(task="reach")  # one ball at rest, a target point; rect tables
    >>> trial = make_trial(cfg, seed=0, index=0)
    >>> trial.world.n_balls, trial.ball, trial.target.round(1).tolist(), cfg.horizon
    (1, 0, [417.5, 142.3], 65)
    >>> bool((make_trial(cfg, 0, 0).target == trial.target).all())  # keyed by (seed, index)
    True
    >>> bool((make_trial(cfg, 0, 1).target == trial.target).all())
    False
    """
    return sample_trial(cfg, np.random.default_rng([seed, index, cfg.spec.stream]))


def _balls(cfg: TaskConfig, balls: int | None) -> int:
    least = cfg.spec.balls
    n = cfg.balls if balls is None else int(balls)
    if n < least:
        raise ValueError(f"the {cfg.task} task needs at least {least} balls, got {n}")
    return n


def sample_trial(cfg: TaskConfig, rng: np.random.Generator, balls: int | None = None) -> Trial:
    """A trial of ``cfg``'s task drawn from ``rng`` (``balls``: default ``cfg.balls``)."""
    return cfg.spec.sample(cfg, rng, _balls(cfg, balls))


def sample_trials(cfg: TaskConfig, rngs: Sequence[np.random.Generator],
                  balls: int | None = None) -> list[Trial]:
    """``[sample_trial(cfg, rng, balls) for rng in rngs]``, the same draws and trials, faster
    where the task can (:meth:`Task.sample_many`)."""
    return cfg.spec.sample_many(cfg, list(rngs), _balls(cfg, balls))


def imagined_cost(cfg: TaskConfig, trial: Trial, traj: np.ndarray, time_weight: float = 0.0,
                  t0: int = 0, forces: np.ndarray | None = None) -> np.ndarray:
    """The planner's cost ``(P,)`` of one trial's imagined trajectories ``traj`` ``(P, T+1, N,
    2)`` from the push (``traj[:, 0]`` is frame ``t0``), pushed by ``forces`` ``(P, 2)``
    (:meth:`Task.cost`)."""
    task = cfg.spec
    return task.cost(task.goal([trial], [len(traj)], forces), traj, time_weight, t0)


def force_of(x: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """CMA-ES coordinates ``(..., 2)`` = (angle / pi, magnitude in [0, 1]) -> forces (N)."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi = cfg.force_range
    mag = lo + (hi - lo) * np.clip(x[..., 1], 0.0, 1.0)
    ang = np.pi * x[..., 0]
    return np.stack([np.cos(ang), np.sin(ang)], -1) * mag[..., None]


def aim_direction(cfg: TaskConfig, trial: Trial) -> np.ndarray | None:
    """The task's geometric first guess for ``trial`` (:meth:`Task.aim`), the pushed ball leaving
    at the middle of the force range's speed: the direction ``(2,)`` to push in, or None."""
    speed = float(np.mean(cfg.force_range)) / trial.world.masses[trial.ball]
    return cfg.spec.aim(trial, speed)


def random_push(cfg: TaskConfig, seed: int, index: int) -> np.ndarray:
    """The Random baseline: direction uniform, magnitude uniform in the force range."""
    rng = np.random.default_rng([seed, index, 3])
    ang = rng.uniform(0, 2 * np.pi)
    return rng.uniform(*cfg.force_range) * np.array([np.cos(ang), np.sin(ang)])


def execute(cfg: TaskConfig, trial: Trial, force: np.ndarray,
            physics: PhysicsConfig | None = None) -> dict:
    """Run the push in the simulator and score it (the trial record's outcome fields)."""
    return execute_all(cfg, [trial], [force], physics)[0]


def execute_all(cfg: TaskConfig, trials: Sequence[Trial], forces: Sequence[np.ndarray],
                physics: PhysicsConfig | None = None,
                batch: WorldBatch | None = None) -> list[dict]:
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
    packed = packed.with_initial_velocities(batch.velocities + push_f / batch.masses[..., None])
    roll = simulate_packed(packed, cfg.horizon, physics)
    dist, extra = cfg.spec.score(trials, roll)
    traj = roll.positions  # (B, T+1, N, 2), padded balls zero
    k = roll.ball_mask.sum(1)
    out = []
    for i in range(n):
        di = dist[i]
        out.append({"min_distance": di,
                    **{f"hit_{p}": di is not None and bool(di <= p) for p in THRESHOLDS},
                    "collided": None, **{key: v[i] for key, v in extra.items()},
                    "true_trajectory": traj[i, :, : k[i]],
                    "true_velocities": roll.velocities[i, -1, : k[i]]})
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
