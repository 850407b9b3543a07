"""Action planning with imagined rollouts (paper, section 6, Table 2): CMA-ES over the push,
scored by the tasks of :mod:`cueball.tasks` on imagined rollouts, then executed.

Methods: any predictor (``oracle``, ``cv``, a trained OC/FC checkpoint) planned with CMA-ES (pycma,
ask/tell), or ``random`` (a uniformly random push). The chosen push is executed in the simulator.
Planning is *lockstep*: the CMA-ES of many trials run side by side, and each generation the
populations of all of them are imagined in one batched :func:`cueball.imagination.imagine` call
(:func:`plan_shots`). A trial keeps its own random streams (its start from ``(seed, trial)``;
pycma's draws from numpy's global generator are swapped in and out per trial), so its result does
not depend on the trials beside it: exactly so for the Oracle and CV, up to the floating-point
effects of batch size for a network.
"""

from __future__ import annotations

import contextlib
import functools
import numbers
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cueball.checks import check_int, check_number
from cueball.imagination import imagine
from cueball.predictors import Predictor
from cueball.progress import progress_bar
from cueball.tasks import (
    TASKS,
    THRESHOLDS,
    TaskConfig,
    Trial,
    aim_direction,
    execute_all,
    force_of,
    imagined_cost,
    make_trial,
    pushed,
    random_push,
    take_goal,
    trial_record,
)

__all__ = ["PlanConfig", "imagine_pushes", "imagine_trials", "lockstep_trials", "plan_document",
           "plan_shot", "plan_shots", "run_plan", "summary_line", "torch_threads"]


STARTS = ("broad", "aim")
"""Where a CMA-ES search starts (:attr:`PlanConfig.start`)."""


