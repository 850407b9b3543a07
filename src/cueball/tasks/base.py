"""The task interface: a trial, a task's configuration, the :class:`Task` base class every task
subclasses (see :mod:`cueball.tasks`), and the helpers several tasks share."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from cueball.distances import closest_approach
from cueball.families import FAMILIES, FORCE_RANGE, sample_positions
from cueball.physics import Rollout, check_force_range
from cueball.world import World

__all__ = ["TASKS", "THRESHOLDS", "Task", "TaskConfig", "Trial", "at_rest", "contact_frames",
           "far_target", "push", "pushed", "rims", "take_goal"]

THRESHOLDS = (10, 25, 50)
"""Score thresholds (px): a trial is a hit at p if its score distance is within p."""


@dataclass
class Trial:
    """One task instance: the world at the push (velocities before it), what is to be reached."""

    world: World
    ball: int
    target: np.ndarray | None  # reach, bank, pot: (2,) point
    target_ball: int | None  # intercept: the moving ball; pot: the object ball
    past: np.ndarray  # (context, N, 2): positions of the frames up to the push (the last)
    start: World  # the world at the first observed frame (what predictors are reset with)


@dataclass(frozen=True)
class TaskConfig:
    """What a task's trials are: the task, the world family, the horizon, the frames observed
    before the push (intercept) and the push's force range. :class:`cueball.plan.PlanConfig` extends
    it with the planner's settings; the environment uses it alone."""

    task: str = "reach"
    family: str = "rect"
    """World family of the trials (the paper's: rect)."""
    horizon: int = 0
    """Frames after the push (0: the task's default, :attr:`Task.horizon`)."""
    context: int = 4
    """intercept: frames of the moving ball observed before the push (the push is at the last)."""
    force_range: tuple[float, float] = FORCE_RANGE
    balls: int = 0
    """Balls per trial (0: the task's least, :attr:`Task.balls`; pot with 3 has an obstacle)."""

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        if self.family not in FAMILIES:
            raise ValueError(f"unknown family {self.family!r}; choose from {', '.join(FAMILIES)}")
        if self.horizon == 0:
            object.__setattr__(self, "horizon", TASKS[self.task].horizon)
        if self.balls == 0:
            object.__setattr__(self, "balls", TASKS[self.task].balls)
        for name in ("horizon", "context"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if int(self.balls) < TASKS[self.task].balls:
            raise ValueError(f"the {self.task} task needs at least {TASKS[self.task].balls} "
                             f"balls, got {self.balls}")
        check_force_range(self.force_range)

    @property
    def spec(self) -> Task:
        """The task object of ``task``."""
        return TASKS[self.task]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["force_range"] = list(self.force_range)
        return d


# -- the task interface ----------------------------------------------------------------------
def take_goal(goal: dict, rows: np.ndarray) -> dict:
    """The rows ``rows`` of a goal (:meth:`Task.goal`), nested dicts (walls) included."""
    return {k: take_goal(v, rows) if isinstance(v, dict) else v[rows] for k, v in goal.items()}


class Task:
    """One planning task (see the module docstring); subclasses set the class attributes and
    override what differs. Rows: the stacked candidates of several trials (``counts[i]`` of
    trial i); trajectories ``(R, T+1, N, 2)`` start at the push, frame ``t0``."""

    name: ClassVar[str]
    horizon: ClassVar[int]
    """Default frames simulated after the push."""
    time_weight: ClassVar[float]
    """Default time weight (px per frame) of learned predictors' costs (docs/planning.md)."""
    balls: ClassVar[int] = 1
    """Balls a trial needs at least (and has by default)."""
    stream: ClassVar[int] = 0
    """Third key of the trials' random streams ``[seed, trial, stream]``."""
    outcome_fields: ClassVar[tuple[str, ...]] = ()
    """Fields the task adds to a trial's outcome (and JSON record), beside the distance."""
    summary_words: ClassVar[dict[str, str]] = {}
    """The fields :meth:`summary` adds, and how a printed summary line names them."""
    model_balls: ClassVar[int] = 1
    """The ball count of the training worlds of the learned models a reproduction plans the
    task with (``cueball reproduce``: its ``{fc,oc,ioc}-{n}b`` runs)."""
    budget: ClassVar[dict[str, object]] = {}
    """The planner's default budget for the task where it differs from ``PlanConfig``'s fields
    (``start``, ``population``, ``generations``, ``chunk``): what ``cueball plan``, ``serve``
    and ``demo`` plan it with (:meth:`cueball.plan.PlanConfig.for_task`; chosen on seed 1,
    docs/planning.md "Budgets")."""
    needs: ClassVar[tuple[str, ...]] = ("target",)
    """What a trial set by hand (``cueball serve``) must name beside the pushed ball:
    ``target`` (a point) and / or ``target_ball`` (another ball)."""

    # trials
    def sample(self, cfg: TaskConfig, rng: np.random.Generator, balls: int) -> Trial:
        """A trial of ``balls`` balls drawn from ``rng``."""
        raise NotImplementedError

    def sample_many(self, cfg: TaskConfig, rngs: Sequence[np.random.Generator],
                    balls: int) -> list[Trial]:
        """``[self.sample(cfg, rng, balls) for rng in rngs]`` (the same trials; faster where a
        task can)."""
        return [self.sample(cfg, rng, balls) for rng in rngs]

    def aim(self, trial: Trial, speed: float) -> np.ndarray | None:
        """A first guess for the planner (``PlanConfig.start = "aim"``): the direction ``(2,)``
        to push ``trial.ball`` in, from the geometry alone (straight lines, no friction; the
        pushed ball leaving at ``speed`` px/frame), or None (no guess: a broad start)."""
        return None

    # the cost's geometry
    def goal(self, trials: Sequence[Trial], counts: Sequence[int],
             forces: np.ndarray | None = None) -> dict:
        """Per row, what its distance is measured from (arrays of R rows). ``forces`` ``(R,
        2)``: the rows' pushes, for a task that needs them."""
        idx = np.repeat(np.arange(len(trials)), counts)
        goal = {"ball": np.array([t.ball for t in trials])[idx],
                "radius": np.array([t.world.radii[t.ball] for t in trials])[idx],
                "offset": np.zeros(len(idx))}
        if trials[0].target is not None:
            goal["target"] = np.stack([t.target for t in trials])[idx]
        if trials[0].target_ball is not None:
            goal["other"] = np.array([t.target_ball for t in trials])[idx]
            goal["gap"] = rims(trials)[idx]  # the centres' distance when the two rims touch
        return goal

    def relative(self, goal: dict, traj: np.ndarray) -> np.ndarray:
        """``(R, T+1, 2)``: the vector whose length is the distance, per frame (default: the
        pushed ball from the target)."""
        return traj[np.arange(len(traj)), :, goal["ball"]] - goal["target"][:, None]

    def distance(self, goal: dict, traj: np.ndarray, first: np.ndarray | int = 0,
                 time_weight: float = 0.0, t0: int = 0) -> np.ndarray:
        """The task's distance ``(R,)``: the closest approach of :meth:`relative` over the
        frames from ``first`` on (``(R,)`` frame numbers; earlier frames do not count), plus
        ``time_weight`` times the frame, minus the goal's ``offset``. NaN where no frame
        counts. The planner's cost, its early-stop bound and the executed score all call it."""
        rel = self.relative(goal, traj)
        frames = t0 + np.arange(rel.shape[1])
        rel = np.where((frames[None] >= np.asarray(first).reshape(-1, 1))[..., None], rel,
                       np.nan)
        return closest_approach(rel, time_weight, t0) - goal["offset"]

    def imagined_first(self, goal: dict, traj: np.ndarray, t0: int = 0) -> np.ndarray | int:
        """The first frame that counts, from an imagined trajectory whose first frame is
        ``t0`` (default: every frame)."""
        return t0

    def advance_first(self, goal: dict, so_far: np.ndarray, s: int,
                      first: np.ndarray) -> np.ndarray:
        """:meth:`imagined_first` as it becomes known during a rollout: ``first`` ``(R,)``
        updated with frame ``s`` after the push (``so_far`` ``(R, F, N, 2)``, its last frame
        ``s``). Default: the push, from the start."""
        return np.minimum(first, 0)

    def cost(self, goal: dict, traj: np.ndarray, time_weight: float = 0.0,
             t0: int = 0) -> np.ndarray:
        """The planner's cost ``(R,)`` of imagined trajectories: :meth:`distance` from
        :meth:`imagined_first` (NaN: nothing counts)."""
        return self.distance(goal, traj, self.imagined_first(goal, traj, t0), time_weight, t0)

    def floor(self, trials: Sequence[Trial]) -> np.ndarray:
        """Per trial, the smallest distance a frame can have (the early-stop bound)."""
        return np.zeros(len(trials))

    # the executed score
    def true_first(self, trials: Sequence[Trial], roll: Rollout) -> np.ndarray:
        """Per trial, the first frame that counts in the true rollout (from its events)."""
        return np.zeros(len(trials), np.int64)

    def score(self, trials: Sequence[Trial], roll: Rollout) -> tuple[list, dict]:
        """Per trial the score distance (px, None for no score) and the outcome fields."""
        first = self.true_first(trials, roll)
        d = self.distance(self.goal(trials, [1] * len(trials)), roll.positions, first)
        return [float(x) for x in np.maximum(d, 0.0)], {}

    def summary(self, records: Sequence[dict]) -> dict:
        """The task's own fields of a planning summary."""
        return {}

    def describe(self, outcome: dict) -> str:
        """A few words on one executed shot (demo, logs)."""
        return f"closest {outcome['min_distance']:.1f} px"

    # what the environment and the figures show
    def target_point(self, trial: Trial, positions: np.ndarray) -> np.ndarray:
        """``(2,)`` px: the point an observation marks, with balls at ``positions``."""
        return trial.target

    def marks(self, trial: Trial) -> dict:
        """What a figure of a trial marks: ``target`` (a point) and ``balls`` (other balls
        whose true path is drawn, with a label)."""
        return {"target": trial.target, "balls": {}}

    def context(self, cfg: TaskConfig) -> int:
        """Frames observed up to the push (1: the push's frame alone)."""
        return 1


def contact_frames(roll: Rollout, ball: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Per world, the first frame of a ball-ball event between ``ball`` and ``other`` (int64
    max where none)."""
    ev = roll.events  # (E, 4): world, frame, ball_i, ball_j (-1: a wall)
    w = ev[:, 0]
    touch = (((ev[:, 2] == ball[w]) & (ev[:, 3] == other[w]))
             | ((ev[:, 2] == other[w]) & (ev[:, 3] == ball[w])))
    first = np.full(len(ball), np.iinfo(np.int64).max)
    np.minimum.at(first, w[touch], ev[touch, 1])
    return first


def rims(trials: Sequence[Trial]) -> np.ndarray:
    """Per trial, the radii of its pushed ball and its other ball (``target_ball``) summed."""
    return np.array([t.world.radii[t.ball] + t.world.radii[t.target_ball] for t in trials])


def far_target(w: World, ball: int, rng: np.random.Generator) -> np.ndarray:
    """A target point for ``ball`` of ``w``: more than the largest threshold from it (no free
    hits), where the ball fits clear of the other balls."""
    far = max(THRESHOLDS)
    others = np.arange(w.n_balls) != ball
    for _ in range(1000):
        target = sample_positions(w.table, np.array([w.radii[ball]]), rng)[0]
        gaps = (np.linalg.norm(w.positions[others] - target, axis=1) - w.radii[others]
                - w.radii[ball])
        if np.linalg.norm(target - w.positions[ball]) > far and np.all(gaps > 0):
            break
    return target


def at_rest(w: World) -> World:
    n = w.n_balls
    return w.replace(forces=np.zeros((n, 2)), velocities=np.zeros((n, 2)))


def push(world: World, ball: int, force: np.ndarray) -> World:
    """``world`` with ``force`` (N) on ``ball`` and no other force."""
    forces = np.zeros((world.n_balls, 2))
    forces[ball] = force
    return world.replace(forces=forces)


def pushed(trial: Trial, force: np.ndarray) -> World:
    """The trial's world with ``force`` (N) on its pushed ball."""
    return push(trial.world, trial.ball, force)


TASKS: dict[str, Task] = {}
"""The task registry, by name (filled by :mod:`cueball.tasks` with every task it defines)."""