@dataclass(frozen=True)
class PlanConfig(TaskConfig):
    """One planning experiment (the task's trials, :class:`cueball.tasks.TaskConfig`, and the
    planner's settings); saved in its JSON."""

    population: int = 16
    generations: int = 10
    """CMA-ES generations. 10 rather than 8, chosen on seed 1 (not the reported seed 0): with the
    1-ball OC checkpoint, 60 reach trials hit 38 / 73 / 93 % against 32 / 68 / 92 % with 8."""
    sigma0: float = 0.5
    """CMA-ES's first step size (x: angle / pi, magnitude in [0, 1]) from a broad start."""
    start: str = "broad"
    """Where each search starts: ``"broad"`` -- a random direction, half the force range,
    ``sigma0``; ``"aim"`` -- the task's first guess (:meth:`cueball.tasks.Task.aim`: straight
    at the target, its mirror image in a wall, the moving ball's meeting point, the ghost ball)
    at half the force range, with the small step ``aim_sigma``."""
    aim_sigma: float = 0.1
    """The first step size from an ``"aim"`` start (0.1: an 18-degree spread of directions)."""
    chunk: int = 1
    """Frames imagined per sequential step of the predictor after the push (chunked imagination,
    :func:`cueball.imagination.imagine`; at most the predictor's horizon: CV and the Oracle,
    made with horizon 1 for planning, imagine frame by frame). 1: frame by frame."""
    patience: int = 0
    """Stop a trial's search when its best cost has not fallen by more than 0.5 for this many
    generations in a row (0: never; every search runs its ``generations``)."""
    time_weight: float | None = None
    """Planner's cost: closest distance + ``time_weight`` (px per frame) x the frame it happens,
    so that of two pushes imagined equally close the earlier wins. ``None`` (auto): for a learned
    predictor, whose imagination error grows with the horizon, the task's default
    (:attr:`cueball.tasks.Task.time_weight`); for the Oracle and CV, 0 (the distance alone, as
    in the paper: an exact model loses accuracy by trading distance for time). Scoring always
    uses the distance alone."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("population", "generations"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.time_weight is not None:
            w = self.time_weight
            if isinstance(w, bool) or not isinstance(w, numbers.Real) or not (
                    np.isfinite(w) and w >= 0):
                raise ValueError(f"time_weight must be a finite number >= 0 or None, got {w!r}")
            object.__setattr__(self, "time_weight", float(w))
        if self.population < 2:
            raise ValueError("CMA-ES needs a population of at least 2")
        if self.start not in STARTS:
            raise ValueError(f"start must be one of {', '.join(STARTS)}, got {self.start!r}")
        for name in ("sigma0", "aim_sigma"):
            check_number(name, getattr(self, name), 0, 10, low_open=True)
        check_int("patience", self.patience, 0, 10**6)
        check_int("chunk", self.chunk, 1, 64)

    @classmethod
    def for_task(cls, task: str = "reach", **fields: Any) -> PlanConfig:
        """The config of ``task`` at its default budget (:attr:`cueball.tasks.Task.budget`,
        e.g. reach: an aimed start, 16 x 5, chunks of 4 frames), ``fields`` overriding; what
        ``cueball plan``, ``serve`` and ``demo`` plan with. ``PlanConfig(...)`` itself keeps
        the budget of before (broad, 16 x 10, frame by frame)."""
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
        return cls(task=task, **{**TASKS[task].budget, **fields})

    def resolve(self, predictor: Predictor | None) -> PlanConfig:
        """This config with an auto ``time_weight`` made concrete for ``predictor`` (None:
        random, which plans nothing)."""
        return self.for_learned(bool(getattr(predictor, "learned", False)))

    def for_learned(self, learned: bool) -> PlanConfig:
        """This config with an auto ``time_weight`` made concrete for a learned predictor or
        an exact one (see ``time_weight``)."""
        if self.time_weight is not None:
            return self
        return replace(self, time_weight=self.spec.time_weight if learned else 0.0)


class _Settled:
    """For one :func:`imagine` call's ``until`` over the stacked candidates of several trials:
    which candidates' rollouts can stop because their cost cannot change any more.

    A frame ``s`` frames after the push costs at least ``time_weight * s`` plus the smallest
    distance there can be (:meth:`cueball.tasks.Task.floor`), and every later frame or segment
    costs more. So once that floor reaches a candidate's cost so far, the rest of its rollout
    cannot change its cost, and stopping it there is exact (its later frames are NaN, which the
    cost passes over). A trial is done when its last candidate is: its frames imagined are that
    frame. The cost so far is kept up one segment per frame with the task's own distance
    (:meth:`cueball.tasks.Task.distance`), counting the frames the task counts as they become
    known (:meth:`cueball.tasks.Task.advance_first`); a candidate none of whose frames counts yet
    costs infinity so far and goes on. Trials whose ``early_stop`` is False run to the
    horizon."""

    def __init__(self, cfg: PlanConfig, trials: Sequence[Trial], counts: Sequence[int],
                 early_stop: Sequence[bool], forces: np.ndarray) -> None:
        self.cfg, self.task, self.push = cfg, cfg.spec, len(trials[0].past) - 1
        self.goal = self.task.goal(trials, counts, forces)
        self.bounds = np.concatenate([[0], np.cumsum(counts)])
        self.trial_of = np.repeat(np.arange(len(trials)), counts)
        self.floor = self.task.floor(trials)
        self.best = np.full(len(self.trial_of), np.inf)  # each candidate's cost so far
        self.first = np.full(len(self.trial_of), np.iinfo(np.int64).max)  # counts from
        # Candidates that may still stop: those of trials allowed to, until they do.
        self.stoppable = np.asarray(early_stop, bool)[self.trial_of]
        self.live = self.stoppable.copy()
        self.frames = np.full(len(trials), -1)  # frames after the push when each trial ended

    def __call__(self, so_far: np.ndarray) -> np.ndarray:
        s = so_far.shape[1] - 1 - self.push  # frames since the push
        if s < 1 or not self.live.any():
            return self.frames[self.trial_of] >= 0
        rows = np.flatnonzero(self.live)
        goal = take_goal(self.goal, rows)
        after = so_far[rows, self.push:]  # frames 0 .. s after the push
        self.first[rows] = self.task.advance_first(goal, after, s, self.first[rows])
        w = self.cfg.time_weight
        last = self.task.distance(goal, after[:, -2:], self.first[rows], w, t0=s - 1)
        self.best[rows] = np.fmin(self.best[rows], last)
        self.live[rows] = w * s + self.floor[self.trial_of[rows]] < self.best[rows]
        # A trial ends once none of its candidates is live (and it was allowed to stop).
        ended = (np.add.reduceat(self.live.astype(np.int64), self.bounds[:-1]) == 0) & (
            self.frames < 0)
        ended &= np.maximum.reduceat(self.stoppable, self.bounds[:-1])
        self.frames[ended] = s
        return ~self.live & self.stoppable


def imagine_trials(predictor: Predictor, cfg: PlanConfig, trials: Sequence[Trial],
                   forces: Sequence[np.ndarray], early_stop: bool | Sequence[bool] = True
                   ) -> tuple[list[np.ndarray], list[int]]:
    """Imagined trajectories from the push of several trials' candidate pushes, in one batched
    :func:`imagine` call: per trial ``(P_i, T_i + 1, N_i, 2)`` for its forces ``(P_i, 2)``, and
    ``T_i``. ``T_i`` is the horizon, or fewer frames with ``early_stop`` once none of the
    trial's candidate costs can change (:class:`_Settled`); a candidate whose cost can no longer
    change is not stepped any more (its later frames are NaN) while the others go on."""
    cfg = cfg.resolve(predictor)
    trials = list(trials)
    flags = ([bool(early_stop)] * len(trials) if isinstance(early_stop, bool)
             else [bool(e) for e in early_stop])
    k = len(trials[0].past)
    if any(len(t.past) != k for t in trials):
        raise ValueError("trials imagined together must observe the same number of frames")
    counts = [len(f) for f in forces]
    n = max(t.world.n_balls for t in trials)
    f = np.zeros((sum(counts), n, 2))
    obs = np.zeros((sum(counts), k, n, 2))
    worlds = []
    r = 0
    for t, fc, c in zip(trials, forces, counts, strict=True):
        f[r: r + c, t.ball] = fc
        obs[r: r + c, :, : t.world.n_balls] = t.past
        worlds += [t.start] * c
        r += c
    stop = (_Settled(cfg, trials, counts, flags, np.concatenate(forces))
            if cfg.time_weight > 0 and any(flags) else None)
    traj = imagine(predictor, worlds, k - 1 + cfg.horizon, forces=f, observed=obs, until=stop,
                   chunk=min(cfg.chunk, predictor.horizon))
    out, used = [], []
    for i, (t, a) in enumerate(zip(trials, np.cumsum([0, *counts[:-1]]), strict=True)):
        frames = traj.shape[1] - k if stop is None or stop.frames[i] < 0 else stop.frames[i]
        out.append(traj[a: a + counts[i], k - 1: k + frames, : t.world.n_balls])
        used.append(int(frames))
    return out, used


def imagine_pushes(predictor: Predictor, cfg: PlanConfig, trial: Trial,
                   forces: np.ndarray, early_stop: bool = True) -> np.ndarray:
    """Imagined trajectories ``(P, T + 1, N, 2)`` of one trial from the push, one per force
    ``(P, 2)`` (:func:`imagine_trials` of one trial)."""
    return imagine_trials(predictor, cfg, [trial], [forces], early_stop)[0][0]


def _swap_global_state(state):
    """Set numpy's global generator to ``state``; return the state it had (pycma's generator:
    the global one is the only one it draws from)."""
    before = np.random.get_state()  # noqa: NPY002
    np.random.set_state(state)  # noqa: NPY002
    return before


class _Search:
    """One trial's CMA-ES (pycma, ask/tell) with its own random stream: pycma draws from numpy's
    global generator (seeded from the trial's key when it starts), so the generator's state is
    swapped in for each call and out after it; searches run interleaved then draw exactly what
    each would alone, and the caller's global state is left as it was."""

    def __init__(self, cfg: PlanConfig, seed: int, index: int,
                 aim: np.ndarray | None = None) -> None:
        import cma

        rng = np.random.default_rng([seed, index, 2])
        x0 = [rng.uniform(-1, 1), 0.5]
        sigma = cfg.sigma0
        if aim is not None:  # the task's first guess (the draw above keeps the stream)
            x0, sigma = [float(np.arctan2(aim[1], aim[0]) / np.pi), 0.5], cfg.aim_sigma
        outer = np.random.get_state()  # noqa: NPY002 (pycma seeds the global generator)
        try:
            self.es = cma.CMAEvolutionStrategy(
                x0, sigma, {"popsize": cfg.population,
                                 "seed": int(rng.integers(1, 2**31 - 1)),
                                 "bounds": [[-np.inf, 0.0], [np.inf, 1.0]], "verbose": -9,
                                 "maxiter": cfg.generations, "tolfun": 0, "tolx": 0})
        finally:
            self.state = _swap_global_state(outer)

    def _call(self, fn, *args):
        outer = _swap_global_state(self.state)
        try:
            return fn(*args)
        finally:
            self.state = _swap_global_state(outer)

    def ask(self) -> np.ndarray:
        return np.array(self._call(self.es.ask))

    def tell(self, xs: np.ndarray, costs: np.ndarray) -> None:
        self._call(self.es.tell, list(xs), costs.tolist())


def plan_shots(predictor: Predictor, cfg: PlanConfig, trials: Sequence[Trial],
               keys: Sequence[tuple[int, int]], keep_last: Sequence[bool] | None = None,
               progress: Any = None) -> list[tuple[np.ndarray, dict]]:
    """CMA-ES over the push of every trial in lockstep: each generation, the populations of all
    trials are imagined in one batched call (:func:`imagine_trials`), then each trial's search
    is told its own costs. ``keys[i]`` = ``(seed, index)`` of trial i, which seeds its search.
    Per trial: the chosen force ``(2,)`` and a record (cost, frames imagined, last generation).
    ``keep_last[i]`` keeps trial i's last generation's whole imagined trajectories (for the
    figure; its rollouts then run to the horizon, which changes no cost). ``progress`` (a tqdm
    bar counting shots) advances by ``len(trials) / generations`` each generation."""
    cfg = cfg.resolve(predictor)
    trials = list(trials)
    keep = [False] * len(trials) if keep_last is None else [bool(k) for k in keep_last]
    if len(keys) != len(trials) or len(keep) != len(trials):
        raise ValueError("plan_shots needs one key and one keep_last flag per trial")
    searches = [_Search(cfg, seed, index, _aim(cfg, t))
                for (seed, index), t in zip(keys, trials, strict=True)]
    best_x, best_c = [None] * len(trials), np.full(len(trials), np.inf)
    best_traj, last, frames = [None] * len(trials), [None] * len(trials), [0] * len(trials)
    active, stale, done = list(range(len(trials))), [0] * len(trials), 0.0
    for _ in range(cfg.generations):
        xs = [searches[i].ask() for i in active]
        forces = [force_of(x, cfg) for x in xs]
        trajs, used = imagine_trials(predictor, cfg, [trials[i] for i in active], forces,
                                     [not keep[i] for i in active])
        for i, x, f, traj, u in zip(active, xs, forces, trajs, used, strict=True):
            frames[i] += u
            cost = np.nan_to_num(imagined_cost(cfg, trials[i], traj, cfg.time_weight, forces=f),
                                 nan=1e9, posinf=1e9, neginf=-1e9)
            searches[i].tell(x, cost)
            j = int(np.argmin(cost))
            stale[i] = 0 if cost[j] < best_c[i] - 0.5 else stale[i] + 1
            if cost[j] < best_c[i]:
                best_x[i], best_c[i], best_traj[i] = x[j], float(cost[j]), traj[j]
            if keep[i]:
                last[i] = {"forces": f, "trajectories": traj, "costs": cost}
        if progress is not None:
            progress.update(len(trials) / cfg.generations)
            done += len(trials) / cfg.generations
        if cfg.patience:  # searches that stopped improving end here
            active = [i for i in active if stale[i] < cfg.patience]
            if not active:
                break
    if progress is not None and done < len(trials):
        progress.update(len(trials) - done)  # the generations that early stops saved
    return [(force_of(best_x[i], cfg),
             {"imagined_cost": float(best_c[i]), "imagined_frames": frames[i],
              "last_generation": last[i], "chosen_imagined": best_traj[i] if keep[i] else None})
            for i in range(len(trials))]


def _aim(cfg: PlanConfig, trial: Trial) -> np.ndarray | None:
    """The task's first guess for ``trial`` (None for a broad start, or where it has none)."""
    return aim_direction(cfg, trial) if cfg.start == "aim" else None


def plan_shot(predictor: Predictor, cfg: PlanConfig, trial: Trial, seed: int, index: int,
              keep_last: bool = False, progress: Any = None) -> tuple[np.ndarray, dict]:
    """CMA-ES over the push of one trial (:func:`plan_shots` of one): the chosen force ``(2,)``
    and a record (cost, frames imagined, last generation).

    A reach shot planned with CV on a small budget (8 pushes x 4 generations), then executed:

    >>> import numpy as np
    >>> from cueball.plan import PlanConfig, plan_shot
    >>> from cueball.predictors import get
    >>> from cueball.tasks import execute, make_trial
    >>> cfg = PlanConfig(task="reach", population=8, generations=4)
    >>> trial = make_trial(cfg, seed=0, index=0)
    >>> force, record = plan_shot(get("cv"), cfg, trial, seed=0, index=0)
    >>> force.shape, bool(30000 <= np.linalg.norm(force) <= 80000)  # newtons, in the range
    ((2,), True)
    >>> outcome = execute(cfg, trial, force)  # the push in the simulator, scored
    >>> bool(outcome["hit_25"]), bool(outcome["hit_10"])  # within 25 px of the target, not 10
    (True, False)
    >>> again, _ = plan_shot(get("cv"), cfg, trial, seed=0, index=0)  # seeded: the same push
    >>> bool(np.array_equal(again, force))
    True
    """
    return plan_shots(predictor, cfg, [trial], [(seed, index)], [keep_last], progress)[0]


def _shots(method: str, cfg: PlanConfig, seed: int, predictor: Predictor | None,
           keep_first: bool, keep_executed: bool, indices: Sequence[int],
           progress: Any = None) -> list[dict]:
    """Plan trials ``indices`` in lockstep, time and execute them: per trial its JSON record,
    seconds (the lockstep's planning time, shared out evenly) and what is kept."""
    indices = [int(i) for i in indices]
    trials = [make_trial(cfg, seed, i) for i in indices]
    t = time.perf_counter()
    if method == "random":
        plans = [(random_push(cfg, seed, i), {}) for i in indices]
        if progress is not None:
            progress.update(len(indices))
    else:
        plans = plan_shots(predictor, cfg, trials, [(seed, i) for i in indices],
                           [keep_first and i == 0 for i in indices], progress=progress)
    seconds = (time.perf_counter() - t) / len(indices)
    outcomes = execute_all(cfg, trials, [force for force, _ in plans])
    shots = []
    for i, trial, (force, info), outcome in zip(indices, trials, plans, outcomes, strict=True):
        rec = trial_record(trial, force, outcome)
        if "imagined_cost" in info:
            rec["imagined_cost"] = info["imagined_cost"]
            rec["imagined_frames"] = info["imagined_frames"]
        first = ({"trial": trial, "force": force, "outcome": outcome, **info}
                 if keep_first and i == 0 else None)
        executed = (pushed(trial, force), outcome["true_trajectory"]) if keep_executed else None
        shots.append({"record": rec, "seconds": seconds, "first": first, "executed": executed})
    return shots


_WORKER: dict = {}
"""A planning worker process's ``shots(indices)`` (sent once, with the predictor, by the
initializer)."""


def _init_worker(shots, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)  # spawn does not inherit the parent's setting
    _WORKER["shots"] = shots


def _worker_shots(indices: list[int]) -> list[dict]:
    return _WORKER["shots"](indices)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """torch's intra-op threads set to ``n`` for the block (``None``: left as they are)."""
    import torch

    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


LOCKSTEP_ROWS = 4096
"""Most candidate rollouts imagined in one batch by default (population x trials planned in
lockstep), so that memory stays bounded; fewer for a model whose images are big
(:func:`lockstep_trials`)."""
LOCKSTEP_BYTES = 2 * 2**30
"""The image memory a lockstep batch may take by default (a rough bound: the model's input
stack per row, times 8 for the activations of its first layers)."""


def lockstep_trials(cfg: PlanConfig, predictor: Predictor | None) -> int:
    """How many trials :func:`run_plan` plans in one lockstep batch by default: as many as fit
    ``LOCKSTEP_ROWS`` candidate rows and ``LOCKSTEP_BYTES`` of images."""
    rows = LOCKSTEP_ROWS
    window = getattr(predictor, "window", None)
    if window is not None:
        px = window.glimpse_px if window.object_centric else window.frame_px
        per_row = 8 * 4 * window.history * window.channels * px * px
        rows = min(rows, LOCKSTEP_BYTES // per_row)
    return max(1, rows // cfg.population)


def run_plan(method: str, cfg: PlanConfig, trials: int, seed: int,
             predictor: Predictor | None = None, progress: bool = False,
             keep_first: bool = False, keep_executed: bool = False, workers: int = 1,
             threads: int | None = None, lockstep: int | None = None) -> dict:
    """Plan and execute ``trials`` shots with ``method`` (``random`` or a predictor's name).

    Trials are planned in lockstep (:func:`plan_shots`), ``lockstep`` of them at a time
    (default :func:`lockstep_trials`; 1 plans them one by one); a trial's push does not depend
    on which trials share its batch (exactly for the Oracle and CV, up to floating-point
    batching effects for a network). ``keep_first``: the result's ``first`` holds trial 0 in
    full (for :func:`plan_figure`); ``keep_executed``: ``executed`` holds every shot as
    ``(pushed world, true trajectory (T+1, N, 2))``. ``workers`` > 1 plans blocks of trials in
    that many CPU processes (each gets a copy of ``predictor``; a script calling this needs an
    ``if __name__ == "__main__":`` guard); the trials and pushes are the same as with one.
    ``threads``: torch's threads in each planning process (``None``: the parent's, shared out
    among the workers). Seconds per shot: each lockstep batch's planning time over its
    trials.

    >>> from cueball.plan import PlanConfig, run_plan
    >>> from cueball.predictors import get
    >>> cfg = PlanConfig(task="reach", population=8, generations=4)
    >>> result = run_plan("cv", cfg, trials=4, seed=0, predictor=get("cv"))
    >>> s = result["summary"]
    >>> s["trials"], len(result["trials"]), s["hit_25"], s["hit_50"]  # hit rates over trials
    (4, 4, 0.75, 1.0)
    """
    import torch

    if method != "random" and predictor is None:
        raise ValueError(f"method {method!r} needs a predictor")
    if int(trials) < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    for name, v, none_ok in (("workers", workers, False), ("threads", threads, True),
                             ("lockstep", lockstep, True)):
        if (v is None and not none_ok) or (v is not None and (
                not isinstance(v, int) or isinstance(v, bool) or v < 1)):
            raise ValueError(f"{name} must be a positive integer{' or None' * none_ok}, "
                             f"got {v!r}")
    device = getattr(predictor, "device", None)
    if workers > 1 and device is not None and getattr(device, "type", "cpu") != "cpu":
        raise ValueError(f"workers > 1 plans on CPU processes; with a {device} model use 1")
    cfg = cfg.resolve(predictor)
    group = lockstep or lockstep_trials(cfg, predictor)
    n_jobs = min(workers, int(trials))
    per = min(group, -(-int(trials) // n_jobs))  # every worker gets work
    blocks = [list(range(a, min(a + per, int(trials)))) for a in range(0, int(trials), per)]
    shots_of = functools.partial(_shots, method, cfg, seed, predictor, keep_first, keep_executed)
    bar = progress_bar(int(trials), f"plan {cfg.task} {method}", "shot", enabled=progress,
                       bar_format="{l_bar}{bar}| {n:.0f}/{total} [{elapsed}<{remaining}]")
    shots = []
    t = time.perf_counter()
    with bar:
        if n_jobs == 1:
            with torch_threads(threads):
                threads = torch.get_num_threads()
                for block in blocks:
                    shots += shots_of(block, progress=bar)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            if threads is None:
                threads = max(1, torch.get_num_threads() // n_jobs)
            # spawn, not fork: a forked copy of a process that has run torch's thread pool can hang.
            ctx = multiprocessing.get_context("spawn")
            try:
                with ProcessPoolExecutor(n_jobs, mp_context=ctx, initializer=_init_worker,
                                         initargs=(shots_of, threads)) as pool:
                    for part in pool.map(_worker_shots, blocks):
                        shots += part
                        bar.update(len(part))
            except BrokenProcessPool as exc:
                raise ValueError(f"a planning worker process died ({exc}); out of memory, or a "
                                 "predictor that cannot be sent to another process? Try "
                                 "workers=1") from None
    wall = time.perf_counter() - t
    records = [s["record"] for s in shots]
    times = [s["seconds"] for s in shots]
    scored = [r["min_distance"] for r in records if r["min_distance"] is not None]
    summary = {"trials": len(records),
               **{f"hit_{p}": float(np.mean([r[f"hit_{p}"] for r in records])) for p in THRESHOLDS},
               "mean_min_distance": float(np.mean(scored)) if scored else None,
               "seconds_per_trial": float(np.mean(times)),
               "median_seconds_per_trial": float(np.median(times)), "wall_seconds": wall,
               "workers": n_jobs, "threads": threads, "lockstep": per}
    summary.update(cfg.spec.summary(records))
    out = {"summary": summary, "trials": records, "first": shots[0]["first"], "config": cfg}
    if keep_executed:
        out["executed"] = [s["executed"] for s in shots]
    return out


def plan_document(model: str, method: str, cfg: PlanConfig, seed: int, result: dict) -> dict:
    """The results JSON of one experiment (docs/planning.md) from :func:`run_plan`'s result
    (whose ``config``, ``cfg`` resolved for the predictor, is the one recorded)."""
    cfg = result.get("config", cfg)
    from cueball import __version__

    return {"task": cfg.task, "model": model, "method": method, "seed": seed,
            "horizon": cfg.horizon, "cueball_version": __version__, "config": cfg.to_dict(),
            **{k: v for k, v in result.items() if k not in ("first", "executed", "config")}}


def summary_line(cfg: PlanConfig, method: str, summary: dict) -> str:
    """One printed line: hit rates, collisions, seconds per shot."""
    line = ", ".join(f"{p} px {100 * summary[f'hit_{p}']:.0f} %" for p in THRESHOLDS)
    extra = "".join(f"; {word} {100 * summary[k]:.0f} %"
                    for k, word in cfg.spec.summary_words.items() if k in summary)
    return (f"{cfg.task} with {method}: {summary['trials']} trials, within {line}{extra}; "
            f"median {summary['median_seconds_per_trial']:.2f} s per shot")
